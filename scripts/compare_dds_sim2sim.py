"""Sim2sim over the robot's transport against the same run in-process: the robot profile, two ways (issue 19).

    .venv/bin/python scripts/compare_dds_sim2sim.py --out out/s2s [--repeats 3] [--policy g1_squat_deepmimic]

Per repeat, the same deploy profile (configs/deploy/unitree_dds_sim.yaml: g1_real.yaml with only interface and
domain changed) and the same policy run for ``--duration`` s (``--startup run --headless --report``):

- **dds**: against ``g1stack sim serve --transport dds --hold band --release-band-after R`` on loopback, domain 1
  (nothing else may use domain 1 on this machine meanwhile);
- **inproc**: the profile with ``hardware`` replaced by the sim backend (configs/hw/sim.yaml, real time) with the
  same band: hooked at the torso, released R s after the first command with a gain.

Writes OUT/summary.json and prints per figure both means and their ratio: max tilt (STAND + RUN, and RUN only),
joint RMS to the reference motion and to the command target, the targets' smoothness (mean and p99 |Δq*| per tick,
share above 5 Hz) and the writer's overrun share. Safety events after the run's end (the damped robot sitting
down at shutdown) are not counted. The runs are noisy: a real-time daemon on a shared machine.
"""

from __future__ import annotations

import argparse
import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import yaml

REPO = Path(__file__).resolve().parents[1]
PROFILE = REPO / "configs" / "deploy" / "unitree_dds_sim.yaml"
G1STACK = [sys.executable, "-m", "g1stack"]


def figures(report_dir: Path) -> dict[str, float | None]:
    """The compared figures of one run's report.json."""
    r = json.loads((report_dir / "report.json").read_text())
    tracking, smooth = r["tracking"], r["tracking"]["smoothness"]
    in_run = [e for e in r["safety_events"] if e["t_s"] <= r["duration_s"]]
    motion = tracking["motion"] or {}
    return {
        "run_s": r["time_in_state_s"]["RUN"],
        "safety_events": len(in_run),
        "max_tilt_deg": r["max_tilt_deg"],
        "max_tilt_run_deg": r["max_tilt_deg_run"],
        "motion_rms_rad": motion.get("rms_rad"),
        "target_rms_rad": tracking["rms_target_error_rad"],
        "smooth_mean_rad": smooth["mean_rad_per_tick"],
        "smooth_p99_rad": smooth["p99_rad_per_tick"],
        "share_above_5_hz": smooth["share_above_5_hz"],
        "writer_overrun_share": r["writer"]["overruns"] / max(1, r["writer"]["cycles"]),
    }


def deploy(profile: Path, policy: str, duration: float, out: Path) -> None:
    cmd = [*G1STACK, "deploy", "--profile", str(profile), "--policy", policy, "--startup", "run", "--headless",
           "--duration", str(duration), "--report", str(out), "--quiet"]  # fmt: skip
    subprocess.run(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, timeout=duration + 120, check=False)


def run_dds(out: Path, policy: str, duration: float, release_s: float) -> None:
    out.mkdir(parents=True, exist_ok=True)
    with open(out / "serve.log", "w") as log:
        server = subprocess.Popen(
            [*G1STACK, "sim", "serve", "--transport", "dds", "--hold", "band", "--release-band-after", str(release_s),
             "--domain", "1", "--interface", "lo", "--no-console", "--pelvis-log", str(out / "pelvis_server.npz")],
            stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT,
        )  # fmt: skip
        try:
            time.sleep(4.0)  # the server builds the MuJoCo G1 (~2 s)
            deploy(PROFILE, policy, duration, out)
        finally:
            server.send_signal(signal.SIGTERM)
            try:
                server.wait(timeout=10.0)
            except subprocess.TimeoutExpired:
                server.kill()
                server.wait(timeout=5.0)


def run_inproc(out: Path, policy: str, duration: float, release_s: float) -> None:
    profile = yaml.safe_load(PROFILE.read_text())
    profile["name"] = "unitree_dds_sim_inprocess"
    profile["hardware"] = {
        "profile": str(REPO / "configs" / "hw" / "sim.yaml"),
        "options": {"mode": "realtime", "hold": "band", "band_body": "torso_link", "band_release_after_s": release_s},
    }
    path = out.parent / f"{out.name}.yaml"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(yaml.safe_dump(profile, sort_keys=False))
    deploy(path, policy, duration, out)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=Path, default=Path("out/s2s"))
    parser.add_argument("--policy", default="g1_squat_deepmimic")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--duration", type=float, default=20.0, help="s per run")
    parser.add_argument("--release", type=float, default=4.0, help="band released this long after the first command")
    args = parser.parse_args()
    runs: dict[str, list[dict]] = {"dds": [], "inproc": []}
    for k in range(args.repeats):
        for kind, run in (("dds", run_dds), ("inproc", run_inproc)):
            out = args.out / f"{kind}_{k}"
            run(out, args.policy, args.duration, args.release)
            runs[kind].append(figures(out))
            print(f"{kind} {k}: {json.dumps(runs[kind][-1])}", flush=True)
    summary: dict[str, dict] = {}
    print(f"\n{'figure':22s} {'dds':>10s} {'in-process':>11s} {'dds/inproc':>11s}")
    for key in runs["dds"][0]:
        dds = [r[key] for r in runs["dds"] if r[key] is not None]
        inproc = [r[key] for r in runs["inproc"] if r[key] is not None]
        a, b = (float(np.mean(v)) if v else float("nan") for v in (dds, inproc))
        ratio = a / b - 1.0 if b else float("nan")
        summary[key] = {"dds": dds, "inproc": inproc, "dds_mean": a, "inproc_mean": b, "relative": ratio}
        print(f"{key:22s} {a:10.4g} {b:11.4g} {ratio * 100:+10.1f} %")
    (args.out / "summary.json").write_text(json.dumps({"runs": runs, "summary": summary}, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
