"""``g1stack bench …``: benchmarks as programs (ratios measured side by side in one run).

Every bench prints a short human table by default and its whole report as JSON with ``--json``. ``--seconds`` here
is a measuring time (timed seconds, split over the sides or blocks it compares), not a command's run time: the run
also builds models and warms up, which ``--duration`` elsewhere would include (docs/cli.md#conventions).
"""

from __future__ import annotations

import argparse
import json

from g1stack.cli_format import add_command, add_json_flag

SHIPPED_POLICY = "g1_squat_deepmimic"  # by name: g1stack.presets
"""``bench train`` also measures the env driven by this policy when it exists (relative to the working folder)."""


def register(subparsers: argparse._SubParsersAction) -> None:
    bench = add_command(
        subparsers,
        "bench",
        help="benchmarks: medians, p99s, ratios to the period they must fit in (a table, or --json)",
        description="""
            Benchmarks report medians and p99s as ratios measured in one run, never a single absolute time:
            these machines are shared and noisy.

            examples:
              g1stack bench hw --json > bench_hw.json
              g1stack bench deploy --json > bench_deploy.json
              g1stack bench train --json > bench_train.json
        """,
    )
    areas = bench.add_subparsers(dest="bench_area", metavar="AREA", required=True)
    hw = add_command(
        areas,
        "hw",
        help="codec and bus-exchange timings vs the 2 ms period at 500 Hz",
        description="""
            LowCmd_ encode + CRC and LowState_ decode + check; one 29-motor CAN exchange, one RS-485 bus cycle
            (29 motors, 2 ports) and a Dynamixel sync write + read of 14 servos against their simulated
            devices. Each as median/p99 µs and as a fraction of the 2 ms period. buses_in_parallel: CAN on 4
            buses and RS-485 on 2 ports, one bus after the other vs one worker per bus, side by side, with and
            without the wire time modelled in the devices (docs/hw/buses.md). host_side: the reference
            profiles (CAN 4 buses, RS-485 2 ports, Dynamixel 14 servos at 4 Mbaud) with their simulated devices
            in this process and in their own process (CAN over socketcand on 127.0.0.1, serial over the device
            process's ptys), side by side: the wire limit from the profile, median/p99 and their ratio to it,
            this process's CPU per cycle, issue 19's goals.
        """,
    )
    hw.add_argument("--iterations", type=int, default=5000, help="timed calls per codec path (default 5000)")
    hw.add_argument("--cycles", type=int, default=500, help="timed bus exchanges per backend (default 500)")
    add_json_flag(hw, "print JSON (the default output is a short table)")
    hw.add_argument(
        "--no-device-process", action="store_true", help="skip host_side (the devices in their own process)"
    )
    hw.set_defaults(handler=_hw)

    dep = add_command(
        areas,
        "deploy",
        help="per-tick compute vs bare inference, writer period error, fault-to-damping time",
        description="""
            1. per-tick compute (observation + inference + decode + safety + encode) and the whole daemon tick
               of the shipped squat policy, the standing policy and a BeyondMimic-sized MLP, each as a ratio to a
               bare onnxruntime call of the same model (goal <= 2.0) and as a fraction of the 20 ms period;
            2. the 500 Hz command writer's period error (median, p99) while the policy loop runs (sim daemon);
            3. time from an injected fault (NaN action, disconnected device, stale state) to the damping command.
        """,
    )
    dep.add_argument("--iterations", type=int, default=2000, help="timed ticks per model (default 2000)")
    dep.add_argument("--seconds", type=float, default=3.0, help="writer timing window, measured s (default 3)")
    dep.add_argument("--trials", type=int, default=3, help="injections per fault kind (default 3)")
    dep.add_argument("--no-daemon", action="store_true", help="only part 1 (no simulator)")
    dep.add_argument("--realtime", action="store_true", help="SCHED_FIFO for the daemon's threads where permitted")
    dep.add_argument(
        "--isolation",
        type=float,
        default=0.0,
        metavar="SECONDS",
        help="4. the writer's longest gap and watchdog trips at 500 Hz, as a thread and as its own process, each\n"
        "without and with a GIL-holding thread (50 ms bursts) and two status pollers, SECONDS each (issue: 60)",
    )
    dep.add_argument("--only-isolation", action="store_true", help="with --isolation: skip parts 1-3")
    add_json_flag(dep, "print the whole report as JSON (default: a short table)")
    dep.set_defaults(handler=_deploy)

    tr = add_command(
        areas,
        "train",
        help="training env steps/s vs bare physics; time to a tracking criterion; sim2sim figures of two runs",
        description="""
            1. env throughput: full TrackingEnv policy steps (physics, randomisation, observations, rewards,
               resets; small random actions, then the shipped policy) vs bare mujoco.rollout stepping of the
               same models (ratio_of_medians) and vs the physics-only G1 on mujoco.batch, standing with warm
               starts kept (ratio_to_physics_only, goal >= 0.6 and >= 9k steps/s on 2 idle cores) and replaying
               the env's states; interleaved blocks; median and p99 per-step time; the env step's time shares;
               --scaling N...: the env's rate and MB per env at each env count;
            2. --run DIR: from DIR/eval.jsonl, the env steps and seconds until success_rate >= 0.9 and
               body_pos_error_m <= 0.05 (null, with the best figures so far, if never reached);
            3. --compare RUN_A RUN_B: the sim2sim and evaluation JSON figures of two runs side by side
               (e.g. with and without the actuator + latency randomisation terms). docs/train.md.

            examples:
              g1stack bench train --json > bench_train.json
              g1stack bench train --num-envs 256 --threads 16 --seconds 10
              g1stack bench train --no-throughput --run runs/arm_wave --compare runs/arm_wave runs/arm_wave_no_act
        """,
    )
    tr.add_argument("--num-envs", type=int, default=64, help="parallel envs (default 64)")
    tr.add_argument("--threads", type=int, default=None, help="physics threads, both sides (default: all cores)")
    tr.add_argument("--seconds", type=float, default=10.0, help="measured s, all sides together (default 10)")
    tr.add_argument("--run", metavar="DIR", help="training run whose eval.jsonl gives the time to the criterion")
    tr.add_argument("--compare", nargs=2, metavar=("RUN_A", "RUN_B"), help="two runs whose sim2sim figures to tabulate")
    tr.add_argument("--no-throughput", action="store_true", help="skip part 1 (only --run / --compare)")
    tr.add_argument(
        "--policy",
        metavar="ONNX",
        help="also time the env driven by this tracking policy (long episodes, few resets: late training); default: "
        f"the shipped {SHIPPED_POLICY}; 'none' to skip",
    )
    tr.add_argument("--physics", default="batch", help="the env's physics backend: batch (default), rollout, serial")
    tr.add_argument(
        "--scaling",
        nargs="+",
        type=int,
        metavar="N",
        help="also report the env's rate and MB per env at each of these env counts (e.g. 16 64 256 1024)",
    )
    add_json_flag(tr, "print the whole report as JSON (default: a short table)")
    tr.set_defaults(handler=_train)

    me = add_command(
        areas,
        "methods",
        help="DeepMimic vs AMP vs ADD: one preset trained per method on the same budget, evaluated alike",
        description="""
            Trains the preset once per method (only `method` changes; the budget sets runner.num_iterations)
            into DIR/<method>/, then evaluates each exported policy on the same frame-0 episodes and seed:
            success rate, falls, body-position / root / joint error, env steps until success >= 0.9 and
            body error <= 5 cm, and for AMP / ADD the discriminator's figures (D on data vs policy, gradient
            penalty, reward) at the start and end. A finished run in DIR/<method>/ is reused and a partial one
            resumed. Writes DIR/methods.json and DIR/methods.png and prints a Markdown table (or --json).
            On 2 CPU cores the default budget takes about 10-15 minutes per method. docs/train.md.

            examples:
              g1stack bench methods --json > bench_methods.json
              g1stack bench methods --iterations 100 --methods deepmimic add -o runs/quick_methods
              g1stack bench methods --config configs/train/deepmimic_arm_wave.yaml --set env.num_envs=64
        """,
    )
    me.add_argument("--config", default=None, help="training preset (default configs/train/deepmimic_squat.yaml)")
    me.add_argument("--methods", nargs="+", default=None, metavar="M", help="methods to compare (default all three)")
    me.add_argument("--iterations", type=int, default=400, help="PPO iterations per method (default 400)")
    me.add_argument(
        "-o", "--output", default="runs/bench_methods", metavar="DIR", help="folder of the runs (default %(default)s)"
    )
    me.add_argument("--out", dest="output", metavar="DIR", help=argparse.SUPPRESS)  # the old -o, kept one release
    me.add_argument("--episodes", type=int, default=32, help="final evaluation episodes per method (default 32)")
    me.add_argument("--eval-seed", type=int, default=11, help="seed of the final evaluation (default 11)")
    me.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override one field of the preset for every method, value parsed as YAML (repeatable)",
    )
    add_json_flag(me, "print the JSON report instead of the table")
    me.set_defaults(handler=_methods)

    vw = add_command(
        areas,
        "view",
        help="the daemon's writer period error and tick time with and without a live view attached",
        description="""
            One sim daemon (pelvis welded, the standing policy in RUN) for the whole run; in alternating blocks
            (ABBA): without a view; with a `g1stack view` process attached to its control socket (30 Hz) and
            nobody watching; watched (a websocket client receiving every page update, as a browser elsewhere).
            Per block: the 500 Hz writer's period error (median / p99 / max µs) and longest gap, the policy
            tick's duration and lateness; then the ratios to `without` (median over rounds). Run it on an
            idle machine. docs/sim.md#live-view.

            examples:
              g1stack bench view --json > bench_view.json
              g1stack bench view --seconds 30 --rounds 4 --writer-process
        """,
    )
    vw.add_argument("--seconds", type=float, default=15.0, help="measured s per block (default 15)")
    vw.add_argument("--rounds", type=int, default=2, help="rounds of (without, with, watched) blocks (default 2)")
    vw.add_argument("--writer-process", action="store_true", help="the writer in its own process (loop.writer_process)")
    add_json_flag(vw, "print the whole report as JSON (default: a short table)")
    vw.set_defaults(handler=_view)


