"""Is the wall-clock projection honest? A short run predicts a run `--factor`× longer.

For each method: train `--short` frames and `--factor`× as many with the same settings, build the cost model
from the short run alone (`drq_pref.run.cost_model.measure`), project it onto the long run's schedule, and compare
with the long run's measured time (checkpoint writes left out of both). Target: within ±15 %.
Runs are reused when they exist, so an interrupted check resumes.

    python scripts/check_projection.py --task cartpole_balance --methods drqv2 policer --short 6000 \\
        --out docs/results/projection_check.json -- render_quality=fast precision=bf16 batch_size=64
"""
from __future__ import annotations

import argparse
import csv
import json
from dataclasses import replace
from pathlib import Path

from drq_pref.cli.wallclock import run_one
from drq_pref.foundations.timing import DEVICE_FIELDS
from drq_pref.run.cost_model import measure, project


def measured_seconds(run_dir: Path) -> dict[str, float]:
    with open(run_dir / "timing.csv", newline="") as f:
        last = list(csv.DictReader(f))[-1]
    phases = {k[:-2]: float(v) for k, v in last.items() if k.endswith("_s") and k not in DEVICE_FIELDS}
    total = float(last["total_time"])
    return {"total": total - phases["checkpoint"], "other": total - sum(phases.values()), **phases}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", default="cartpole_balance")
    parser.add_argument("--methods", nargs="+", default=["drqv2", "policer"])
    parser.add_argument("--short", type=int, default=6000, help="frames of the short run")
    parser.add_argument("--factor", type=int, default=3)
    parser.add_argument("--runs", type=Path, default=Path("runs/projection_check"))
    parser.add_argument("--out", type=Path)
    parser.add_argument("overrides", nargs="*", help="Hydra overrides for every run, after --")
    args = parser.parse_args()
    long_frames = args.short * args.factor
    results = []
    for method in args.methods:
        short = run_one(args.runs / "short", args.task, method, args.short, args.overrides)
        long = run_one(args.runs / "long", args.task, method, long_frames, args.overrides)
        run = measure(short, full_frames=long_frames)
        predicted = project(run.units, replace(run.schedule, frames=long_frames))
        actual = measured_seconds(long)
        row = {"method": method, "short_frames": args.short, "long_frames": long_frames,
               "predicted_s": sum(predicted.values()), "measured_s": actual["total"],
               "reset_rate_assumed": run.schedule.reset_rate if run.schedule.cer else None,
               "phases_predicted_s": predicted, "phases_measured_s": {k: actual.get(k, 0.0) for k in predicted}}
        row["error"] = row["predicted_s"] / row["measured_s"] - 1
        results.append(row)
        print(f"{method:8s} predicted {row['predicted_s']:8.0f} s  measured {row['measured_s']:8.0f} s  "
              f"error {100 * row['error']:+.1f} %")
        for phase in predicted:
            p, m = predicted[phase], row["phases_measured_s"][phase]
            if p or m:
                print(f"    {phase:16s} predicted {p:8.1f}  measured {m:8.1f}")
    if args.out:
        args.out.write_text(json.dumps({"task": args.task, "overrides": args.overrides, "results": results},
                                       indent=1))


if __name__ == "__main__":
    main()
