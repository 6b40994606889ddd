"""What the unsupervised phase costs: its update against a normal DrQ-v2 update, and its k-nearest-neighbour
distances by matrix products against the official broadcast form, side by side in one process.

At `--features` recorded frames (7,000 by default) and batch 256 on 84-pixel frames: interleaved rounds, medians,
ratios. The kNN forms are checked to agree (the k-th distances within 1e-4 relative) before they are timed.

    python scripts/bench_unsupervised.py --rounds 5 --out docs/results/unsupervised_speed.json
"""
from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path

import numpy as np
import torch
from bench_update import synthetic_batch

from drq_pref import DrQV2Agent
from drq_pref.foundations.machine import cpu_flags, cpu_name
from drq_pref.rl.settings import UnsupervisedSettings
from drq_pref.rl.unsupervised import StateEntropy, UnsupervisedPhase, kth_nearest_distance
from drq_pref.run.allocator import keep_freed_memory


def official_kth(queries: torch.Tensor, recorded: torch.Tensor, k: int) -> torch.Tensor:
    """The official form: distances by broadcasting in chunks of 1,000 recorded rows, then `kthvalue`."""
    dists = [torch.norm(queries[:, None, :] - recorded[None, lo:lo + 1000, :], dim=-1, p=2)
             for lo in range(0, len(recorded), 1000)]
    return torch.kthvalue(torch.cat(dists, 1), k, dim=1).values[:, None]


class Frames:
    """A replay's view the phase reads: `total` steps of random frames."""

    def __init__(self, count: int, rng: np.random.Generator):
        self.frames = rng.integers(0, 256, (count, 3, 84, 84), dtype=np.uint8)
        self.total = count

    def newest_frames(self, first: int, end: int) -> np.ndarray:
        return self.frames[first:end]


def timed(fn, rounds: list[float]) -> None:
    start = time.perf_counter()
    fn()
    rounds.append(time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--features", type=int, default=7000)
    parser.add_argument("--batch-size", type=int, default=256)
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--threads", type=int, default=0, help="torch threads; 0 = torch's default")
    parser.add_argument("--out", type=Path)
    args = parser.parse_args()
    keep_freed_memory()
    if args.threads:
        torch.set_num_threads(args.threads)
    rng = np.random.default_rng(0)
    batch = synthetic_batch(args.batch_size, 6, rng)
    agent = DrQV2Agent((9, 84, 84), (6,), "cpu")
    entropy = StateEntropy((3, 84, 84), args.features, agent.device, 32, UnsupervisedSettings(), seed=0)
    replay = Frames(args.features, rng)
    entropy.record(replay)
    phase = UnsupervisedPhase(None, entropy, agent, replay)

    queries = entropy.encoder(torch.as_tensor(batch["obs"][:, -3:]))
    recorded = entropy.features[:entropy.recorded]
    ours, theirs = kth_nearest_distance(queries, recorded, 6), official_kth(queries, recorded, 6)
    agreement = float(((ours - theirs).abs() / theirs.abs().clamp_min(1e-12)).max())
    assert agreement < 1e-4, agreement

    for _ in range(2):  # warm-up
        agent.update_on_device(batch, 10_000)
        phase.update(batch, 10_000)
    seconds: dict[str, list[float]] = {"update": [], "unsupervised update": [], "kNN (matrix products)": [],
                                       "kNN (official broadcast)": []}
    for _ in range(args.rounds):
        timed(lambda: agent.update_on_device(batch, 10_001), seconds["update"])
        timed(lambda: phase.update(batch, 10_001), seconds["unsupervised update"])
        timed(lambda: kth_nearest_distance(queries, recorded, 6), seconds["kNN (matrix products)"])
        timed(lambda: official_kth(queries, recorded, 6), seconds["kNN (official broadcast)"])
    medians = {name: statistics.median(v) for name, v in seconds.items()}
    result = {"command": f"python scripts/bench_unsupervised.py --rounds {args.rounds}"
                         + (f" --threads {args.threads}" if args.threads else ""),
              "machine": {"cpu": cpu_name(), "bf16": [f for f in ("amx_bf16", "avx512_bf16") if f in cpu_flags()],
                          "threads": torch.get_num_threads(), "torch": torch.__version__, "precision": "fp32"},
              "date": time.strftime("%Y-%m-%d"), "features": args.features, "batch_size": args.batch_size,
              "knn_max_relative_difference": agreement, "median_s": medians, "all_s": seconds,
              "unsupervised_update_over_update": medians["unsupervised update"] / medians["update"],
              "official_knn_over_ours": medians["kNN (official broadcast)"] / medians["kNN (matrix products)"]}
    for name, value in medians.items():
        print(f"{name:28s} {value * 1000:9.1f} ms")
    print(f"unsupervised update / update: {result['unsupervised_update_over_update']:.2f}x; "
          f"official kNN / ours: {result['official_knn_over_ours']:.1f}x; kNN agree within {agreement:.1e}")
    if args.out:
        args.out.write_text(json.dumps(result, indent=1) + "\n")


if __name__ == "__main__":
    main()
