"""``g1stack train`` and ``g1stack export``: train an imitation policy into a run folder, export it for deploy.

Module level stays light (argparse only): the handlers import the training code (torch, MuJoCo) when they run, so
``g1stack --help`` stays instant. How a config is resolved, lowest to highest precedence:

1. the TrainConfig defaults;
2. ``--config NAME`` (the packaged ``configs/train/NAME.yaml``) or ``--config PATH`` (or, with ``--resume`` and
   no ``--config``, the run's own ``config.yaml``);
3. the flags (``--method``, ``--motion``, ``--teachers``, ``--iterations``, ``--num-envs``, ``--seed``,
   ``--reward``, ``--randomization``);
4. each ``--set key.path=value``, in order.

Every config error (unknown key, wrong type, invalid value) exits with status 2 and one line naming the key path.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

from g1stack.cli_format import add_command, nonnegative_int, positive_int

if TYPE_CHECKING:
    from g1stack.train.training import TrainConfig

DEFAULT_RUNS_DIR = "runs"
"""Where a run folder goes when --run is not given: ``runs/<motion>-<YYYYmmdd-HHMMSS>``."""

METHOD_CHOICES = ("deepmimic", "amp", "add", "intermimic")
"""Mirrors ``g1stack.train.training.METHODS`` (importing it here would import torch)."""
REWARD_CHOICES = ("deepmimic", "anchor_tracking")
"""Mirrors ``g1stack.train.env.config.REWARD_PRESETS`` (importing it here would import MuJoCo)."""
RANDOMIZATION_CHOICES = ("default", "none", "no_actuator_latency")
"""Mirrors ``g1stack.train.env.randomization.DR_PRESETS`` (a test checks that the two agree)."""


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add ``train`` and ``export`` to the g1stack command."""

    train = add_command(
        subparsers,
        "train",
        help="train a motion-imitation policy with PPO (run folder: config, metrics, checkpoints, ONNX)",
        description="""
            Train a policy that imitates a reference motion on the MuJoCo G1 (batched envs, domain
            randomisation, PPO), then export it to RUN/export/policy.onnx with its motion and plot the curves.
            The config is the defaults < --config < the flags below < each --set, in that order; the resolved
            config is saved as RUN/config.yaml before training starts. Ctrl-C keeps the last checkpoint
            (every runner.save_interval iterations): continue with --resume. docs/train.md.

            examples:
              g1stack train --config deepmimic_squat                   # the shipped policy's recipe, by name
              g1stack train --config smoke --run runs/smoke            # 2 iterations, seconds
              g1stack train --list-presets                             # the recipes that ship with g1stack
              g1stack train --motion squat --iterations 500 --num-envs 128 --run runs/squat
              g1stack train --run runs/squat --resume --iterations 800              # continue to 800
              g1stack train --config anchor_tracking --set ppo.learning_rate=5.0e-4
              g1stack train --config my_recipe.yaml --run runs/mine   # a preset file of your own, by path
              g1stack train --method amp --motion arm_wave squat --no-export --set amp.task=heading_velocity
              g1stack train --method add --motion squat --run runs/squat-add
              g1stack train --method intermimic --teachers policies/g1_squat_deepmimic --run runs/squat-student
              g1stack train --motion walk.npz --randomization no_actuator_latency --print-config
        """,
    )
    train.add_argument(
        "--config",
        metavar="NAME_OR_YAML",
        help="training preset: a name from --list-presets (configs/train/NAME.yaml, shipped in the package) or a path",
    )
    train.add_argument(
        "--list-presets", action="store_true", help="list the training presets that ship with g1stack and exit"
    )
    train.add_argument(
        "--method",
        choices=METHOD_CHOICES,
        help="deepmimic (imitation reward), amp (style reward from a motion-data discriminator, amp.*), add "
        "(differential discriminator on the tracking error, add.*) or intermimic (a student distilled from "
        "--teachers, intermimic.*); sets method",
    )
    train.add_argument(
        "--teachers",
        nargs="+",
        metavar="POLICY_OR_RUN",
        help="teacher policies for --method intermimic: exported policy.onnx files or their folders, run folders or "
        ".pt checkpoints, one per clip or group of clips (sets intermimic.teachers; without --motion, env.motions "
        "becomes the teachers' clips)",
    )
    train.add_argument(
        "--motion",
        nargs="+",
        metavar="NAME_OR_NPZ",
        help="reference motion(s): bundled names (`g1stack motion list`) or .npz files (sets env.motions)",
    )
    train.add_argument(
        "--run",
        metavar="DIR",
        help=f"run folder (default {DEFAULT_RUNS_DIR}/<motion>-<timestamp>); one holding a run needs --resume",
    )
    train.add_argument("--iterations", type=positive_int, metavar="N", help="total PPO iterations (runner)")
    train.add_argument("--num-envs", type=positive_int, metavar="N", help="parallel envs (env.num_envs)")
    train.add_argument("--seed", type=nonnegative_int, metavar="S", help="seed of the networks, noise and envs")
    train.add_argument("--reward", choices=REWARD_CHOICES, help="imitation reward preset (env.reward)")
    train.add_argument(
        "--randomization",
        choices=RANDOMIZATION_CHOICES,
        help="domain randomisation preset (replaces env.randomization; --set can still edit single terms)",
    )
    train.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override one field, value parsed as YAML (repeatable), e.g. --set env.randomization.push=null",
    )
    train.add_argument(
        "--eval-every",
        type=nonnegative_int,
        metavar="N",
        help="evaluate from frame 0 every N iterations into RUN/eval.jsonl (eval.every; 0 = off)",
    )
    train.add_argument("--resume", action="store_true", help="continue the run in --run from its last checkpoint")
    train.add_argument("--no-export", action="store_true", help="do not export the policy when training ends")
    train.add_argument("--no-tensorboard", action="store_true", help="do not write TensorBoard scalars (RUN/tb)")
    train.add_argument("--no-progress", action="store_true", help="no progress bar (logs, CI)")
    train.add_argument("--print-config", action="store_true", help="print the resolved config as YAML and exit")
    train.set_defaults(handler=_train)

    export = add_command(
        subparsers,
        "export",
        help="export a run's latest checkpoint to ONNX (with its contract and reference motion)",
        description="""
            Export the latest checkpoint of a training run: policy.onnx (observation normaliser folded in, the
            PolicySpec in its metadata) and the reference motion beside it, which is what
            `g1stack deploy --policy` loads. `g1stack train` already does this when training ends.

            examples:
              g1stack export runs/arm_wave-20260101-120000
              g1stack export runs/squat -o out/squat_policy
        """,
    )
    export.add_argument("run", metavar="RUN", help="run folder (holds config.yaml and checkpoints/)")
    export.add_argument("-o", "--output", metavar="DIR", help="folder to write into (default RUN/export)")
    export.add_argument(
        "--iteration", type=nonnegative_int, metavar="N", help="export the checkpoint of iteration N (default: latest)"
    )
    export.set_defaults(handler=_export)


