"""Guarded training: notice when a run has gone bad, and say so, instead of training on garbage unseen.

Three symptoms, each logged with its frame to `divergence.csv`:
- a NaN or inf in any loss or Q value of an agent update;
- a critic past the reward bound: |Q| > q_margin · r_max / (1 − γ), where r_max bounds one agent step's reward
  (the environment's for true rewards, 1 for the ensemble's tanh output);
- a reward model that stops learning: non-finite weights after a session's training, or an accuracy on its
  own labels at most `min_reward_acc` for `reward_patience` sessions in a row.
`on_divergence=train_on` (the default) logs a symptom when it begins, warns in one line and trains on, as the
official code does: a reproduction's aggregate over seeds must not lose exactly the runs that struggle. A
symptom that lasts is logged once; one that clears and comes back is logged again. `stop` ends the run with one
line (the last checkpoint stays as it was); `rollback` reloads the last checkpoint and trains on from there,
with fresh random draws, up to `max_rollbacks` times.
A fourth, the simulator diverging in a step or a reset (`SimulatorDiverged`, mostly a diverged policy's NaN
actions), cannot be trained on: it is logged too, and stops the run or rolls it back whatever the policy.
"""
from __future__ import annotations

import math
import sys
from typing import Any, Callable

from drq_pref.foundations.errors import DrqPrefError
from drq_pref.foundations.files import CSVLog
from drq_pref.foundations.folder import Folder

DIVERGENCE_FIELDS = ("frame", "step", "reason", "action")


class Diverged(Exception):
    def __init__(self, frame: int, reason: str):
        self.frame, self.reason = frame, reason
        super().__init__(f"training diverged at frame {frame}: {reason}")


def stopped(event: Diverged, policy: str, rollbacks: int, newest: int | None) -> DrqPrefError:
    """The one line a run ends with when it stops on a divergence: what went wrong and where, why it stopped,
    and what is left to go on from (the last checkpoint, which the diverged state never overwrites)."""
    why = {"stop": "", "rollback": f" after {rollbacks} rollbacks"}.get(policy, ": the simulator cannot step on")
    if newest is None:
        return DrqPrefError(f"{event}; stopped{why} (on_divergence={policy}); no checkpoint had been written")
    retry = "" if policy == "rollback" else " (with on_divergence=rollback, a divergence retries from it with " \
                                           "fresh random draws)"
    return DrqPrefError(f"{event}; stopped{why} (on_divergence={policy}); the last checkpoint (frame {newest}) is "
                        f"kept: resume=true goes on from it{retry}")


class DivergenceGuard:
    """`notice`: called with each event instead of raising it (train_on); None raises `Diverged`."""

    def __init__(self, q_bound: float, min_reward_acc: float, reward_patience: int,
                 notice: Callable[[Diverged], None] | None = None):
        self.q_bound = q_bound
        self.min_reward_acc = min_reward_acc
        self.reward_patience = reward_patience
        self.notice = notice
        self.poor_sessions = 0
        self.active: set[str] = set()  # symptoms under way, noticed once (train_on)

    @classmethod
    def from_settings(cls, cfg: Any, reward_bound: float, train_on: Callable[[Diverged], None]) -> "DivergenceGuard":
        """The run's guard: Q past `guard.q_margin` × the largest return the reward bound allows, a reward model
        below `guard.min_reward_acc` for `guard.reward_patience` sessions; `train_on` notices events under
        on_divergence=train_on, any other policy raises them."""
        return cls(cfg.guard.q_margin * reward_bound / (1 - cfg.discount), cfg.guard.min_reward_acc,
                   cfg.guard.reward_patience, train_on if cfg.on_divergence == "train_on" else None)

    def _symptom(self, name: str, present: bool, frame: int, reason: Callable[[], str]) -> None:
        if not present:
            self.active.discard(name)
            return
        if self.notice is None:
            raise Diverged(frame, reason())
        if name not in self.active:
            self.active.add(name)
            self.notice(Diverged(frame, reason()))

    def check_update(self, metrics: dict[str, float], frame: int, bounded: bool = True) -> None:
        """`bounded`: the update's reward has the bound Q is held to (an intrinsic reward has none)."""
        bad = next(((k, v) for k, v in metrics.items() if not math.isfinite(v)), None)
        self._symptom("not_finite", bad is not None, frame, lambda: f"{bad[0]} is {bad[1]}")
        if not bounded:
            return
        q = metrics.get("actor_q", 0.0)
        self._symptom("q_bound", abs(q) > self.q_bound, frame,
                      lambda: f"mean Q {q:.4g} is past the reward bound {self.q_bound:.4g}")

    def check_reward(self, accuracy: float, finite: bool, frame: int) -> None:
        self._symptom("reward_weights", not finite, frame, lambda: "the reward model's weights are no longer finite")
        if not finite or math.isnan(accuracy):
            return  # nothing labelled yet (every pair skipped): not a sign of divergence
        self.poor_sessions = self.poor_sessions + 1 if accuracy <= self.min_reward_acc else 0
        self._symptom("reward_stuck", self.poor_sessions >= self.reward_patience, frame, lambda: (
            f"the reward model has stopped learning (accuracy {accuracy:.3f} on its own labels, at most "
            f"{self.min_reward_acc} for {self.poor_sessions} sessions)"))

    def state_dict(self) -> dict[str, Any]:
        return {"poor_sessions": self.poor_sessions, "active": sorted(self.active)}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.poor_sessions, self.active = state["poor_sessions"], set(state["active"])


class DivergenceLog:
    """`divergence.csv`, opened at the first event (a run without one has no such file), and the warning line
    of an event trained on."""

    def __init__(self, run: Folder):
        self.run, self.path = run, run / "divergence.csv"
        self.log: CSVLog | None = None

    def write(self, event: Diverged, step: int, action: str) -> None:
        if self.log is None:
            self.log = CSVLog(self.run, "divergence.csv", DIVERGENCE_FIELDS)
        self.log.write({"frame": event.frame, "step": step, "reason": event.reason, "action": action})
        if action == "train_on":
            self.log.sync()  # a warning's row is on disk before the person reads the line
            print(f"drq-pref-train: warning: {event}; training on (on_divergence=train_on; logged in {self.path})",
                  file=sys.stderr, flush=True)

    def sync(self) -> None:
        if self.log is not None:
            self.log.sync()

    def close(self) -> None:
        if self.log is not None:
            self.log.close()
