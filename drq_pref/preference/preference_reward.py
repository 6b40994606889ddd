"""Rewards learned from preferences, as a reward source of DrQ-v2's loop (paper Algorithm 3 around the session).

Stored steps become sampleable once the ensemble has predicted their reward (at each episode's end); feedback
sessions (`drq_pref.preference.feedback`) run ahead of the step they fall on; after the first one the official code re-creates
the critic and runs a burst of updates; CER raises the replay ratio while feedback lasts; QPA's mixing stops when
feedback ends; evaluations report how far the learned return lies above the true one.
"""
from __future__ import annotations

from typing import Any, Callable

import numpy as np
import torch

from drq_pref.foundations.errors import DrqPrefError
from drq_pref.preference.feedback import FEEDBACK_FIELDS, Feedback
from drq_pref.preference.parts import release
from drq_pref.preference.preference_store import window_length
from drq_pref.preference.dataset_training import DATASET_TRAINING_FIELDS
from drq_pref.foundations.files import CSVLog
from drq_pref.foundations.folder import Folder
from drq_pref.rl.replay import ReplayBuffer
from drq_pref.rl.replay_mixing import HybridReplay
from drq_pref.rl.reward_source import Loop, RewardSource


def check_segment_fits(cfg: Any, episode_length: int) -> None:
    """A query window (segment and the temporal augmentation's shift on both sides) must fit in an episode."""
    window = window_length(cfg.feedback.segment, cfg.reward.time_shift)
    if window > episode_length:
        raise DrqPrefError(f"feedback.segment + 2 * reward.time_shift = {window} steps is longer than an "
                           f"episode of {cfg.task_name} ({episode_length} agent steps)")


class PreferenceReward(RewardSource):
    learned = True

    def __init__(self, feedback: Feedback, first_session: Any, replay: ReplayBuffer, mixing: HybridReplay):
        """`first_session`: the feedback.first_session settings (the official code's critic reset and burst)."""
        super().__init__(replay, mixing)
        replay.auto_commit = False  # a step becomes sampleable once its predicted reward is in
        self.feedback, self.first_session = feedback, first_session
        self.log: CSVLog | None = None
        self.dataset_log: CSVLog | None = None

    @property
    def waits_for_people(self) -> bool:
        return self.feedback.teacher.waits_for_people

    def reward_bound(self, env: Any) -> float:
        return 1.0  # the ensemble's tanh

    def replay_ratio(self) -> int:
        return self.feedback.replay_ratio()

    def sample_batch(self, batch_size: int, frame: int) -> dict[str, np.ndarray]:
        # the official code rebuilds its loader without mixing on the step after the last session
        on = self.feedback.active or self.feedback.last_session_frame == frame
        return self.mixing.sample(self.replay, batch_size, on)

    def before_step(self, loop: Loop) -> bool:
        """A feedback session when one is due. True when it ran this step's agent updates (the first session's
        burst)."""
        feedback = self.feedback
        if feedback.dataset_pending:
            self.dataset_log.write(feedback.train_on_dataset(loop.frame))
        if not feedback.due(loop.frame):
            return False
        loop.read_metrics()  # CER's Q_max has seen every update so far
        if feedback.teacher.waits_for_people and loop.frame != loop.last_checkpoint_frame:
            loop.save_checkpoint()  # people may take a while, and a stop while they label resumes from here
        row = feedback.session(loop.frame, loop.step, loop.mean_recent_return(), loop.last_episode_length or 1)
        self.log.write(row)
        loop.log_scalars("feedback", row)
        # one read for the whole ensemble, not one sync per parameter tensor
        finite = bool(torch.stack([torch.isfinite(p).all() for p in feedback.ensemble.members.parameters()]).all())
        accuracy = row["retrain_acc"] if row["reset"] and row["retrain_epochs"] else row["reward_acc"]
        loop.guard.check_reward(accuracy if finite else float("nan"), finite, loop.frame)
        if row["session"] != 1:
            return False
        # the official code after its first reward learning: a new critic, then a burst of updates at once
        if self.first_session.reset_critic:
            loop.agent.reset_critic()
        if not self.first_session.updates:
            return False
        loop.run_updates(self.first_session.updates)
        loop.read_metrics()
        feedback.forget_q()  # Q_max counts from here, as after a reset
        return True

    def after_update(self, metrics: dict[str, float]) -> None:
        self.feedback.observe_q(metrics["actor_q"])

    def end_episode(self) -> None:
        self.feedback.finish_episode()

    def overestimation(self, obs: np.ndarray, action: np.ndarray, true_return: float, env: Any) -> float | None:
        if true_return <= 0:
            return None
        return (self.feedback.scaled_return(obs, action, env) - true_return) / true_return

    def start(self, should_stop: Callable[[], bool]) -> None:
        self.feedback.teacher.should_stop = should_stop

    def open_logs(self, run: Folder) -> list[CSVLog]:
        self.log = CSVLog(run, "feedback.csv", FEEDBACK_FIELDS)
        if self.feedback.dataset_loader is None:
            return [self.log]
        self.dataset_log = CSVLog(run, "dataset_training.csv", DATASET_TRAINING_FIELDS)  # apart from the run's own labels
        return [self.log, self.dataset_log]

    def truncate_logs(self, frame: int) -> None:
        """Rows a resume will write again: those after the checkpoint's frame, but a session's at that very frame
        when the checkpoint holds it (written after the session, as a stop during the evaluation that follows)."""
        self.log.truncate_after(max(frame - 1, self.feedback.last_session_frame))
        if self.dataset_log is not None:  # the dataset training's row stays when the checkpoint holds its result
            self.dataset_log.truncate_after(frame if self.feedback.trained_on_dataset else -1)

    def close(self) -> None:
        if self.log is not None:
            self.log.close()
        self.feedback.teacher.close()
        for part in (self.feedback.query_sampler, self.feedback.learner, self.feedback.cer):
            release(part)

    def state_dict(self) -> dict[str, Any]:
        return self.feedback.state_dict()

    def load_state_dict(self, state: dict[str, Any] | None) -> None:
        self.feedback.load_state_dict(state)