# -- argument types -------------------------------------------------------------------------------------------------


# -- config resolution ----------------------------------------------------------------------------------------------


def flag_overrides(args: argparse.Namespace) -> dict[str, Any]:
    """The flags of ``g1stack train`` as one override mapping (what ``load_config`` merges after the preset)."""
    out: dict[str, Any] = {}
    env: dict[str, Any] = {}
    runner: dict[str, Any] = {}
    if getattr(args, "method", None) is not None:
        out["method"] = args.method
    if args.motion:
        env["motions"] = list(args.motion)
    teachers = getattr(args, "teachers", None)
    if teachers:
        from g1stack.train.config_io import ConfigError

        if args.method not in (None, "intermimic"):
            raise ConfigError(f"--teachers: teachers are distilled by --method intermimic, not {args.method}")
        out["method"] = "intermimic"
        out["intermimic"] = {"teachers": list(teachers)}
        if not args.motion:
            from g1stack.train.distill.teachers import teacher_motion_files

            env["motions"] = teacher_motion_files(teachers)
    if args.num_envs is not None:
        env["num_envs"] = args.num_envs
    if args.reward is not None:
        env["reward"] = args.reward
    if args.randomization is not None:
        from g1stack.train.env.randomization import dr_preset

        env["randomization"] = dr_preset(args.randomization).as_dict()
    if args.iterations is not None:
        runner["num_iterations"] = args.iterations
    if args.seed is not None:
        runner["seed"] = args.seed  # the env is seeded from runner.seed too (training.build_env)
    if getattr(args, "eval_every", None) is not None:
        out["eval"] = {"every": args.eval_every}
    if env:
        out["env"] = env
    if runner:
        out["runner"] = runner
    return out


