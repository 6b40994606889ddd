"""Where the agent's rewards come from: the one seam between DrQ-v2's loop and preference learning.

The trainer runs DrQ-v2's loop and asks its reward source whatever a method changes in it: the bound on one step's
reward, how many updates a step runs, which batch an update samples, what happens before a step (a feedback
session) and at an episode's end (predicting the new steps' rewards), what an evaluation adds, and what a checkpoint
must hold. `RewardSource` itself is DrQ-v2 on the environment's reward, which changes nothing;
`drq_pref.preference.preference_reward.PreferenceReward` learns the reward from preferences.
"""
from __future__ import annotations

from typing import Any, Callable, Protocol

import numpy as np

from drq_pref.foundations.folder import Folder
from drq_pref.rl.replay import ReplayBuffer
from drq_pref.rl.replay_mixing import HybridReplay


class Loop(Protocol):
    """What a reward source may use of the loop that runs it (the trainer)."""

    frame: int
    step: int
    last_checkpoint_frame: int
    last_episode_length: int

    @property
    def agent(self) -> Any: ...
    @property
    def guard(self) -> Any: ...
    def mean_recent_return(self) -> float: ...
    def save_checkpoint(self) -> None: ...
    def run_updates(self, count: int) -> None: ...
    def read_metrics(self) -> None: ...
    def log_scalars(self, group: str, row: dict[str, Any]) -> None: ...


class RewardSource:
    """DrQ-v2 on the environment's reward: every step's reward is the environment's, nothing is asked of anyone.

    Replay mixing (`replay_mixing.recent_ratio` > 0) applies for the whole run: without feedback there is no
    last session for it to stop at."""

    learned = False
    waits_for_people = False  # labels come from people: their time is no machine's to estimate

    def __init__(self, replay: ReplayBuffer, mixing: HybridReplay):
        self.replay, self.mixing = replay, mixing

    def reward_bound(self, env: Any) -> float:
        """The largest reward one agent step can earn: the divergence guard's Q bound follows from it."""
        return env.max_step_reward

    def replay_ratio(self) -> int:
        """Agent updates per update step."""
        return 1

    def sample_batch(self, batch_size: int, frame: int) -> dict[str, np.ndarray]:
        return self.mixing.sample(self.replay, batch_size, on=True)

    def before_step(self, loop: Loop) -> bool:
        """Runs ahead of a step's evaluation and action; True when it also ran the step's agent updates."""
        return False

    def after_update(self, metrics: dict[str, float]) -> None:
        pass

    def end_episode(self) -> None:
        pass

    def overestimation(self, obs: np.ndarray, action: np.ndarray, true_return: float, env: Any) -> float | None:
        """How far an evaluation episode's return under the source's reward lies above the true one (a share)."""
        return None

    def start(self, should_stop: Callable[[], bool]) -> None:
        """The run begins; `should_stop` says whether a stop signal has come (a source that waits may ask)."""

    def open_logs(self, run: Folder) -> list[Any]:
        """Open the source's own logs in the run's folder; returns them, so the loop syncs them with its own."""
        return []

    def truncate_logs(self, frame: int) -> None:
        """Drop the rows of frame `frame` and later, which a resumed run writes again."""

    def close(self) -> None:
        pass

    def state_dict(self) -> dict[str, Any] | None:
        return None

    def load_state_dict(self, state: dict[str, Any] | None) -> None:
        pass
