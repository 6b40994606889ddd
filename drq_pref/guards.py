"""Guarded training: notice when a run has gone bad instead of training on garbage for hours.

Three symptoms, each logged with its frame to `divergence.csv`:
- a NaN or inf in any loss or Q value of an agent update;
- a critic past the reward bound: |Q| > q_margin · r_max / (1 − γ), where r_max bounds one agent step's reward
  (the environment's for true rewards, 1 for the ensemble's tanh output);
- a reward model that stops learning: non-finite weights after a session's training, or an accuracy on its
  own labels at most `min_reward_acc` for `reward_patience` sessions in a row.
`on_divergence=stop` ends the run with one line (the last checkpoint stays as it was); `rollback` reloads the
last checkpoint and trains on from there, with fresh random draws, up to `max_rollbacks` times.
"""
from __future__ import annotations

import math
from typing import Any


POLICIES = ("stop", "rollback")
DIVERGENCE_FIELDS = ("frame", "step", "reason", "action")


class Diverged(Exception):
    def __init__(self, frame: int, reason: str):
        self.frame, self.reason = frame, reason
        super().__init__(f"training diverged at frame {frame}: {reason}")


class DivergenceGuard:
    def __init__(self, q_bound: float, min_reward_acc: float, reward_patience: int):
        self.q_bound = q_bound
        self.min_reward_acc = min_reward_acc
        self.reward_patience = reward_patience
        self.poor_sessions = 0

    def check_update(self, metrics: dict[str, float], frame: int) -> None:
        for key, value in metrics.items():
            if not math.isfinite(value):
                raise Diverged(frame, f"{key} is {value}")
        q = metrics.get("actor_q", 0.0)
        if abs(q) > self.q_bound:
            raise Diverged(frame, f"mean Q {q:.4g} is past the reward bound {self.q_bound:.4g}")

    def check_reward(self, accuracy: float, finite: bool, frame: int) -> None:
        if not finite:
            raise Diverged(frame, "the reward model's weights are no longer finite")
        if math.isnan(accuracy):
            return  # nothing labelled yet (every pair skipped): not a sign of divergence
        self.poor_sessions = self.poor_sessions + 1 if accuracy <= self.min_reward_acc else 0
        if self.poor_sessions >= self.reward_patience:
            raise Diverged(frame, f"the reward model has stopped learning (accuracy {accuracy:.3f} on its own "
                                  f"labels, at most {self.min_reward_acc} for {self.poor_sessions} sessions)")

    def state_dict(self) -> dict[str, Any]:
        return {"poor_sessions": self.poor_sessions}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.poor_sessions = state.get("poor_sessions", 0)