def resolve_config(args: argparse.Namespace, base: Path | None) -> TrainConfig:
    """defaults < ``base`` (a preset or the run's config.yaml) < the flags < each ``--set``, validated."""
    from g1stack.train.config_io import parse_override
    from g1stack.train.training import load_config

    overrides = [flag_overrides(args), *(parse_override(text) for text in args.overrides)]
    return load_config(base, overrides)


def default_run_dir(cfg: TrainConfig, now: float | None = None) -> Path:
    """``runs/<motion>-<YYYYmmdd-HHMMSS>`` (motions joined by ``+``), local time."""
    stems = "+".join(Path(m).stem for m in cfg.env.motions)
    stamp = time.strftime("%Y%m%d-%H%M%S", time.localtime(now))
    return Path(DEFAULT_RUNS_DIR) / f"{stems}-{stamp}"


def _holds_run(run_dir: Path) -> bool:
    """A config, metrics or a checkpoint from an earlier start: training fresh into it would mix two runs."""
    from g1stack.train.ppo.checkpoint import latest_checkpoint
    from g1stack.train.ppo.runner import METRICS_FILE
    from g1stack.train.training import CONFIG_FILE

    return (
        (run_dir / CONFIG_FILE).is_file()
        or (run_dir / METRICS_FILE).is_file()
        or latest_checkpoint(run_dir) is not None
    )


def _first_difference(a: Any, b: Any, where: str = "") -> str | None:
    """Dotted path of the first value that differs between two plain configs (None when equal)."""
    if isinstance(a, dict) and isinstance(b, dict):
        for key in list(a) + [k for k in b if k not in a]:
            found = _first_difference(a.get(key), b.get(key), f"{where}.{key}" if where else key)
            if found is not None:
                return found
        return None
    return None if a == b else where


# -- handlers -------------------------------------------------------------------------------------------------------


def _train(args: argparse.Namespace) -> int:
    from g1stack.contract.errors import G1StackError
    from g1stack.train.config_io import ConfigError

    if args.list_presets:
        return _list_presets()
    try:
        return _train_checked(args)
    except ConfigError as exc:  # a ValueError, not a G1StackError: give it the one-line treatment (exit 2)
        raise G1StackError(str(exc)) from None


def _list_presets() -> int:
    from g1stack.presets import list_presets, preset_summary, presets_root

    names = list_presets("train")
    width = max(map(len, names), default=0)
    for name in names:
        print(f"{name:<{width}}  {preset_summary(presets_root() / 'train' / f'{name}.yaml')}")
    print(f"\n{len(names)} presets in {presets_root() / 'train'}; use one with: g1stack train --config NAME")
    return 0


def _train_checked(args: argparse.Namespace) -> int:
    import yaml

    from g1stack.train.config_io import ConfigError
    from g1stack.train.ppo.checkpoint import latest_checkpoint
    from g1stack.train.training import CONFIG_FILE, load_config

    run_dir = Path(args.run) if args.run else None
    saved = None
    if args.resume:
        if run_dir is None:
            raise ConfigError("--resume needs --run DIR: the run folder to continue")
        if not (run_dir / CONFIG_FILE).is_file() or latest_checkpoint(run_dir) is None:
            raise ConfigError(
                f"{run_dir}: no checkpoint to resume from (a run writes one every runner.save_interval iterations "
                "and at its end); start a new run instead"
            )
        saved = load_config(run_dir / CONFIG_FILE)
    base = args.config if args.config else (run_dir / CONFIG_FILE if saved is not None else None)
    cfg = resolve_config(args, base)
    if saved is not None:
        # train() keeps the run's own settings on resume, all but the runner's: refuse a flag that would change
        # them rather than ignore it silently.
        mine, theirs = cfg.as_dict(), saved.as_dict()
        for section in ("runner", "eval"):
            del mine[section], theirs[section]
        diff = _first_difference(mine, theirs)
        if diff is not None:
            raise ConfigError(
                f"{diff}: differs from {run_dir / CONFIG_FILE}; a resumed run keeps its env, policy and ppo "
                "settings (only runner.* such as --iterations, and eval.*, may change): start a new --run for others"
            )

    if args.print_config:
        sys.stdout.write(yaml.safe_dump(cfg.as_dict(), sort_keys=False))
        return 0

    if len(cfg.env.motions) > 1 and not args.no_export:
        raise ConfigError(
            f"env.motions: {len(cfg.env.motions)} motions, but export writes single-clip policies (deploy tracks "
            "one motion); pass --no-export to train a multi-clip policy"
        )
    if run_dir is None:
        run_dir = default_run_dir(cfg)
    if not args.resume and _holds_run(run_dir):
        raise ConfigError(f"{run_dir} already holds a training run; pass --resume to continue it or pick a new --run")
    _check_motions(cfg.env.motions)

    _print_plan(cfg, run_dir, resume=args.resume)
    from g1stack.train.training import train

    try:
        train(
            cfg,
            run_dir,
            resume=args.resume,
            progress=not args.no_progress,
            tensorboard=not args.no_tensorboard,
            export=not args.no_export,
        )
    except KeyboardInterrupt:
        _print_interrupted(run_dir, cfg)
        return 130
    _print_done(run_dir, exported=not args.no_export)
    return 0


