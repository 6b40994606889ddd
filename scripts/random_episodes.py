"""Replay buffers of uniformly random pixel episodes (a run's seed frames), for the benchmarks in scripts/."""
from __future__ import annotations

from typing import Any

import numpy as np


def fill_with_random_episodes(env: Any, buffer: Any, episodes: int, rng: np.random.Generator) -> None:
    for _ in range(episodes):
        ts = env.reset()
        buffer.add(ts)
        while not ts.last():
            ts = env.step(rng.uniform(-1, 1, env.action_spec().shape).astype(np.float32))
            buffer.add(ts)
