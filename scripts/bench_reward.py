"""One feedback session's reward work on real pixels: reward training and relabelling.

Fills a replay buffer with random-action pixel episodes, stores `--labels` oracle-labelled pairs and times,
round by round, `train_reward` with the task's paper settings (epochs, batch 16, τ crops of the shifted window)
and `relabel` of the whole buffer. Target: relabelling the whole buffer takes at most one session's reward
training. `--ssl` adds SURF's pseudo-labels (the task's μ and λ, threshold 0.99; use `--aug-ratio 1`, SURF's τ).
An A/B against another commit runs each commit's own copy of this script (`scripts/bench_commits.py`).

    python scripts/bench_reward.py --task walker_walk --labels 10 --out docs/results/reward_session.json
"""
from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path

import numpy as np
import torch
from _random_episodes import fill_with_random_episodes

import drq_pref
from drq_pref import ReplayBuffer, ScriptedTeacher, make_env
from drq_pref.run.allocator import keep_freed_memory
from drq_pref.foundations.machine import cpu_name
from drq_pref.preference.preference_store import PreferenceStore
from drq_pref.preference.reward import RewardEnsemble
from drq_pref.preference.reward_learning import relabel, train_reward
from drq_pref.preference.surf import SemiSupervised

# Paper settings (REFERENCE.md): segment, time shift, crop, epochs; τ = 10, batch 16, 3 members.
TASKS = {"walker_walk": (50, 2, 2, 20), "cheetah_run": (50, 5, 5, 20), "window_open": (25, 2, 2, 40)}
SSL = {"walker_walk": (5, 0.1), "cheetah_run": (5, 1.0), "window_open": (10, 0.1)}  # SURF's μ, λ (Table 10)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", default="walker_walk", choices=sorted(TASKS))
    parser.add_argument("--labels", type=int, default=10)
    parser.add_argument("--episodes", type=int, default=4)
    parser.add_argument("--epochs", type=int, help="default: the task's")
    parser.add_argument("--aug-ratio", type=int, default=10)
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--precision", default="bf16")
    parser.add_argument("--ssl", action="store_true", help="with SURF's semi-supervised pseudo-labels")
    parser.add_argument("--out", type=Path)
    args = parser.parse_args()
    keep_freed_memory()
    segment, shift, crop, epochs = TASKS[args.task]
    epochs = args.epochs or epochs
    rng = np.random.default_rng(1)
    torch.manual_seed(1)
    env = make_env(args.task, seed=1, render_quality="fast")
    buffer = ReplayBuffer(args.episodes * (env.episode_length + 1), env.observation_spec().shape,
                          env.action_spec().shape, 3, 1)
    fill_with_random_episodes(env, buffer, args.episodes, rng)
    episodes = buffer.episodes()

    def random_starts(count: int) -> np.ndarray:
        return np.array([episodes[i][0] + shift + rng.integers(0, episodes[i][1] - segment - 2 * shift + 1)
                         for i in rng.integers(0, len(episodes), size=count)])

    starts = random_starts(2 * args.labels)
    s1, s2 = starts[:args.labels], starts[args.labels:]
    labels = ScriptedTeacher.preset("oracle").label(buffer.window(s1, segment, "true_reward")[0],
                                                    buffer.window(s2, segment, "true_reward")[0])
    store = PreferenceStore(segment, time_shift=shift)
    store.add(s1[labels.kept], s2[labels.kept], labels.targets)
    ssl = None
    if args.ssl:
        ratio, weight = SSL[args.task]
        unlabeled = PreferenceStore(segment, time_shift=shift)
        count = ratio * args.labels
        unlabeled.add(random_starts(count), random_starts(count), np.full(count, np.nan, np.float32))
        ssl = SemiSupervised(unlabeled, ratio, 0.99, weight)
    ensemble = RewardEnsemble(env.observation_spec().shape, env.action_spec().shape[0], torch.device("cpu"),
                              precision=args.precision)
    train_s, relabel_s, shares = [], [], []
    for _ in range(args.rounds):
        start = time.perf_counter()
        fit = train_reward(ensemble, store, buffer, epochs, 16, args.aug_ratio, crop, rng, ssl)
        train_s.append(time.perf_counter() - start)
        shares.append(fit.pseudo_label_share)
        start = time.perf_counter()
        relabelled = relabel(ensemble, buffer)
        relabel_s.append(time.perf_counter() - start)
    result = {"code": str(Path(drq_pref.__file__).parent), "cpu": cpu_name(), "torch_threads": torch.get_num_threads(),
              "task": args.task, "labels": len(store), "epochs": epochs, "aug_ratio": args.aug_ratio,
              "precision": args.precision, "ssl": args.ssl, "relabelled_transitions": relabelled,
              "reward_train_s": train_s, "pseudo_label_share": shares, "relabel_s": relabel_s,
              "median_reward_train_s": statistics.median(train_s), "median_relabel_s": statistics.median(relabel_s),
              "relabel_ms_per_transition": 1e3 * statistics.median(relabel_s) / relabelled}
    print(json.dumps({k: v for k, v in result.items() if not isinstance(v, list)}, indent=1))
    if args.out:
        args.out.write_text(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