def summary_table(report: dict, *, max_depth: int = 3) -> str:
    """The short human table of a bench report: one row per figure (``section.key  value``).

    A dict of timing statistics (``median_us`` and ``p99_us``) is one row; lists and the machine section are
    left to ``--json``, as are figures nested deeper than ``max_depth``."""
    rows: list[tuple[str, str]] = []

    def walk(node: object, path: tuple[str, ...]) -> None:
        if isinstance(node, dict):
            if "median_us" in node and "p99_us" in node:
                rows.append((".".join(path), f"median {_fmt(node['median_us'])} µs, p99 {_fmt(node['p99_us'])} µs"))
                return
            if len(path) >= max_depth:
                return
            for key, value in node.items():
                if key not in ("machine", "trials"):
                    walk(value, (*path, str(key)))
        elif isinstance(node, (bool, int, float)) or node is None:
            if path:
                rows.append((".".join(path), _fmt(node)))
        elif isinstance(node, str) and len(node) <= 240 and path:
            rows.append((".".join(path), node))

    walk(report, ())
    if not rows:
        return "(no figures; --json prints the whole report)"
    width = min(max(len(name) for name, _ in rows), 64)
    return "\n".join([*(f"{name:<{width}}  {value}" for name, value in rows), "(--json: the whole report)"])


