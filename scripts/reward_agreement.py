"""Issue 3, 9a: does the pixel reward ensemble learn the oracle's preferences?

Fills a replay buffer with pixel walker_walk episodes (random actions, as the seed frames of a run), draws
`--labels` training pairs and as many held-out pairs of `--segment`-step segments, labels both with the oracle
teacher, trains the ensemble for `--epochs` passes on the training pairs, and reports how often the ensemble's
preference agrees with the oracle on the held-out pairs (equal-preference pairs left out). Target: >= 80 %.

    python scripts/reward_agreement.py --out docs/results/reward_agreement.json
    python scripts/reward_agreement.py --labels 20 --episodes 4 --epochs 2   # a quick look
"""
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch

from drq_pref import ReplayBuffer, ScriptedTeacher, make_env
from drq_pref.allocator import keep_freed_memory
from drq_pref.agent import resolve_device
from drq_pref.preferences import PreferenceStore, read_segments, read_true_returns
from drq_pref.reward import RewardEnsemble
from drq_pref.reward_learning import train_reward
from random_episodes import fill_with_random_episodes


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", default="walker_walk")
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--labels", type=int, default=200)
    parser.add_argument("--segment", type=int, default=50)
    parser.add_argument("--epochs", type=int, default=20)
    parser.add_argument("--precision", default="bf16")
    parser.add_argument("--device", default="auto")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--out", type=Path)
    args = parser.parse_args()
    keep_freed_memory()
    rng = np.random.default_rng(args.seed)
    torch.manual_seed(args.seed)

    env = make_env(args.task, seed=args.seed, render_quality="fast")
    buffer = ReplayBuffer(args.episodes * (env.episode_length + 1), env.observation_spec().shape,
                          env.action_spec().shape, 3, 1)
    start = time.time()
    fill_with_random_episodes(env, buffer, args.episodes, rng)
    collect_s = time.time() - start

    def pairs(n: int) -> tuple[np.ndarray, np.ndarray]:
        episodes = buffer.episodes()
        pick = rng.integers(0, len(episodes), size=2 * n)
        starts = np.array([episodes[i][0] + rng.integers(0, episodes[i][1] - args.segment + 1) for i in pick])
        return starts[:n], starts[n:]

    teacher = ScriptedTeacher.preset("oracle")
    train_1, train_2 = pairs(args.labels)
    labels = teacher.label(read_true_returns(buffer, train_1, args.segment),
                           read_true_returns(buffer, train_2, args.segment))
    store = PreferenceStore(args.segment)
    store.add(train_1[labels.kept], train_2[labels.kept], labels.targets)
    test_1, test_2 = pairs(args.labels)
    truth = teacher.label(read_true_returns(buffer, test_1, args.segment),
                          read_true_returns(buffer, test_2, args.segment))
    test_1, test_2 = test_1[truth.kept], test_2[truth.kept]

    ensemble = RewardEnsemble(env.observation_spec().shape, env.action_spec().shape[0], resolve_device(args.device),
                              precision=args.precision)
    start = time.time()
    train_acc = train_reward(ensemble, store, buffer, args.epochs, 16, 1, 0, rng)
    train_s = time.time() - start
    p_second = ensemble.preference_probabilities(*read_segments(buffer, test_1, args.segment),
                                                 *read_segments(buffer, test_2, args.segment)).mean(0)
    decided = truth.targets != 0.5
    agreement = float(np.mean((p_second[decided] > 0.5) == (truth.targets[decided] == 1.0)))
    result = {"command": "python scripts/reward_agreement.py " + " ".join(
                  f"--{k.replace('_', '-')} {v}" for k, v in vars(args).items() if k != "out"),
              "task": args.task, "train_pairs": len(store), "held_out_pairs": int(decided.sum()),
              "train_accuracy": train_acc, "held_out_agreement": agreement, "collect_s": collect_s,
              "train_s": train_s, "device": str(ensemble.device), "threads": torch.get_num_threads()}
    print(json.dumps(result, indent=2))
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(result, indent=2) + "\n")


if __name__ == "__main__":
    main()
