"""QPA's hybrid experience replay: part of each batch from the most recent episodes, the policy's own data.

Each sample is a recent one with probability ω (`replay_mixing.recent_ratio`), so the split of a batch is
Binomial(B, ω), as in QPA's code; with ω = 0 every batch is uniform over the whole buffer (DrQ-v2)."""
from __future__ import annotations

from typing import Any

import numpy as np

from drq_pref.rl.replay import ReplayBuffer



class HybridReplay:
    def __init__(self, recent_ratio: float, recent_episodes: int, until: str = "feedback_end"):
        self.recent_ratio, self.recent_episodes, self.until = recent_ratio, recent_episodes, until

    def sample(self, replay: ReplayBuffer, batch_size: int, on: bool) -> dict[str, Any]:
        """A batch; `on` is False once feedback has ended, which stops the mixing unless `until` is run_end."""
        mixing = self.recent_ratio > 0 and (on or self.until == "run_end")
        n_recent = int(replay.rng.binomial(batch_size, self.recent_ratio)) if mixing else 0
        recent = replay.episodes(last=self.recent_episodes) if n_recent else []
        if not recent:
            return replay.sample(batch_size)
        index = np.concatenate([replay.sample_indices(batch_size - n_recent),
                                replay.sample_indices(n_recent, low=recent[0][0])])
        return replay.batch(index)
