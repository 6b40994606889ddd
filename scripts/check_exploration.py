"""Does PEBBLE's unsupervised pre-training explore? States visited in 10,000 frames of the phase against 10,000
frames of uniform random actions, on pixel cartpole balance, where the simulator's state is read per step.

For each seed, two runs of the same length (the seed frames, then 10,000 frames) that stop before any feedback:
one pre-trains on the state entropy (`num_unsup_frames=10000`), the other stays in the seed phase, acting at random
(`num_seed_frames` and `num_expl_steps` covering the whole run). The spread is the number of distinct cells of cart position (0.1 m)
× pole angle (10°, wrapped) that the stored steps of those 10,000 frames fall in.

    python scripts/check_exploration.py --out docs/results/exploration_cartpole.json
"""
from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from drq_pref.foundations.machine import cpu_flags, cpu_name
from drq_pref.run.compose import compose
from drq_pref.run.trainer import Trainer

SEED_FRAMES = 4000
# action repeat 4 (cartpole's 1000 simulator steps make 250-step episodes) keeps the phase's 2,500 updates to
# minutes on a 2-core CPU; batch 64 for the same reason
COMMON = ["task=cartpole_balance", "method=pebble", "action_repeat=4", "batch_size=64", "render_quality=fast",
          "num_eval_episodes=0", "checkpoint_every_frames=0", "progress_bar=false", f"num_seed_frames={SEED_FRAMES}"]


def runs(frames: int) -> dict[str, list[str]]:
    """The two runs of `frames` frames after the seed frames: the phase, and random actions all along."""
    budget = f"num_train_frames={SEED_FRAMES + frames}"
    # random actions for the seed frames only (DrQ-v2 counts them in steps: at action repeat 4 its default of 2,000
    # steps would cover the first 4,000 frames of the phase too)
    return {"unsupervised": [budget, f"num_unsup_frames={frames}", f"num_expl_steps={SEED_FRAMES // 4}"],
            "random": [budget, f"num_seed_frames={SEED_FRAMES + frames}",
                       f"num_expl_steps={(SEED_FRAMES + frames) // 4}"]}


def cells(physics: np.ndarray) -> int:
    """Distinct (cart position, pole angle) cells of the given simulator states (qpos first)."""
    x = np.floor(physics[:, 0] / 0.1)
    angle = np.floor(((physics[:, 1] + np.pi) % (2 * np.pi)) / np.deg2rad(10))
    return len(set(zip(x.tolist(), angle.tolist())))


def visited(seed: int, extra: list[str], threads: int) -> dict:
    with tempfile.TemporaryDirectory() as work:
        trainer = Trainer(compose([*COMMON, *extra, f"seed={seed}", f"num_threads={threads}",
                                   f"run_dir={Path(work) / 'run'}"]))
        start = time.time()
        trainer.train()
        replay = trainer.replay
        # cartpole's episodes are 1,000 frames: the phase's rows start with the episode after the seed frames
        first = replay.episode_starts[SEED_FRAMES // 1000]
        physics = replay.physics[first:replay.total]
        return {"cells": cells(physics), "steps": len(physics), "seconds": time.time() - start,
                "updates": trainer.updates}


def main() -> None:
    parser = argparse.ArgumentParser(description="states visited by the unsupervised phase against random actions")
    parser.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3])
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--frames", type=int, default=10_000, help="frames of the phase (and of random actions)")
    parser.add_argument("--out", type=Path)
    args = parser.parse_args()
    plan = runs(args.frames)
    results = {name: {} for name in plan}
    for seed in args.seeds:
        for name, extra in plan.items():
            results[name][seed] = visited(seed, extra, args.threads)
            print(f"seed {seed} {name}: {results[name][seed]}", flush=True)
    ratios = [results["unsupervised"][s]["cells"] / results["random"][s]["cells"] for s in args.seeds]
    summary = {"command": "python scripts/check_exploration.py" + (f" --out {args.out}" if args.out else ""),
               "settings": COMMON, "runs": plan, "cpu": cpu_name(),
               "cpu_bf16": [f for f in ("amx_bf16", "avx512_bf16") if f in cpu_flags()], "threads": args.threads,
               "date": time.strftime("%Y-%m-%d"), "cell": "cart position 0.1 m x pole angle 10 degrees",
               "results": results, "cells_ratio_unsupervised_to_random": ratios,
               "median_ratio": statistics.median(ratios)}
    print(json.dumps({k: summary[k] for k in ("cells_ratio_unsupervised_to_random", "median_ratio")}))
    if args.out:
        args.out.write_text(json.dumps(summary, indent=1) + "\n")


if __name__ == "__main__":
    main()
