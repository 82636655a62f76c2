"""``g1stack motion retarget``: human mocap (BVH or keypoints) → a G1 reference motion, with a quality report.

:func:`add_arguments` fills the subparser (``train/motion/cli.py`` registers it); :func:`run` is its handler. The
module imports only argparse-level things at import time (mujoco, mink and matplotlib load inside the handler).

Writes ``OUTPUT`` (the clip, g1stack motion format), and into the report folder (``--report-dir``, default: the
output's folder) ``<stem>.quality.json``, ``<stem>.quality.png`` and, with ``--render``, ``<stem>_render/``
(side-by-side frames and a contact sheet).
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from g1stack.cli_format import add_mjcf_option, positive_float

FORMATS = ("bvh", "keypoints")
_SUFFIX_FORMATS = {".bvh": "bvh", ".npz": "keypoints"}


def _time(text: str) -> float:
    value = float(text)
    if not (math.isfinite(value) and value >= 0.0):
        raise argparse.ArgumentTypeError(f"must be a time ≥ 0 s, got {text}")
    return value


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The ``retarget`` subcommand's arguments."""
    parser.add_argument("src", metavar="SRC", help="BVH file, or keypoint .npz (positions T×J×3, joint_names, fps)")
    parser.add_argument("--format", choices=FORMATS, help="input format (default: .bvh → bvh, .npz → keypoints)")
    parser.add_argument(
        "--map",
        metavar="NAME_OR_YAML",
        help="retarget map: a name (configs/retarget/NAME.yaml) or a path (default: the one shipped map whose source "
        "joints the file has, e.g. cmu for a CMU BVH; refused, naming the candidates, when none or several fit)",
    )
    parser.add_argument("-o", "--output", required=True, help="g1stack motion file to write (.npz)")
    parser.add_argument(
        "--report-dir", metavar="DIR", help="folder for the quality JSON/PNG (default: the output's folder)"
    )
    parser.add_argument("--report", dest="report_dir", metavar="DIR", help=argparse.SUPPRESS)  # old name, one release
    parser.add_argument("--start", type=_time, default=0.0, help="first source time to use, s (default 0)")
    parser.add_argument("--end", type=_time, help="last source time to use, s (default: the end)")
    parser.add_argument("--fps", type=positive_float, help="output frame rate, Hz (default: the map's, 50)")
    parser.add_argument("--unit-m", type=positive_float, help="metres per source unit (default: the map's)")
    parser.add_argument("--up", choices=("y", "z"), help="up axis of the source file (default: the map's)")
    parser.add_argument("--lowpass-hz", type=positive_float, help="zero-phase low-pass of joints and root, Hz")
    parser.add_argument("--no-plots", action="store_true", help="skip the quality PNG")
    parser.add_argument("--render", action="store_true", help="also render side-by-side PNG frames (slow, GL)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    add_mjcf_option(parser)


def run(args: argparse.Namespace) -> int:
    """The handler: read, retarget, save, report, validate. 0 when the clip validates, 1 otherwise."""
    src = Path(args.src)
    fmt = args.format or _SUFFIX_FORMATS.get(src.suffix.lower())
    if fmt is None:
        print(
            f"g1stack: error: cannot tell the format of {src.name}; pass --format bvh or --format keypoints",
            file=sys.stderr,
        )
        return 2
    if args.end is not None and args.end <= args.start:
        print(f"g1stack: error: --end {args.end:g} must be after --start {args.start:g}", file=sys.stderr)
        return 2
    if args.render:
        from g1stack.sim.render import choose_gl_backend

        choose_gl_backend()  # before mujoco is imported

    if not src.is_file():
        print(f"g1stack: error: {src}: no such file", file=sys.stderr)
        return 2

    import dataclasses

    from g1stack.contract.motion import save_motion, validate_against_robot
    from g1stack.presets import resolve_preset
    from g1stack.train.retarget.mapping import load_map

    if args.map is None:
        map_path = choose_map(_source_joint_names(src, fmt))
        print(f"retarget: --map {map_path.stem} (the only shipped map whose source joints {src.name} has)",
              file=sys.stderr)  # fmt: skip
    else:
        map_path = resolve_preset("retarget", args.map)
    cfg = load_map(map_path)
    changes: dict[str, object] = {}
    if args.fps is not None:
        changes["fps"] = args.fps
    if args.lowpass_hz is not None:
        changes["lowpass_hz"] = args.lowpass_hz
    if changes:
        cfg = dataclasses.replace(cfg, **changes)
    unit_m = args.unit_m if args.unit_m is not None else cfg.unit_m
    up = args.up or cfg.up
    if fmt == "bvh":
        from g1stack.train.retarget.bvh import read_bvh

        source = read_bvh(src, unit_m=unit_m, up=up).to_source()
    else:
        from g1stack.train.retarget.keypoints import read_keypoints

        source = read_keypoints(src, unit_m=unit_m if args.unit_m is not None else 1.0, up=args.up or "z")
    source = source.slice_time(args.start, args.end)
    cfg.check_source(source.joint_names)  # before the model is built: a wrong map fails fast

    from g1stack.contract.g1_constants import g1_robot_spec
    from g1stack.sim.g1_model import build_g1_model
    from g1stack.train.motion.fk import MotionKinematics
    from g1stack.train.retarget.pipeline import retarget
    from g1stack.train.retarget.quality import measure, write_plots, write_report

    robot = g1_robot_spec()
    kin = MotionKinematics(build_g1_model(robot, args.mjcf), robot)
    progress = None
    bars = []
    if not args.no_progress:
        from tqdm import tqdm

        bars: list[tqdm] = []  # made at the first frame, when the total is known (no empty bar printed first)

        def progress(done: int, total: int) -> None:
            if not bars:
                bars.append(tqdm(total=total, desc=f"retarget {src.name}", unit="frame", file=sys.stderr))
            bars[0].update(done - bars[0].n)

    try:
        result = retarget(source, cfg, kin=kin, progress=progress)
    finally:
        for bar in bars:
            bar.close()
    out = save_motion(result.clip, args.output)
    report_dir = Path(args.report_dir) if args.report_dir else out.parent
    report, series = measure(result, kin.model, robot, tolerance_m=cfg.ground_tolerance_m)
    issues = validate_against_robot(result.clip, robot)
    report["output"] = str(out)
    report["sha256"] = result.clip.sha256
    report["validation"] = [str(i) for i in issues]
    report_path = write_report(report, report_dir / f"{out.stem}.quality.json")
    written = [str(report_path)]
    if not args.no_plots:
        written.append(
            str(
                write_plots(
                    series,
                    report_dir / f"{out.stem}.quality.png",
                    feet=result.targets.foot_bodies,
                    bodies=result.targets.body_names,
                    title=f"{src.name} → {out.name}",
                )
            )
        )
    if args.render:
        from g1stack.train.retarget.render import render_side_by_side

        rendered = render_side_by_side(
            result.qpos,
            result.targets.source_positions,
            report_dir / f"{out.stem}_render",
            fps=result.clip.fps,
            bones=source.bones,
            model=kin.model,
        )
        written.append(rendered["contact_sheet"])
    print(format_summary(report))
    for path in written:
        print(f"  wrote {path}")
    for issue in issues:
        print(f"  {issue}")
    return 1 if any(i.severity == "error" for i in issues) else 0


def _source_joint_names(src: Path, fmt: str) -> tuple[str, ...]:
    """The source file's joint names (units and up axis do not matter for names)."""
    if fmt == "bvh":
        from g1stack.train.retarget.bvh import read_bvh

        return tuple(read_bvh(src).to_source().joint_names)
    from g1stack.train.retarget.keypoints import read_keypoints

    return tuple(read_keypoints(src).joint_names)


def choose_map(joint_names: tuple[str, ...] | list[str]) -> Path:
    """The shipped retarget map (configs/retarget/) that reads only joints in ``joint_names``, when exactly one does.

    Raises G1StackError naming every shipped map and why it does not fit (none fits), or the ones that fit
    (several do): then ``--map`` must choose."""
    from g1stack.contract.errors import G1StackError, SpecError
    from g1stack.presets import list_presets, resolve_preset
    from g1stack.train.retarget.mapping import load_map

    fits: list[Path] = []
    misses: list[str] = []
    for name in list_presets("retarget"):
        path = resolve_preset("retarget", name)
        try:
            load_map(path).check_source(joint_names)
        except SpecError as exc:
            misses.append(f"{name} ({exc.message})")
            continue
        fits.append(path)
    if len(fits) == 1:
        return fits[0]
    if fits:
        raise G1StackError(
            f"motion retarget: several shipped maps fit the source's joints ({', '.join(p.stem for p in fits)}); "
            "choose one with --map NAME"
        )
    raise G1StackError(
        "motion retarget: no shipped map fits the source's joints; give --map YAML (docs/retarget.md). "
        f"Candidates: {'; '.join(misses) or 'none shipped'}"
    )


def format_summary(report: dict) -> str:
    """Human-readable lines of a quality report."""
    g, jl, tr, sc = report["ground"], report["joint_limits"], report["tracking_m"], report["self_collision"]
    skate = report["foot_skating_m_s"]["all"]
    return "\n".join(
        [
            f"{report['output']}: {report['frames']} frames at {report['fps']:g} fps ({report['duration_s']:.2f} s) "
            f"from {report['source_frames']} source frames in {report['seconds']:.1f} s "
            f"({report['source_frames_per_s']:.0f} source frames/s); scale {report['scale']:.3f}",
            f"  stance-foot speed mean {skate['mean']:.3f} / p95 {skate['p95']:.3f} / max {skate['max']:.3f} m/s; "
            f"penetration max {g['penetration_max_m'] * 100:.2f} cm; "
            f"stance float max {g['stance_float_max_m'] * 100:.2f} cm",
            f"  closest to a hard limit {jl['hard']['min_rad']:.3f} rad ({jl['hard']['joint']}); "
            f"soft {jl['soft']['min_rad']:.3f} rad; keypoint error mean {tr['mean'] * 100:.1f} cm; "
            f"self-collision frames {sc['frames']}",
        ]
    )
