"""The B-Pref scripted teacher: synthetic labels from true rewards, with the usual human-like irrationalities.

Order of operations (B-Pref's): skip → equal mask → myopic weighting → rational label → Boltzmann (β > 0)
→ mistakes → equal pairs become 0.5. A target is the probability that the *second* segment is preferred.
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

from drq_pref.errors import DrqPrefError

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


class ScriptedTeacher:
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

    def label(self, rewards_1: np.ndarray, rewards_2: np.ndarray) -> Labels:
        """Labels for pairs of true-reward sequences, each (pairs, steps)."""
        r1, r2 = np.asarray(rewards_1, np.float64), np.asarray(rewards_2, np.float64)
        if r1.shape != r2.shape or r1.ndim != 2:
            raise DrqPrefError(f"teacher needs two (pairs, steps) reward arrays of one shape, got {r1.shape} and {r2.shape}")
        sum_1, sum_2 = r1.sum(1), r2.sum(1)
        kept = np.flatnonzero(np.maximum(sum_1, sum_2) > self.thres_skip)  # 1. skip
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
