"""An update cycle's parts on the training device, one by one: what a GPU spends where.

Environment step with rendering (paper and fast quality), batch sampling from the host buffer and from its
device mirror, host-to-device copies of a batch (pageable, pinned, and through the agent's staging), the agent update in fp32 and bf16 (CUDA
events on a GPU; on a GPU fp32 both strict and with TF32 for matmuls and cuDNN, each row naming its flags), and the host waits per update of the trainer's update path (`torch.cuda.set_sync_debug_mode`'s and the staging sets' own).
Medians over rounds. On a CPU (`--device cpu`) it runs as a dry run of itself: the CUDA-only rows are left out.
`scripts/device_check.sh` runs it after the end-to-end runs.

    python scripts/bench_device.py --device cuda --batch-size 512 --out bench_device.json
"""
from __future__ import annotations

import argparse
import json
import statistics
import time
import warnings
from pathlib import Path
from typing import Callable

import numpy as np
import torch
from _random_episodes import fill_with_random_episodes

from drq_pref import DrQV2Agent, ReplayBuffer, make_env
from drq_pref.envs.rendering import gl_strings
from drq_pref.foundations.machine import cpu_name
from drq_pref.rl.staging import PinnedStaging
from drq_pref.rl.update_metrics import PendingMetrics


def timed(fn: Callable[[], object], rounds: int, repeat: int, device: torch.device) -> float:
    """Median seconds of one call, over `rounds` rounds of `repeat` calls (CUDA events on a GPU)."""
    fn()  # warm-up: allocator, kernels, caches
    out = []
    for _ in range(rounds):
        if device.type == "cuda":
            start, end = torch.cuda.Event(enable_timing=True), torch.cuda.Event(enable_timing=True)
            torch.cuda.synchronize()
            start.record()
            for _ in range(repeat):
                fn()
            end.record()
            end.synchronize()
            out.append(start.elapsed_time(end) / 1e3 / repeat)
        else:
            begin = time.perf_counter()
            for _ in range(repeat):
                fn()
            out.append((time.perf_counter() - begin) / repeat)
    return statistics.median(out)


def env_rows(task: str, steps: int, rounds: int) -> dict[str, float]:
    rng = np.random.default_rng(0)
    rows = {}
    for quality in ("paper", "fast"):
        env = make_env(task, seed=1, render_quality=quality)
        env.reset()
        dim = env.action_spec().shape[0]

        def step() -> None:
            if env.step(rng.uniform(-1, 1, dim).astype(np.float32)).last():
                env.reset()
        rows[f"env_step_render_{quality}_s"] = timed(step, rounds, steps, torch.device("cpu"))
    return rows


def staging_waits(agent: DrQV2Agent, replay: ReplayBuffer) -> int:
    """Host waits in the staging sets of the update path (an event's wait, which torch's sync debug mode misses)."""
    sets = [agent.staging, *((replay.mirror.staging, replay.mirror.row_staging) if replay.mirror else ())]
    return sum(s.waits for s in sets if s is not None)


