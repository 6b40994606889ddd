"""The preference store: the labelled pairs, as segment starts and targets.

The store keeps indices, never pixels: each pair is two segment starts (absolute replay indices) and the
target P(second preferred). Pixels are read back from the replay buffer when the reward model trains.
Temporal augmentation (`temporal_augmentation.py`) reads a window of `segment + 2·time_shift` transitions
around each stored segment.
"""
from __future__ import annotations

from typing import Any

import numpy as np

from drq_pref.foundations.errors import require_int
from drq_pref.rl.replay import ReplayBuffer


def window_length(segment: int, time_shift: int) -> int:
    """The transitions a pair's window spans: the segment and the temporal augmentation's shift on both sides (the
    one place this sum is written: query sampling, reward training, datasets and the session's wait all use it)."""
    return int(segment) + 2 * int(time_shift)


class PreferenceStore:
    @property
    def window(self) -> int:
        return window_length(self.segment, self.time_shift)

    def __init__(self, segment: int, time_shift: int = 0):
        require_int("feedback.segment", segment)
        self.segment = segment
        self.time_shift = time_shift
        self.starts_1 = np.zeros(0, np.int64)
        self.starts_2 = np.zeros(0, np.int64)
        self.targets = np.zeros(0, np.float32)

    def __len__(self) -> int:
        return len(self.targets)

    def add(self, starts_1: np.ndarray, starts_2: np.ndarray, targets: np.ndarray) -> None:
        self.starts_1 = np.concatenate([self.starts_1, np.asarray(starts_1, np.int64)])
        self.starts_2 = np.concatenate([self.starts_2, np.asarray(starts_2, np.int64)])
        self.targets = np.concatenate([self.targets, np.asarray(targets, np.float32)])

    def held(self, buffer: ReplayBuffer) -> np.ndarray:
        """Indices of pairs whose windows the buffer still holds (FIFO eviction may drop old ones)."""
        first = np.minimum(self.starts_1, self.starts_2) - self.time_shift
        return np.flatnonzero(first >= buffer.oldest)

    def state_dict(self) -> dict[str, Any]:
        return {"segment": self.segment, "time_shift": self.time_shift, "starts_1": self.starts_1,
                "starts_2": self.starts_2, "targets": self.targets}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.segment, self.time_shift = state["segment"], state["time_shift"]
        self.starts_1, self.starts_2, self.targets = state["starts_1"], state["starts_2"], state["targets"]