def _check_motions(motions: tuple[str, ...]) -> None:
    """Fail before building anything when a motion is neither a file nor a bundled name (MotionError)."""
    from g1stack.train.motion.library import resolve_motion

    for spec in motions:
        resolve_motion(spec)


def _print_plan(cfg: TrainConfig, run_dir: Path, *, resume: bool) -> None:
    env, ppo, runner = cfg.env, cfg.ppo, cfg.runner
    terms = env.randomization.active_terms()
    samples = ppo.num_steps_per_env * env.num_envs
    print(f"run: {run_dir}{' (resuming)' if resume else ''}")
    reward = env.reward if cfg.method in ("deepmimic", "intermimic") else cfg.method
    print(f"  method: {cfg.method}   motions: {', '.join(env.motions)}   reward: {reward}   start: {env.start_mode}")
    print(f"  envs: {env.num_envs}   iterations: {runner.num_iterations}   samples/iteration: {samples}")
    if cfg.method == "intermimic":
        d = cfg.intermimic
        print(f"  teachers: {', '.join(d.teachers)}   schedule: {d.schedule}   references: {d.student_reference}")
    print(f"  randomisation: {', '.join(terms) if terms else 'off'}")
    if cfg.warm_start.enabled and not resume:
        print(f"  warm start: {cfg.warm_start.steps_per_env} steps/env of reference actions before PPO")
    print(f"  config: {run_dir / 'config.yaml'}", flush=True)


def _print_done(run_dir: Path, *, exported: bool) -> None:
    from g1stack.train.training import EXPORT_DIR, POLICY_FILE

    policy = run_dir / EXPORT_DIR / POLICY_FILE
    print(f"trained: {run_dir}")
    print(f"  metrics: {run_dir / 'metrics.jsonl'}   plots: {run_dir / 'plots'}")
    if exported:
        print(f"  policy: {policy}")
    print("next:")
    print(f"  g1stack eval {run_dir}")
    if not exported:
        print(f"  g1stack export {run_dir}")
    print(f"  g1stack deploy --sim --policy {policy} --headless --duration 20 -o {run_dir / 'sim2sim'} --report")


def _print_interrupted(run_dir: Path, cfg: TrainConfig) -> None:
    from g1stack.train.ppo.checkpoint import latest_checkpoint

    last = latest_checkpoint(run_dir)
    err = sys.stderr
    if last is None:
        print(
            f"\ninterrupted before the first checkpoint (every {cfg.runner.save_interval} iterations): nothing to "
            f"resume; start again with a new --run",
            file=err,
        )
    else:
        print(f"\ninterrupted: the last checkpoint stays ({last})", file=err)
        print(f"resume with: g1stack train --run {run_dir} --resume", file=err)


def _export(args: argparse.Namespace) -> int:
    from g1stack.contract.errors import G1StackError
    from g1stack.train.config_io import ConfigError
    from g1stack.train.training import CONFIG_FILE, export_run

    run_dir = Path(args.run)
    if not (run_dir / CONFIG_FILE).is_file():
        raise G1StackError(f"{run_dir}: not a training run (no {CONFIG_FILE}); train one with `g1stack train`")
    try:
        onnx = export_run(run_dir, args.output, iteration=args.iteration)
    except ConfigError as exc:
        raise G1StackError(str(exc)) from None
    print(f"policy: {onnx}")
    for motion in sorted(onnx.parent.glob("*.npz")):
        print(f"motion: {motion}")
    print(f"next: g1stack deploy --sim --policy {onnx} --headless --duration 20 -o {run_dir / 'sim2sim'} --report")
    return 0