def syncs_per_update(agent: DrQV2Agent, replay: ReplayBuffer, batch: int, updates: int, every: int) -> float:
    """Every host wait per update of the trainer's path (sample, update_on_device, metrics read every `every`):
    the synchronising calls torch's sync debug mode reports, and the staging sets' waits."""
    pending = PendingMetrics(every)
    torch.cuda.synchronize()
    waits = staging_waits(agent, replay)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        torch.cuda.set_sync_debug_mode("warn")
        try:
            for step in range(updates):
                if pending.add(agent.update_on_device(replay.sample(batch), 10_000 + step), 0):
                    list(pending.read())
        finally:
            torch.cuda.set_sync_debug_mode("default")
    reported = sum("synchroniz" in str(w.message) for w in caught)
    return (reported + staging_waits(agent, replay) - waits) / updates


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--device", default="cuda")
    parser.add_argument("--task", default="walker_walk")
    parser.add_argument("--batch-size", type=int, default=512)
    parser.add_argument("--episodes", type=int, default=4, help="random episodes in the replay buffer")
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--updates", type=int, default=10, help="updates per round")
    parser.add_argument("--out", type=Path)
    args = parser.parse_args()
    device = torch.device(args.device)
    result: dict[str, object] = {"cpu": cpu_name(), "device": str(device), "batch_size": args.batch_size,
                                 "torch": torch.__version__}
    if device.type == "cuda":
        result["gpu"] = torch.cuda.get_device_name(device)
        torch.backends.cudnn.benchmark = True
    result |= env_rows(args.task, 50, args.rounds)
    result["gl"] = gl_strings()

    env = make_env(args.task, seed=1, render_quality="fast")
    replay = ReplayBuffer(args.episodes * (env.episode_length + 1), env.observation_spec().shape,
                          env.action_spec().shape, 3, 3, 0.99)
    fill_with_random_episodes(env, replay, args.episodes, np.random.default_rng(0))
    mirrored = ReplayBuffer(replay.capacity, env.observation_spec().shape, env.action_spec().shape, 3, 3, 0.99)
    state, arrays = replay.state_dict()
    mirrored.load_state_dict(state, arrays)
    mirrored.store_on(device)
    index = replay.sample_indices(args.batch_size)
    result["sample_host_s"] = timed(lambda: replay.sample(args.batch_size), args.rounds, args.updates, device)
    result["sample_device_s"] = timed(lambda: mirrored.sample(args.batch_size), args.rounds, args.updates, device)
    host_batch = replay.transitions(index)
    result["batch_mb"] = sum(v.nbytes for v in host_batch.values()) / 2**20
    if device.type == "cuda":
        result["copy_pageable_s"] = timed(lambda: [torch.as_tensor(v, device=device) for v in host_batch.values()],
                                          args.rounds, args.updates, device)
        pinned = {k: torch.from_numpy(v).pin_memory() for k, v in host_batch.items()}
        result["copy_pinned_s"] = timed(lambda: [v.to(device, non_blocking=True) for v in pinned.values()],
                                        args.rounds, args.updates, device)
        staging = PinnedStaging(device)  # the host path as the agent takes it: into page-locked buffers, queued
        result["copy_staged_s"] = timed(lambda: staging.to_device(host_batch), args.rounds, args.updates, device)
    action_shape = env.action_spec().shape
    # TF32 as this machine's torch has it, then on a GPU fp32 both ways: strict, and TF32 for matmuls and cuDNN
    # (torch 1.11's default, the official code's numerics), so the update's cost is known whichever a run uses
    found = (torch.backends.cuda.matmul.allow_tf32, torch.backends.cudnn.allow_tf32)
    result["tf32_as_found_matmul"], result["tf32_as_found_cudnn"] = found
    variants = [("fp32", "fp32", found), ("bf16", "bf16", found)]
    if device.type == "cuda":
        variants[:1] = [("fp32", "fp32", (False, False)), ("fp32_tf32", "fp32", (True, True))]
    for label, precision, (tf32_matmul, tf32_cudnn) in variants:
        torch.backends.cuda.matmul.allow_tf32, torch.backends.cudnn.allow_tf32 = tf32_matmul, tf32_cudnn
        agent = DrQV2Agent(env.observation_spec().shape, action_shape, device, precision=precision)
        device_batch = mirrored.batch(index)
        result[f"update_{label}_s"] = timed(lambda: agent.update_on_device(device_batch, 10_000),
                                            args.rounds, args.updates, device)
        result[f"precision_{label}_resolved"] = agent.precision
        result[f"tf32_{label}"] = f"matmul {tf32_matmul}, cudnn {tf32_cudnn}"
        if device.type == "cuda" and label != "fp32_tf32":
            result[f"syncs_per_update_{precision}"] = syncs_per_update(agent, mirrored, args.batch_size,
                                                                       4 * args.updates, 32)
            result[f"syncs_per_update_host_replay_{precision}"] = syncs_per_update(agent, replay, args.batch_size,
                                                                                   4 * args.updates, 32)
    for key, value in result.items():
        print(f"{key:36s} {value:.4g}" if isinstance(value, float) else f"{key:36s} {value}")
    if args.out:
        args.out.write_text(json.dumps(result, indent=1) + "\n")


if __name__ == "__main__":
    main()
