"""Rendering speed at 84x84: frames/s of the camera render alone, per task and render quality.

Target: render_quality=fast >= 500 frames/s on the 2-core CPU (Mesa llvmpipe through EGL). Qualities are
interleaved round by round in one process so that drift on a shared machine hits both alike; medians.

    python scripts/bench_render.py --rounds 5 --out docs/results/render_speed.json

An A/B against another commit runs each commit's own copy of this script: `scripts/bench_commits.py`.
"""
from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path

import numpy as np

import drq_pref
from drq_pref.envs import make_env
from drq_pref.foundations.machine import cpu_name

TASKS = ("walker_walk", "cheetah_run", "window_open")


def renders_per_second(env, n: int) -> float:
    source = env.source
    start = time.perf_counter()
    for _ in range(n):
        source.render()
    return n / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--renders", type=int, default=300, help="renders per round")
    parser.add_argument("--tasks", nargs="+", default=list(TASKS))
    parser.add_argument("--out", type=Path)
    args = parser.parse_args()
    envs = {(t, q): make_env(t, seed=1, render_quality=q) for t in args.tasks for q in ("paper", "fast")}
    rng = np.random.default_rng(0)
    for env in envs.values():
        env.reset()
        env.step(rng.uniform(-1, 1, env.source.action_dim).astype(np.float32))  # a pose that is not the initial one
        renders_per_second(env, 10)  # warm-up: GL buffers, shader compilation
    rounds: dict[str, list[float]] = {f"{t} {q}": [] for t, q in envs}
    for _ in range(args.rounds):
        for (t, q), env in envs.items():
            rounds[f"{t} {q}"].append(renders_per_second(env, args.renders if q == "fast" else args.renders // 5))
    medians = {k: statistics.median(v) for k, v in rounds.items()}
    for t in args.tasks:
        paper, fast = medians[f"{t} paper"], medians[f"{t} fast"]
        print(f"{t:14s} paper {paper:7.0f} fps   fast {fast:7.0f} fps   ({fast / paper:.1f}x)")
    if args.out:
        args.out.write_text(json.dumps({"code": str(Path(drq_pref.__file__).parent), "cpu": cpu_name(), "image_size": 84, "rounds": rounds, "median_fps": medians,
                                        "command": "python scripts/bench_render.py " + " ".join(
                                            f"--{k} {v}" for k, v in (("rounds", args.rounds),
                                                                      ("renders", args.renders)))}, indent=1))


if __name__ == "__main__":
    main()
