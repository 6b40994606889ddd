"""The B-Pref scripted teacher: synthetic labels from true rewards, with the usual human-like irrationalities.

Order of operations (B-Pref's): skip → equal mask → myopic weighting → rational label → Boltzmann (β > 0)
→ mistakes → equal pairs become 0.5. A target is the probability that the *second* segment is preferred.
Every teacher (these, `human`'s people, your own as `teacher.name=module.path:Name`) satisfies `Teacher`.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, NamedTuple, Protocol, runtime_checkable

import numpy as np

from drq_pref.foundations.errors import DrqPrefError
from drq_pref.rl.replay import ReplayBuffer

# (beta, gamma, eps_mistake, eps_skip, eps_equal), B-Pref's six teachers.
PRESETS: dict[str, tuple[float, float, float, float, float]] = {
    "oracle": (-1.0, 1.0, 0.0, 0.0, 0.0),
    "mistake": (-1.0, 1.0, 0.1, 0.0, 0.0),
    "noisy": (1.0, 1.0, 0.0, 0.0, 0.0),
    "skip": (-1.0, 1.0, 0.0, 0.1, 0.0),
    "myopic": (-1.0, 0.9, 0.0, 0.0, 0.0),
    "equal": (-1.0, 1.0, 0.0, 0.0, 0.1),
}


class Labels(NamedTuple):
    targets: np.ndarray  # (kept,) float32 in {0, 0.5, 1}: P(second segment preferred)
    kept: np.ndarray  # indices of the labelled pairs in the query
    skipped: np.ndarray  # indices of the pairs the teacher declined


@dataclass
class Question:
    """What a feedback session asks its teacher: which of each pair of segments is better."""

    buffer: ReplayBuffer
    starts_1: np.ndarray
    starts_2: np.ndarray
    segment: int
    session: int  # 1, 2, ...
    frame: int
    mean_return: float  # of recent episodes, for the scripted teacher's margins
    episode_length: int


@runtime_checkable
class Teacher(Protocol):
    """The seam `teacher.name`: who answers a feedback session's queries.

    `answer` is called once a session, after the sampler, with the session's `Question` (the buffer, both sides'
    segment starts, the segment length, the session's number, frame, recent mean return and episode length). It
    returns the pairs it answered (`starts_1`, `starts_2`: as asked, or, for people resuming a session, as they
    were published) and their `Labels` (targets P(second preferred) of the kept pairs, the indices kept and those
    skipped). `waits_for_people` is read at start (the progress line) and before each session (True: a
    checkpoint is written first, for labelling takes a while); `should_stop`, a function, is set on the teacher
    at start for one that waits to poll. Its state goes into every checkpoint by `state_dict()` (data only:
    tensors, numeric arrays, numbers, strings, lists and dicts of them; e.g. its RNG's state) and comes back on
    resume by `load_state_dict(state)`. `close()` is called once when the run ends."""

    waits_for_people: bool

    def answer(self, question: Question) -> tuple[np.ndarray, np.ndarray, Labels]: ...

    def state_dict(self) -> dict[str, Any]: ...

    def load_state_dict(self, state: dict[str, Any]) -> None: ...

    def close(self) -> None: ...


class ScriptedTeacher:
    """B-Pref's teachers from the true reward; `PRESETS` names the six."""

    waits_for_people = False

    def __init__(self, beta: float = -1.0, gamma: float = 1.0, eps_mistake: float = 0.0, eps_skip: float = 0.0,
                 eps_equal: float = 0.0, seed: int = 0):
        if not 0.0 < gamma <= 1.0:
            raise DrqPrefError(f"teacher gamma must be in (0, 1], got {gamma}")
        for name, eps in (("eps_mistake", eps_mistake), ("eps_skip", eps_skip), ("eps_equal", eps_equal)):
            if not 0.0 <= eps <= 1.0:
                raise DrqPrefError(f"teacher {name} must be in [0, 1], got {eps}")
        self.beta, self.gamma = beta, gamma
        self.eps_mistake, self.eps_skip, self.eps_equal = eps_mistake, eps_skip, eps_equal
        self.thres_skip = 0.0
        self.thres_equal = 0.0
        self.rng = np.random.default_rng(seed)

    @classmethod
    def preset(cls, name: str, seed: int = 0) -> "ScriptedTeacher":
        if name not in PRESETS:
            raise DrqPrefError(f"unknown teacher {name!r}: choose one of {', '.join(PRESETS)}")
        return cls(*PRESETS[name], seed=seed)

    def set_margin(self, mean_episode_return: float, segment: int, episode_length: int) -> None:
        """B-Pref's thresholds: ε times the return a segment-long slice of a recent episode would earn."""
        margin = mean_episode_return * segment / episode_length
        self.thres_skip = margin * self.eps_skip
        self.thres_equal = margin * self.eps_equal

    def answer(self, question: Question) -> tuple[np.ndarray, np.ndarray, Labels]:
        """The pairs as asked, and their labels from the true rewards of the segments."""
        q = question
        self.set_margin(q.mean_return, q.segment, q.episode_length)
        labels = self.label(q.buffer.window(q.starts_1, q.segment, "true_reward")[0],
                            q.buffer.window(q.starts_2, q.segment, "true_reward")[0])
        return q.starts_1, q.starts_2, labels

    def state_dict(self) -> dict[str, Any]:
        return {"rng": self.rng.bit_generator.state}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.rng.bit_generator.state = state["rng"]

    def close(self) -> None:
        pass

    def label(self, rewards_1: np.ndarray, rewards_2: np.ndarray) -> Labels:
        """Labels for pairs of true-reward sequences, each (pairs, steps)."""
        r1, r2 = np.asarray(rewards_1, np.float64), np.asarray(rewards_2, np.float64)
        if r1.shape != r2.shape or r1.ndim != 2:
            raise DrqPrefError(f"teacher needs two (pairs, steps) reward arrays of one shape, got {r1.shape} and {r2.shape}")
        sum_1, sum_2 = r1.sum(1), r2.sum(1)
        kept = np.arange(len(r1))
        if self.thres_skip > 0:  # 1. skip (B-Pref skips nothing at threshold 0, all-zero pairs included)
            kept = np.flatnonzero(np.maximum(sum_1, sum_2) > self.thres_skip)
        skipped = np.setdiff1d(np.arange(len(r1)), kept)
        r1, r2, sum_1, sum_2 = r1[kept], r2[kept], sum_1[kept], sum_2[kept]
        equal = np.abs(sum_1 - sum_2) < self.thres_equal  # 2. equal mask (undiscounted)
        steps = r1.shape[1]
        weights = self.gamma ** np.arange(steps - 1, -1, -1)  # 3. myopia: the latest step weighs 1
        s1, s2 = r1 @ weights, r2 @ weights
        if self.beta > 0:  # 5. Boltzmann-rational instead of 4.
            logits = self.beta * np.stack([s1, s2], 1)
            logits -= logits.max(1, keepdims=True)
            p_second = np.exp(logits[:, 1]) / np.exp(logits).sum(1)
            labels = (self.rng.random(len(kept)) < p_second).astype(np.float32)
        else:  # 4. rational
            labels = (s1 < s2).astype(np.float32)
        flip = self.rng.random(len(kept)) <= self.eps_mistake  # 6. mistakes
        if self.eps_mistake <= 0:
            flip[:] = False
        labels[flip] = 1.0 - labels[flip]
        labels[equal] = 0.5  # 7. equally preferable
        return Labels(labels, kept, skipped)
