"""Retargeting speed and quality on the two CMU clips (131_01 walk, 131_03 hop) with configs/retarget/cmu.yaml.

    .venv/bin/python scripts/bench_retarget.py [--data ../shared/data/mocap/cmu] [--out DIR]

Prints one JSON object: per clip the speed (source frames processed per second: the median over the run of the
per-output-frame rate of the IK, and the whole retarget's rate including targets, corrections and FK) and the quality
figures of ``g1stack.train.retarget.quality`` (foot skating, ground, joint-limit margins, tracking, self-collisions).
With ``--out`` it also writes each clip (``<name>.npz``) and its report (``<name>.quality.json``/``.png``) there.
CPU only, one process; on a shared machine the speed is noisy.
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from pathlib import Path

import numpy as np

CLIPS = {"walk": "131_01_walk.bvh", "hop": "131_03_hop.bvh"}
ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--data", type=Path, default=ROOT.parent / "shared" / "data" / "mocap" / "cmu")
    parser.add_argument("--map", type=Path, default=ROOT / "configs" / "retarget" / "cmu.yaml")
    parser.add_argument("--out", type=Path, help="also write the clips and reports here")
    args = parser.parse_args()

    from g1stack.contract.g1_constants import g1_robot_spec
    from g1stack.contract.motion import save_motion, validate_against_robot
    from g1stack.train.motion.fk import MotionKinematics
    from g1stack.train.retarget.bvh import read_bvh
    from g1stack.train.retarget.ik import RetargetIK
    from g1stack.train.retarget.mapping import load_map
    from g1stack.train.retarget.pipeline import retarget
    from g1stack.train.retarget.quality import measure, write_plots, write_report

    cfg = load_map(args.map)
    robot = g1_robot_spec()
    kin = MotionKinematics(robot=robot)
    ik = RetargetIK(cfg, kin.model, robot)  # built once (model copy, tasks): not part of the per-clip time
    out: dict[str, object] = {
        "map": str(args.map.relative_to(ROOT)) if args.map.is_relative_to(ROOT) else str(args.map),
        "machine": f"{platform.machine()}, {__import__('os').cpu_count()} CPU(s)",
        "clips": {},
    }
    for name, file in CLIPS.items():
        source = read_bvh(args.data / file, unit_m=cfg.unit_m, up=cfg.up).to_source()
        stamps: list[float] = []

        def stamp(done: int, total: int, stamps: list[float] = stamps) -> None:
            stamps.append(time.perf_counter())

        result = retarget(source, cfg, kin=kin, ik=ik, progress=stamp)
        per_frame = np.diff(stamps)  # s per output frame (IK)
        src_per_out = source.fps / cfg.fps  # source frames covered by one output frame
        report, series = measure(result, kin.model, robot, tolerance_m=cfg.ground_tolerance_m)
        errors = [str(i) for i in validate_against_robot(result.clip, robot) if i.severity == "error"]
        out["clips"][name] = {  # type: ignore[index]
            "file": file,
            "source_frames": source.num_frames,
            "output_frames": result.clip.num_frames,
            "speed": {
                "ik_source_fps_median": float(np.median(src_per_out / per_frame)),
                "total_source_fps": source.num_frames / result.seconds,
                "total_seconds": result.seconds,
                "ik_iterations_mean": float(result.ik.iterations.mean()),
            },
            "quality": {
                "stance_foot_speed_m_s": report["foot_skating_m_s"]["all"],
                "penetration_max_m": report["ground"]["penetration_max_m"],
                "stance_float_max_m": report["ground"]["stance_float_max_m"],
                "hard_limit_margin_min_rad": report["joint_limits"]["hard"]["min_rad"],
                "soft_limit_margin_min_rad": report["joint_limits"]["soft"]["min_rad"],
                "tracking_mean_m": report["tracking_m"]["mean"],
                "tracking_feet_mean_m": float(
                    np.mean([report["tracking_m"]["per_body"][f]["mean"] for f in result.targets.foot_bodies])
                ),
                "self_collision_frames": report["self_collision"]["frames"],
                "max_joint_speed_rad_s": report["max_joint_speed"]["rad_s"],
                "validation_errors": errors,
            },
        }
        if args.out:
            path = save_motion(result.clip, args.out / f"{name}.npz")
            report["output"] = str(path)
            write_report(report, args.out / f"{name}.quality.json")
            write_plots(
                series,
                args.out / f"{name}.quality.png",
                feet=result.targets.foot_bodies,
                bodies=result.targets.body_names,
                title=f"{file} → {name}.npz",
            )
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
