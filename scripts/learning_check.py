"""Does it learn: DrQ-v2 on pixel cartpole_balance for 60k frames on this machine's CPU.

Resumable: run it again after an interruption and it continues from the last checkpoint. When training is
done it copies eval.csv to docs/results/ and plots it against DrQ-v2's published curve (anchors).

    python scripts/learning_check.py            # train (or resume), then plot
    python scripts/learning_check.py --plot-only
"""
from __future__ import annotations

import argparse
import csv
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RUN_DIR = ROOT / "runs" / "learning_check" / "cartpole_balance_seed1"
OUT = ROOT / "docs" / "results"
ANCHOR = ROOT.parent / "shared" / "anchors" / "dmc_cartpole_balance.csv"
OVERRIDES = ["task=cartpole_balance", "method=drqv2", "seed=1", "num_train_frames=60000", "render_quality=fast",
             "precision=bf16", "eval_every_frames=10000", "num_eval_episodes=10", "checkpoint_every_frames=10000",
             "num_threads=2", "progress_bar=false", f"run_dir={RUN_DIR}"]


def train() -> None:
    resume = (RUN_DIR / "checkpoint" / "meta.json").exists() or (RUN_DIR / "checkpoint.old" / "meta.json").exists()
    cmd = [str(Path(sys.executable).with_name("drq-pref-train")), *OVERRIDES, f"resume={str(resume).lower()}"]
    print(" ".join(cmd), flush=True)
    subprocess.run(cmd, check=True)


def read(path: Path, x: str, y: str) -> list[tuple[float, float]]:
    with open(path, newline="") as f:
        return [(float(r[x]), float(r[y])) for r in csv.DictReader(f) if r.get(y)]


def plot() -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    OUT.mkdir(parents=True, exist_ok=True)
    shutil.copy(RUN_DIR / "eval.csv", OUT / "learning_check_cartpole_balance_eval.csv")
    ours = read(RUN_DIR / "eval.csv", "frame", "episode_return")
    fig, ax = plt.subplots(figsize=(6, 4))
    if ANCHOR.exists():
        rows = read(ANCHOR, "frame", "episode_reward")
        frames = sorted({f for f, _ in rows if f <= 100_000})
        mean = [np.mean([r for f2, r in rows if f2 == f]) for f in frames]
        ax.plot(frames, mean, "k--", label="DrQ-v2 published (mean of 10 seeds)")
    ax.plot([f for f, _ in ours], [r for _, r in ours], "o-", label="drq_pref, seed 1 (CPU, bf16, fast render)")
    ax.axhline(800, color="grey", lw=0.8, ls=":", label="target 800 at 60k")
    ax.set(xlabel="frames", ylabel="mean eval return (10 episodes)", title="pixel cartpole_balance", xlim=(0, 62_000))
    ax.legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    fig.savefig(OUT / "learning_check_cartpole_balance.png", dpi=120)
    print("\n".join(f"frame {int(f):>6}: return {r:7.1f}" for f, r in ours))


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description="DrQ-v2 learning check on pixel cartpole_balance")
    parser.add_argument("--plot-only", action="store_true")
    if not parser.parse_args().plot_only:
        train()
    plot()
