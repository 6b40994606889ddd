"""Replay buffers of pixel episodes for the benchmarks in scripts/: uniformly random (a run's seed frames), or
each episode from a policy of a given list."""
from __future__ import annotations

from typing import Any, Callable, Sequence

import numpy as np

Policy = Callable[[Any], np.ndarray]  # a time step -> an action


def fill_with_random_episodes(env: Any, buffer: Any, episodes: int, rng: np.random.Generator,
                              policies: Sequence[Policy | None] = (None,)) -> list[int]:
    """Episode i follows policies[i % len(policies)] (None: uniform random actions); returns which, per episode."""
    used = []
    for i in range(episodes):
        policy = policies[i % len(policies)]
        used.append(i % len(policies))
        ts = env.reset()
        buffer.add(ts)
        while not ts.last():
            action = (rng.uniform(-1, 1, env.action_spec().shape) if policy is None else policy(ts))
            ts = env.step(np.asarray(action, np.float32))
            buffer.add(ts)
    return used
