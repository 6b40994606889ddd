"""The time step every environment in drq_pref returns (dm_env's fields plus the action and success)."""
from __future__ import annotations

from typing import NamedTuple, Optional

import dm_env
import numpy as np


class TimeStep(NamedTuple):
    step_type: dm_env.StepType
    reward: float
    discount: float
    observation: np.ndarray  # uint8, (3 * frame_stack, H, W)
    action: np.ndarray  # the action that led here; zeros on the first step
    success: Optional[float] = None  # Meta-World only: max of the per-step flag so far this episode
    physics: Optional[np.ndarray] = None  # the simulator state after this step, to re-render it for people
    scene: Optional[np.ndarray] = None  # first steps only: the model fields the episode's start set (rendering.py)

    def first(self) -> bool:
        return self.step_type == dm_env.StepType.FIRST

    def mid(self) -> bool:
        return self.step_type == dm_env.StepType.MID

    def last(self) -> bool:
        return self.step_type == dm_env.StepType.LAST