def _stats(node: object, unit: str = "us") -> str:
    """``median / p99`` of a timing-statistics dict (``median_us``/``p99_us`` or ``_ms``), or ``-``."""
    if not isinstance(node, dict) or f"median_{unit}" not in node:
        return "-"
    return f"{_fmt(node[f'median_{unit}'])} / {_fmt(node.get(f'p99_{unit}'))}"


def deploy_table(report: dict) -> str:
    """The short table of ``bench deploy``: per model the tick's cost and its ratio to bare inference, the writer's
    period error, fault-to-damping times; other sections as :func:`summary_table` rows."""
    goal = report.get("goal_ratio")
    lines: list[str] = []
    ticks = report.get("tick") or {}
    if ticks:
        lines.append(f"per-tick cost, median / p99 µs; ratio of medians to a bare onnxruntime call (goal <= {goal})")
        lines.append(f"{'model':<28}{'compute':>18}{'tick':>18}{'compute ratio':>15}{'tick ratio':>12}")
        for name, t in ticks.items():
            label = f"{name} ({t.get('model', '?')})"
            ratio = f"{_fmt(t.get('compute_ratio_median'))} {'ok' if t.get('meets_goal') else 'over'}"
            tick_ratio = f"{_fmt(t.get('tick_ratio_median'))} {'ok' if t.get('tick_meets_goal') else 'over'}"
            lines.append(
                f"{label:<28}{_stats(t.get('compute')):>18}{_stats(t.get('tick')):>18}{ratio:>15}{tick_ratio:>12}"
            )
    writer = report.get("writer")
    if isinstance(writer, dict):
        lines.append(
            f"writer {_fmt(writer.get('rate_hz'))} Hz: period error {_stats(writer.get('period_error'))} µs, "
            f"{writer.get('overruns')} overruns, policy overruns {writer.get('policy_overruns')}, "
            f"policy tick {_stats(writer.get('policy_tick'))} µs"
        )
    faults = report.get("fault_to_damping_ms")
    if isinstance(faults, dict):
        shown = [
            f"{k} {_fmt(v.get('median'))} / {_fmt(v.get('max'))}" for k, v in faults.items() if isinstance(v, dict)
        ]
        lines.append(f"fault to damping, median / max ms: {', '.join(shown)}")
    rest = {
        k: v for k, v in report.items() if k not in ("machine", "goal_ratio", "tick", "writer", "fault_to_damping_ms")
    }
    if rest:
        lines.append(summary_table(rest, max_depth=4).removesuffix("\n(--json: the whole report)"))
    lines.append("(--json: the whole report)")
    return "\n".join(lines)


