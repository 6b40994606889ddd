"""The first-run page's second step, as printed there: DrQ-v2 on pixel cartpole balance until it visibly learns.

Trains `STEP` (the page's command; a docs test holds the two equal), resumable, then copies its eval.csv and
timing.csv to docs/results/ and draws the evaluation return against frames and against minutes of wall-clock,
with the machine the run's own run_info.json names.

    python scripts/check_first_run_step.py               # trains (or resumes), then records and plots
    python scripts/check_first_run_step.py --plot-only   # from the committed records
"""
from __future__ import annotations

import argparse
import csv
import datetime
import json
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RUN = ROOT / "runs" / "first_run_step" / "drqv2"
OUT = ROOT / "docs" / "results"
# DrQ-v2's own settings but a batch of 64 (its 256 costs some four times as much an update on a 2-core CPU),
# evaluated every 5,000 frames so the rise shows.
FRAMES = 40_000
STEP = ["task=cartpole_balance", "method=drqv2", "batch_size=64", f"num_train_frames={FRAMES}", "render_quality=fast",
        "eval_every_frames=5000"]
NATIVE_BF16 = ("amx_bf16", "avx512_bf16")


def train() -> None:
    resume = any((RUN / name / "meta.json").exists() for name in ("checkpoint", "checkpoint.old"))
    if resume and json.loads((RUN / "checkpoint" / "meta.json").read_text())["frame"] >= FRAMES:
        return
    cmd = [sys.executable, "-m", "drq_pref.cli.train", *STEP, "progress_bar=false", f"run_dir={RUN}",
           f"resume={str(resume).lower()}"]
    print(" ".join(cmd), flush=True)
    if subprocess.run(cmd).returncode != 0:
        raise SystemExit("the run stopped before its end; run this script again to resume it")


def record() -> dict:
    """The committed copies, refreshed from the run where it is here; the machine from its run_info.json."""
    if (RUN / "eval.csv").exists():
        for name in ("eval", "timing"):
            shutil.copy(RUN / f"{name}.csv", OUT / f"first_run_step_{name}.csv")
        info = json.loads((RUN / "run_info.json").read_text())
        made = {"command": "drq-pref-train " + " ".join(STEP), "script": "python scripts/check_first_run_step.py",
                "cpu": info["cpu"], "native_bf16_flags": [f for f in NATIVE_BF16 if f in info["cpu_flags"]],
                "torch_threads": info["torch_threads"], "precision": info["precision"],
                "renderer": info["gl"]["renderer"], "torch": info["versions"]["torch"],
                "git_commit": info["versions"]["git_commit"],
                "date": datetime.date.fromtimestamp((RUN / "eval.csv").stat().st_mtime).isoformat()}
        (OUT / "first_run_step.json").write_text(json.dumps(made, indent=1) + "\n")
    return json.loads((OUT / "first_run_step.json").read_text())


def evaluations() -> list[dict[str, float]]:
    with open(OUT / "first_run_step_eval.csv", newline="") as f:
        return [{"frame": float(r["frame"]), "return": float(r["episode_return"]),
                 "minutes": float(r["total_time"]) / 60} for r in csv.DictReader(f)]


def plot(made: dict) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    got = evaluations()
    fig, (by_frames, by_minutes) = plt.subplots(1, 2, figsize=(10, 3.6), sharey=True)
    by_frames.plot([e["frame"] for e in got], [e["return"] for e in got], "o-")
    by_frames.set(xlabel="frames", ylabel="mean eval return (10 episodes)", ylim=(0, 1050))
    by_minutes.plot([e["minutes"] for e in got], [e["return"] for e in got], "o-")
    by_minutes.set(xlabel="minutes of wall-clock")
    bf16 = f" ({', '.join(made['native_bf16_flags'])})" if made["native_bf16_flags"] else ""
    fig.suptitle(f"DrQ-v2, pixel cartpole balance, batch 64, seed 1: 2-core {made['cpu']}{bf16}, "
                 f"{made['precision']}, {made['date']}", fontsize=10)
    fig.tight_layout()
    fig.savefig(OUT / "first_run_step.png", dpi=110)
    for e in got:
        print(f"{e['frame']:>7.0f} frames  {e['minutes']:5.1f} min  return {e['return']:.0f}")


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description="the first-run page's learning step, trained and plotted")
    parser.add_argument("--plot-only", action="store_true", help="draw from the committed records, train nothing")
    args = parser.parse_args()
    if not args.plot_only:
        train()
    plot(record())
