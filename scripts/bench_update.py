"""Agent updates per second: channels-last fp32 and bf16 against a plain fp32 NCHW build, in one run.

The three builds share architecture and batch; their updates are interleaved round by round so that load
from other processes hits all of them alike, and the medians are compared as ratios.

    python scripts/bench_update.py --batch-size 256 --rounds 7 --out docs/results/update_speed.json
"""
from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path

import numpy as np
import torch

from drq_pref import DrQV2Agent
from drq_pref.run.allocator import keep_freed_memory
from drq_pref.foundations.machine import cpu_name

BUILDS = {"fp32_nchw (baseline)": ("fp32", False, False), "fp32_channels_last": ("fp32", True, False),
          "bf16_channels_last": ("bf16", True, False)}
COMPILED = {"bf16_channels_last_compiled": ("bf16", True, True)}  # with --compile


def synthetic_batch(batch_size: int, action_dim: int, rng: np.random.Generator) -> dict[str, np.ndarray]:
    obs = lambda: rng.integers(0, 256, (batch_size, 9, 84, 84), dtype=np.uint8)  # noqa: E731
    return {
        "obs": obs(), "next_obs": obs(),
        "action": rng.uniform(-1, 1, (batch_size, action_dim)).astype(np.float32),
        "reward": rng.uniform(0, 1, batch_size).astype(np.float32),
        "discount": np.full(batch_size, 0.99, np.float32),
    }



def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--batch-size", type=int, default=256)
    parser.add_argument("--action-dim", type=int, default=6)
    parser.add_argument("--rounds", type=int, default=7)
    parser.add_argument("--updates-per-round", type=int, default=3)
    parser.add_argument("--device", default="auto")
    parser.add_argument("--default-malloc", action="store_true", help="leave glibc malloc as it is")
    parser.add_argument("--compile", action="store_true", help="add the torch.compile build (compile=true)")
    parser.add_argument("--threads", type=int, default=0, help="torch threads; 0 = torch's default")
    parser.add_argument("--out", type=Path)
    args = parser.parse_args()
    malloc_tuned = False if args.default_malloc else keep_freed_memory()
    if args.threads:
        torch.set_num_threads(args.threads)

    rng = np.random.default_rng(0)
    batch = synthetic_batch(args.batch_size, args.action_dim, rng)
    agents = {
        name: DrQV2Agent((9, 84, 84), (args.action_dim,), args.device, precision=p, channels_last=cl, compile=c)
        for name, (p, cl, c) in (BUILDS | (COMPILED if args.compile else {})).items()
    }
    for agent in agents.values():  # warm-up: allocator, oneDNN primitive caches, compilation
        agent.update(batch, 10_000)
        agent.update(batch, 10_001)
    seconds: dict[str, list[float]] = {name: [] for name in agents}
    step = 10_002  # the step moves as in training, so the exploration std changes between updates
    for _ in range(args.rounds):
        for name, agent in agents.items():
            start = time.perf_counter()
            for _ in range(args.updates_per_round):
                agent.update(batch, step)
                step += 1
            if agent.device.type == "cuda":
                torch.cuda.synchronize()
            seconds[name].append((time.perf_counter() - start) / args.updates_per_round)
    base = statistics.median(seconds["fp32_nchw (baseline)"])
    result = {
        "command": f"python scripts/bench_update.py --batch-size {args.batch_size} --rounds {args.rounds}"
                   + (" --default-malloc" if args.default_malloc else "") + (" --compile" if args.compile else "")
                   + (f" --threads {args.threads}" if args.threads else ""),
        "malloc_tuned": malloc_tuned,
        "machine": {"cpu": cpu_name(), "threads": torch.get_num_threads(), "device": str(next(iter(agents.values())).device),
                    "torch": torch.__version__},
        "batch_size": args.batch_size,
        "builds": {
            name: {"median_s_per_update": statistics.median(s), "updates_per_s": 1 / statistics.median(s),
                   "speedup_vs_baseline": base / statistics.median(s), "all_s": s}
            for name, s in seconds.items()
        },
    }
    for name, row in result["builds"].items():
        print(f"{name:24s} {row['median_s_per_update']:.3f} s/update  {row['updates_per_s']:.2f} updates/s  "
              f"x{row['speedup_vs_baseline']:.2f}")
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(result, indent=2) + "\n")


if __name__ == "__main__":
    main()