def train_table(report: dict) -> str:
    """The short table of ``bench train``: env throughput against bare physics, the time to the criterion, the two
    runs' figures side by side, the scaling rows."""
    lines: list[str] = []
    for key, label in (("env_throughput", "small random actions"), ("env_throughput_trained_policy", "the policy")):
        t = report.get(key)
        if not isinstance(t, dict):
            continue
        lines.append(f"env throughput, {label}: {t.get('num_envs')} envs, {t.get('threads')} threads, "
                     f"{t.get('physics_backend')} physics; per-step median / p99 ms")  # fmt: skip
        for side in ("env", "bare_physics", "bare_physics_only", "bare_physics_only_same_states"):
            stats = t.get(side)
            if isinstance(stats, dict):
                steps = _fmt(round(stats.get("policy_steps_per_s", 0.0)))
                lines.append(f"  {side:<32}{_stats(stats, 'ms'):>20}{steps:>10} policy steps/s")
        goal = t.get("goal") or {}
        lines.append(
            f"  ratio of medians to bare physics {_fmt(t.get('ratio_of_medians'))} (goal >= {t.get('goal_ratio')}); "
            f"to physics-only {_fmt(t.get('ratio_to_physics_only'))} (goal >= {goal.get('ratio_to_physics_only')}, "
            f"and >= {goal.get('policy_steps_per_s')} steps/s): {'met' if goal.get('meets') else 'not met'}"
        )
    learning = report.get("learning")
    if isinstance(learning, dict):
        lines.append("time to the criterion (--run):")
        lines += [f"  {row}" for row in summary_table(learning).splitlines()[:-1]]
    sim2sim = report.get("sim2sim")
    if isinstance(sim2sim, dict):
        lines.append(
            f"side by side (--compare): A {sim2sim.get('a', {}).get('run')}, B {sim2sim.get('b', {}).get('run')}"
        )
        for name, rows in (sim2sim.get("table") or {}).items():
            lines.append(f"  {name}")
            for figure, (a, b) in rows.items():
                lines.append(f"    {figure:<44}{_fmt(a):>12}{_fmt(b):>12}")
        if sim2sim.get("note"):
            lines.append(f"  note: {sim2sim['note']}")
    scaling = report.get("scaling")
    if isinstance(scaling, dict):
        lines.append(f"scaling: {'num_envs':>8}{'policy steps/s':>16}{'MB per env':>12}")
        for row in scaling.get("rows", []):
            lines.append(f"         {row.get('num_envs'):>8}{_fmt(round(row.get('policy_steps_per_s', 0.0))):>16}"
                         f"{_fmt(row.get('mb_per_env')):>12}")  # fmt: skip
    if not lines:
        lines.append("(nothing measured)")
    lines.append("(--json: the whole report)")
    return "\n".join(lines)


def _fmt(value: object) -> str:
    if isinstance(value, bool) or value is None:
        return str(value).lower() if value is not None else "-"
    if isinstance(value, float):
        return f"{value:.4g}"
    return str(value)


def _view(args: argparse.Namespace) -> int:
    from g1stack.contract.errors import G1StackError

    if args.seconds <= 0 or args.rounds < 1:
        raise G1StackError("bench view: --seconds must be > 0 and --rounds >= 1")
    from g1stack.sim.view.bench import measure_view_overhead

    report = measure_view_overhead(seconds=args.seconds, rounds=args.rounds, writer_process=args.writer_process)
    print(json.dumps(report) if args.json else summary_table(report))
    return 0


