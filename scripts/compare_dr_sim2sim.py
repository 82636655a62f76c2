"""Sim2sim of two exported policies on robots neither saw in training: the actuator + latency DR ablation.

    .venv/bin/python scripts/compare_dr_sim2sim.py WITH.onnx WITHOUT.onnx --out out/dr_ablation [--repeats 2]

Each policy runs through the deploy daemon (`g1stack deploy --backend sim --policy P --headless`, real time) on
the same list of perturbed robots — gains, motor strength and command latency beyond the training ranges, heavier
links, slippery feet — and the frame-0 evaluation (`g1stack eval`) on fresh draws of the default randomisation.
Writes OUT/summary.json (per run: fell, max tilt, joint tracking RMS to the reference; per policy: runs survived)
and prints a table. Ratios and counts only; the runs are noisy (real-time daemon on a shared machine).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

PERTURBATIONS: dict[str, dict[str, float]] = {
    "nominal": {},
    "gains_x0.8": {"kp": 0.8, "kd": 0.8},
    "effort_x0.8": {"effort": 0.8},
    "latency_30ms": {"latency": 0.03},
    "heavy_slippery": {"mass": 1.15, "friction": 0.4},
    "gains_x1.2_latency_25ms": {"kp": 1.2, "kd": 1.2, "latency": 0.025},
}
"""Robots outside the training ranges (kp/kd/effort ×0.9–1.1, latency 0–20 ms, mass ×0.9–1.1, friction 0.3–1.2)."""

HARSH: dict[str, dict[str, float]] = {
    "gains_x0.6": {"kp": 0.6, "kd": 0.6},
    "latency_50ms": {"latency": 0.05},
    "latency_70ms": {"latency": 0.07},
    "effort_x0.6_mass_x1.2": {"effort": 0.6, "mass": 1.2},
    "gains_x0.7_latency_40ms": {"kp": 0.7, "kd": 0.7, "latency": 0.04},
}
"""Far outside the training ranges (``--harsh``): where the two policies start to fall."""


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("with_policy", help="ONNX trained with actuator + latency randomisation")
    parser.add_argument("without_policy", help="ONNX trained without them")
    parser.add_argument("--out", required=True, help="output folder")
    parser.add_argument("--repeats", type=int, default=1, help="daemon runs per perturbation (default 1)")
    parser.add_argument("--episodes", type=int, default=32, help="frame-0 evaluation episodes (default 32)")
    parser.add_argument("--harsh", action="store_true", help="the HARSH robots instead of PERTURBATIONS")
    args = parser.parse_args()

    from g1stack.train.eval import evaluate_onnx, sim2sim_eval

    out = Path(args.out)
    robots = HARSH if args.harsh else PERTURBATIONS
    summary: dict[str, object] = {"perturbations": robots, "policies": {}}
    for label, policy in (("with_actuator_latency_dr", args.with_policy), ("without", args.without_policy)):
        runs = []
        for name, perturbation in robots.items():
            for k in range(args.repeats):
                report = sim2sim_eval(policy, report_dir=out / label / f"{name}_{k}", perturbation=perturbation,
                                      plots=False)  # fmt: skip
                motion = (report.get("tracking") or {}).get("motion") or {}
                runs.append({
                    "perturbation": name,
                    "fell": bool(report.get("fell")),
                    "max_tilt_deg": report.get("max_tilt_deg_run"),
                    "joint_rms_rad": motion.get("rms_rad"),
                    "safety_events": report.get("safety_event_count"),
                })  # fmt: skip
        ev = evaluate_onnx(policy, episodes=args.episodes, seed=123, randomization="default")
        summary["policies"][label] = {
            "policy": str(policy),
            "sim2sim_runs": runs,
            "sim2sim_survived": sum(not r["fell"] for r in runs),
            "sim2sim_total": len(runs),
            "eval_success_rate": ev["success_rate"],
            "eval_body_pos_error_m": ev["body_pos_error_m"]["mean"],
            "eval_joint_error_rad": ev["joint_error_rad"]["mean"],
        }
    out.mkdir(parents=True, exist_ok=True)
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    for label, p in summary["policies"].items():
        survived = f"{p['sim2sim_survived']}/{p['sim2sim_total']}"
        error_cm = p["eval_body_pos_error_m"] * 100
        print(f"{label:28s} survived {survived}  eval success {p['eval_success_rate']:.2f} body {error_cm:.1f} cm")
        for r in p["sim2sim_runs"]:
            rms = "—" if r["joint_rms_rad"] is None else f"{r['joint_rms_rad']:.3f}"
            print(f"    {r['perturbation']:26s} fell={r['fell']!s:5s} joint rms {rms} rad  tilt {r['max_tilt_deg']}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
