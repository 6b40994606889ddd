"""Evaluation episodes: the policy without exploration noise, as DrQ-v2 evaluates, plus what the reward source
adds (how far a learned return lies above the true one)."""
from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np


def mean_or_none(values: list[float]) -> float | None:
    return float(np.mean(values)) if values else None


def evaluate_policy(agent: Any, env: Any, episodes: int, step: int, source: Any,
                    video_path: Path | None = None) -> dict[str, float | None]:
    """Means over `episodes` episodes of eval.csv's measures; the first episode is filmed to `video_path`."""
    returns, successes, lengths, critic_q, overestimation = [], [], [], [], []
    video: list[np.ndarray] = []
    agent.train(False)
    for episode in range(episodes):
        time_step = env.reset()
        total, length = 0.0, 0
        observations, actions = [], []
        while not time_step.last():
            if video_path is not None and episode == 0:
                video.append(env.render(256))
            action = agent.act(time_step.observation, step, eval_mode=True)
            observations.append(time_step.observation)
            actions.append(action)
            time_step = env.step(action)
            total += time_step.reward
            length += 1
        returns.append(total)
        lengths.append(length)
        if time_step.success is not None:
            successes.append(time_step.success)
        obs, act = np.stack(observations), np.stack(actions).astype(np.float32)
        critic_q.append(float(agent.q_values(obs, act).mean()))
        over = source.overestimation(obs, act, total, env)
        if over is not None:
            overestimation.append(over)
    agent.train(True)
    if video:
        import imageio

        video_path.parent.mkdir(exist_ok=True)
        imageio.mimsave(video_path, video, fps=30, macro_block_size=1)
    return {"episode_return": mean_or_none(returns), "success": mean_or_none(successes),
            "episode_length": mean_or_none(lengths), "critic_q": mean_or_none(critic_q),
            "reward_overestimation": mean_or_none(overestimation)}