def _deploy(args: argparse.Namespace) -> int:
    from g1stack.contract.errors import G1StackError
    from g1stack.deploy.bench import run

    if args.iterations < 1 or args.seconds <= 0 or args.trials < 1 or args.isolation < 0:
        raise G1StackError("bench deploy: --iterations and --trials must be >= 1, --seconds > 0, --isolation >= 0")
    if args.only_isolation and args.isolation <= 0:
        raise G1StackError("bench deploy: --only-isolation needs --isolation SECONDS")
    only = args.only_isolation
    report = run(iterations=0 if only else args.iterations, writer_seconds=args.seconds, fault_trials=args.trials,
                 daemon=not (args.no_daemon or only), realtime=args.realtime,
                 isolation_seconds=args.isolation)  # fmt: skip
    print(json.dumps(report) if args.json else deploy_table(report))
    return 0


def _train(args: argparse.Namespace) -> int:
    from g1stack.contract.errors import G1StackError
    from g1stack.train.bench import run

    if args.num_envs < 1 or args.seconds <= 0 or (args.threads is not None and args.threads < 1):
        raise G1StackError("bench train: --num-envs and --threads must be >= 1 and --seconds > 0")
    from g1stack.train.env.physics import PHYSICS_BACKENDS

    if args.physics not in PHYSICS_BACKENDS:
        raise G1StackError(
            f"bench train: --physics {args.physics!r}; registered: {', '.join(sorted(PHYSICS_BACKENDS))}"
        )
    if args.scaling is not None and min(args.scaling) < 1:
        raise G1StackError("bench train: --scaling env counts must be >= 1")
    if args.no_throughput and args.run is None and args.compare is None and not args.scaling:
        raise G1StackError("bench train: --no-throughput leaves nothing to do without --run or --compare")
    from g1stack.presets import resolve_policy, shipped_policy_path

    policy = None if args.policy in (None, "none") else str(resolve_policy(args.policy))
    if args.policy is None:
        policy = str(shipped_policy_path())  # always packaged
    report = run(num_envs=args.num_envs, threads=args.threads, seconds=args.seconds, run_dir=args.run,
                 compare=args.compare, throughput=not args.no_throughput,
                 policy=policy, physics=args.physics, scaling=args.scaling)  # fmt: skip
    print(json.dumps(report) if args.json else train_table(report))
    return 0


def _methods(args: argparse.Namespace) -> int:
    from g1stack.train.bench_methods import DEFAULT_CONFIG, DEFAULT_METHODS, run, table
    from g1stack.train.config_io import parse_override

    report = run(
        config=args.config or DEFAULT_CONFIG,
        methods=tuple(args.methods or DEFAULT_METHODS),
        iterations=args.iterations,
        out_dir=args.output,
        overrides=[parse_override(text) for text in args.overrides],
        episodes=args.episodes,
        eval_seed=args.eval_seed,
        progress=not args.json,
    )
    print(json.dumps(report) if args.json else table(report))
    return 0


def _hw(args: argparse.Namespace) -> int:
    from g1stack.contract.errors import G1StackError
    from g1stack.hw_drivers.bench import run

    if args.iterations < 1 or args.cycles < 1:
        raise G1StackError("bench hw: --iterations and --cycles must be at least 1")
    report = run(args.iterations, args.cycles, device_process=not args.no_device_process)
    if args.json:
        print(json.dumps(report, indent=2))
        return 0
    print(f"{'path':<56}{'median µs':>11}{'p99 µs':>10}{'median/2ms':>12}{'p99/2ms':>10}")
    for name, r in report["results"].items():
        print(f"{name:<56}{r['median_us']:>11}{r['p99_us']:>10}{r['median_fraction_of_period']:>12}"
              f"{r['p99_fraction_of_period']:>10}")  # fmt: skip
    for setup, rows in report.get("buses_in_parallel", {}).items():
        print(
            f"{setup}: parallel / sequential, median {rows['median_ratio_parallel_to_sequential']}, "
            f"p99 {rows['p99_ratio_parallel_to_sequential']}"
        )
    host = report.get("host_side", {})
    if host:
        print(f"host side (load average {report['load_average_1min']} -> {report['load_average_1min_after']}):")
        print(f"{'setup':<30}{'device':<30}{'wire µs':>9}{'median µs':>11}{'p99 µs':>9}{'median/wire':>13}"
              f"{'p99/wire':>10}{'host CPU µs':>13}")  # fmt: skip
    for setup, rows in host.items():
        for mode, r in rows.items():
            if isinstance(r, dict):
                cpu = r["process_cpu"]["median_us"]
                print(f"{setup:<30}{mode:<30}{r['wire_limit_us']:>9}{r['median_us']:>11}{r['p99_us']:>9}"
                      f"{r['median_to_wire']:>13}{r['p99_to_wire']:>10}{cpu:>13}")  # fmt: skip
    return 0
