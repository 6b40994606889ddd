"""Policies that move, for benchmarks that need segments like a training run's.

A PbRL run's replay holds the seed frames' random flailing and then whatever the learning policy does:
standing, falling, shuffling, walking. Random actions alone give walker segments whose returns differ by
hundredths, so a reward learner's held-out agreement there measures the data more than the learner. This
trains DrQ-v2's actor-critic on the simulator state (no pixels, so minutes rather than days on a CPU) with
the true reward, and saves the actor at several points of its training: episodes from those snapshots, next to
random ones, give a replay of mixed skill.

    python scripts/make_behaviour_policies.py --task walker_walk --steps 60000 --out runs/behaviour/walker_walk.pt
"""
from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
import torch
from dm_control import suite

from drq_pref import DrQV2Agent
from drq_pref.run.allocator import keep_freed_memory
from drq_pref.run.checkpoint import load_data


def state_features(physics_state: np.ndarray) -> np.ndarray:
    """The simulator state without the root's horizontal position (qpos[1] in DMC's planar walkers), which
    only grows as the body walks and tells the policy nothing."""
    return np.delete(np.asarray(physics_state, np.float32), 1, axis=-1)


def load_policies(path: Path) -> dict[int, DrQV2Agent]:
    """The saved snapshots as agents that act on `state_features`, keyed by training step."""
    saved = load_data(path)  # data only: a file from elsewhere cannot run code here
    agents = {}
    for step, actor in saved["actors"].items():
        agent = DrQV2Agent((saved["state_dim"],), (saved["action_dim"],), "cpu", **saved["agent_kwargs"])
        agent.actor.load_state_dict(actor)
        agents[step] = agent
    return agents


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", default="walker_walk")
    parser.add_argument("--steps", type=int, default=60000, help="agent steps (action repeat 2)")
    parser.add_argument("--snapshots", type=int, nargs="+", default=[5000, 15000, 30000, 60000])
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args()
    keep_freed_memory()
    torch.set_num_threads(args.threads)
    domain, task = args.task.split("_", 1)
    env = suite.load(domain, task, task_kwargs={"random": args.seed})
    action_dim = env.action_spec().shape[0]
    state_dim = len(state_features(env.physics.get_state()))
    kwargs = dict(feature_dim=50, hidden_dim=256, lr=3e-4, num_expl_steps=2000,
                  stddev_schedule=f"linear(1.0,0.1,{args.steps // 2})")
    agent = DrQV2Agent((state_dim,), (action_dim,), "cpu", seed=args.seed, **kwargs)
    capacity = args.steps + 1
    obs = np.zeros((capacity, state_dim), np.float32)
    next_obs, actions = np.zeros_like(obs), np.zeros((capacity, action_dim), np.float32)
    rewards = np.zeros(capacity, np.float32)
    rng = np.random.default_rng(args.seed)
    snapshots, returns, episode_return, start = {}, [], 0.0, time.time()
    env.reset()
    state = state_features(env.physics.get_state())
    for step in range(args.steps):
        action = agent.act(state, step, eval_mode=False)
        reward = 0.0
        for _ in range(2):  # action repeat
            ts = env.step(action)
            reward += ts.reward
        obs[step], actions[step], rewards[step] = state, action, reward
        state = state_features(env.physics.get_state())
        next_obs[step] = state
        episode_return += reward
        if ts.last():
            returns.append(episode_return)
            episode_return = 0.0
            env.reset()
            state = state_features(env.physics.get_state())
        if step >= 1000 and step % 2 == 0:
            pick = rng.integers(0, step, 256)
            agent.update({"obs": obs[pick], "next_obs": next_obs[pick], "action": actions[pick],
                          "reward": rewards[pick], "discount": np.full(256, 0.99, np.float32)}, step)
        if step + 1 in args.snapshots:
            snapshots[step + 1] = {k: v.clone() for k, v in agent.actor.state_dict().items()}
            print(f"step {step + 1}: last episode returns {np.round(returns[-3:], 1).tolist()} "
                  f"({time.time() - start:.0f} s)", flush=True)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    torch.save({"task": args.task, "state_dim": state_dim, "action_dim": action_dim, "agent_kwargs": kwargs,
                "actors": snapshots, "train_returns": returns}, args.out)


if __name__ == "__main__":
    main()
