"""Evaluation episodes: the policy without exploration noise, as DrQ-v2 evaluates, plus what the reward source
adds (how far a learned return lies above the true one).

Seeding: the evaluation env is made with the run's seed and never reseeded, so each evaluation's episodes
start from the next initial states of one stream (DrQ-v2's way). `Evaluations` keeps that stream's state as each
evaluation begins, so `drq-pref-eval` can play the very episodes of the trainer's evaluation at a checkpoint's
frame, and a stop can abandon one between episodes with the stream put back, to be played again whole.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable, Iterator

import numpy as np

from drq_pref.foundations.folder import Folder
from drq_pref.foundations.preemption import EvaluationStopped


def mean_or_none(values: list[float]) -> float | None:
    return float(np.mean(values)) if values else None


@dataclass
class Episode:
    episode_return: float
    length: int
    success: float | None
    observations: np.ndarray
    actions: np.ndarray


def play(agent: Any, env: Any, episodes: int, step: int, on_episode: Callable[[int], None] | None = None,
         film: Callable[[int], bool] = lambda k: False, video: list[np.ndarray] | None = None,
         size: int = 256) -> Iterator[Episode]:
    """`episodes` episodes of the deterministic policy; the frames of those `film` picks go to `video` at
    `size` pixels; `on_episode(k)` as episode k (from 0) begins."""
    agent.train(False)
    try:
        for k in range(episodes):
            if on_episode is not None:
                on_episode(k)
            time_step = env.reset()
            total, observations, actions = 0.0, [], []
            while not time_step.last():
                if video is not None and film(k):
                    video.append(env.render(size))
                action = agent.act(time_step.observation, step, eval_mode=True)
                observations.append(time_step.observation)
                actions.append(action)
                time_step = env.step(action)
                total += time_step.reward
            if video is not None and film(k):
                video.append(env.render(size))
            yield Episode(total, len(actions), time_step.success, np.stack(observations),
                          np.stack(actions).astype(np.float32))
    finally:
        agent.train(True)


def write_video(folder: Folder, name: str, frames: list[np.ndarray], fps: int = 30, new: bool = False) -> str:
    """An .mp4 of `frames` as `name` in `folder` (`new`: beside an earlier one, never over it); returns its name."""
    import imageio

    return folder.write_by_path(name, lambda path: imageio.mimsave(path, frames, fps=fps, macro_block_size=1), new)


def evaluate_policy(agent: Any, env: Any, episodes: int, step: int, source: Any,
                    video_to: tuple[Folder, str] | None = None,
                    on_episode: Callable[[int], None] | None = None) -> dict[str, float | None]:
    """Means over `episodes` episodes of eval.csv's measures; the first episode is filmed to `video_to` (a folder and a name)."""
    returns, successes, lengths, critic_q, overestimation = [], [], [], [], []
    video: list[np.ndarray] | None = [] if video_to is not None else None
    for episode in play(agent, env, episodes, step, on_episode, film=lambda k: k == 0, video=video):
        returns.append(episode.episode_return)
        lengths.append(episode.length)
        if episode.success is not None:
            successes.append(episode.success)
        critic_q.append(float(agent.q_values(episode.observations, episode.actions).mean()))
        over = source.overestimation(episode.observations, episode.actions, episode.episode_return, env)
        if over is not None:
            overestimation.append(over)
    if video:
        write_video(*video_to, video)
    return {"episode_return": mean_or_none(returns), "success": mean_or_none(successes),
            "episode_length": mean_or_none(lengths), "critic_q": mean_or_none(critic_q),
            "reward_overestimation": mean_or_none(overestimation)}


class Evaluations:
    """A run's periodic evaluations of `episodes` episodes; `start` (frame, step, the eval env's RNG state as the
    latest began) is checkpointed."""

    def __init__(self, agent: Any, env: Any, source: Any, episodes: int):
        self.agent, self.env, self.source, self.episodes = agent, env, source, episodes
        self.start: dict[str, Any] | None = None

    def run(self, frame: int, step: int, video_to: tuple[Folder, str] | None, detail: Callable[[str], None],
            should_stop: Callable[[], bool] | None = None) -> dict[str, float | None]:
        """eval.csv's means; with `should_stop`, a stop between episodes raises EvaluationStopped."""
        self.start = {"frame": frame, "step": step, "rng": self.env.get_rng_state()}

        def on_episode(k: int) -> None:
            detail(f"episode {k + 1} of {self.episodes}")
            if should_stop is not None and should_stop():
                raise EvaluationStopped

        try:
            return evaluate_policy(self.agent, self.env, self.episodes, step, self.source, video_to, on_episode)
        except EvaluationStopped:
            self.env.set_rng_state(self.start["rng"])  # as it stood: the resumed run plays the same episodes
            raise

    def state_dict(self) -> dict[str, Any] | None:
        return self.start

    def load_state_dict(self, state: dict[str, Any] | None) -> None:
        self.start = state
