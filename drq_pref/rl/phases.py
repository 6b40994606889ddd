"""A run's phases, in frames: the one model the loop, the feedback schedule, the cost model and the progress line
read, so that none of them keeps its own copy of the arithmetic.

    seed          random actions (`num_expl_steps`), no update, frames [0, seed]
    unsupervised  PEBBLE's pre-training on an intrinsic reward: one update every agent step, (seed, seed + unsup)
    feedback      from the transition (seed + unsup: the first session) while the label budget lasts
    after         the rest of the budget, on the learned reward as the last session left it

A run on the environment's reward has no sessions: its phases are seed and `training`. The unsupervised phase
is empty unless `num_unsup_frames` > 0 (every published pixel run: 0), and then it runs as the authors' pixel code
does: step `seed / action_repeat` has no update (its rule is strictly past the seed steps) and the transition step
runs the first session and its burst of updates instead.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Iterable

SEED, UNSUPERVISED, FEEDBACK, AFTER, TRAINING = "seed", "unsupervised", "feedback", "after feedback", "training"


@dataclass(frozen=True)
class FeedbackPlan:
    """The feedback section's schedule: a session every `every_frames` while `max_feedback` labels last."""

    every_frames: int
    max_feedback: int
    queries_per_session: int


@dataclass(frozen=True)
class Timeline:
    action_repeat: int
    train_frames: int
    seed_frames: int
    unsup_frames: int
    update_every: int
    feedback: FeedbackPlan | None = None  # None: the environment's reward, no session

    @classmethod
    def from_settings(cls, cfg: Any) -> "Timeline":
        """From a run's composed settings."""
        feedback = cfg.feedback
        plan = (FeedbackPlan(feedback.every_frames, feedback.max_feedback, feedback.queries_per_session)
                if cfg.reward.learned else None)
        return cls(cfg.action_repeat, cfg.num_train_frames, cfg.num_seed_frames, cfg.num_unsup_frames,
                   cfg.update_every_steps, plan)

    # ------------------------------------------------------------------ where a frame falls
    @property
    def transition_frame(self) -> int:
        """Where learning from the reward begins: the first session of a learned reward (seed + unsup frames)."""
        return self.seed_frames + self.unsup_frames

    @property
    def last_frame(self) -> int:
        """The loop stops at the first whole agent step at or past the budget."""
        return -(-self.train_frames // self.action_repeat) * self.action_repeat

    def phase(self, frame: int, feedback_active: bool = True) -> str:
        if frame < self.seed_frames:
            return SEED
        if frame < self.transition_frame:
            return UNSUPERVISED if frame > self.seed_frames else SEED
        if self.feedback is None:
            return TRAINING
        return FEEDBACK if feedback_active else AFTER

    def spans(self) -> dict[str, list[int]]:
        """Each phase's frames [first, end) as far as settings fix them, for run_info.json (feedback ends when the
        label budget does)."""
        out = {SEED: [0, self.seed_frames]}
        if self.unsup_frames:
            out[UNSUPERVISED] = [self.seed_frames, self.transition_frame]
        out[FEEDBACK if self.feedback is not None else TRAINING] = [self.transition_frame, self.last_frame]
        return out

    def in_unsupervised(self, frame: int) -> bool:
        return self.seed_frames < frame < self.transition_frame

    def updates_at(self, frame: int, step: int) -> int:
        """Agent updates the loop owes a step before any replay ratio: none in the seed frames; one every step of
        the unsupervised phase (no `update_every_steps` gate, as the official code); then one every
        `update_every_steps`."""
        if self.in_unsupervised(frame):
            return 1
        if frame < self.transition_frame or step % self.update_every:
            return 0
        return 1

    # ------------------------------------------------------------------ feedback sessions
    def next_session_frame(self, last_session_frame: float) -> float:
        """The first frame at which the next session may run: the transition, then `every_frames` after the last."""
        every = self.feedback.every_frames if self.feedback is not None else 0
        return max(self.transition_frame, last_session_frame + every)

    def session_frames(self, episode_frames: int) -> list[int]:
        """The frames a run's sessions fall on when every episode lasts `episode_frames` (its first one ends there,
        and holds a window), as the loop meets them: on the frames a step reaches, before the budget's end."""
        if self.feedback is None:
            return []
        frames, last, asked = [], -math.inf, 0
        while asked < self.feedback.max_feedback:
            due = max(self.next_session_frame(last), episode_frames)
            frame = math.ceil(due / self.action_repeat) * self.action_repeat
            if frame >= self.train_frames:
                break
            frames.append(frame)
            last, asked = frame, asked + min(self.feedback.queries_per_session, self.feedback.max_feedback - asked)
        return frames

    # ------------------------------------------------------------------ counts, for the cost model
    def unsupervised_updates(self) -> int:
        """Updates of the unsupervised phase: one each step strictly between the seed steps and the transition."""
        first = self.seed_frames // self.action_repeat + 1
        last = min(math.ceil(self.transition_frame / self.action_repeat), math.ceil(self.train_frames /
                                                                                 self.action_repeat))
        return max(last - first, 0) if self.unsup_frames else 0

    def regular_update_steps(self, first_frame: float, last_frame: float) -> float:
        """Steps with a regular update (one every `update_every_steps`) in [first_frame, last_frame), counted from
        the transition on."""
        lo, hi = max(first_frame, self.transition_frame), min(last_frame, self.train_frames)
        return max(hi - lo, 0) / self.action_repeat / self.update_every


def segments_held(episodes: Iterable[tuple[int, int]], window: int) -> bool:
    """A complete episode (first index, transitions) in the query buffer holds a window: a due session waits for
    one (segments never cross an episode's end)."""
    return any(n >= window for _, n in episodes)
