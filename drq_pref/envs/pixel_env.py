"""Action repeat and frame stacking over a frame source: what the agent sees.

The simulator runs `action_repeat` steps per agent step and renders once, at the end; rewards are summed
over the repeat (discount-weighted, as DrQ-v2 does). The observation stacks the last `frame_stack` frames,
the first frame repeated at an episode start.
"""
from __future__ import annotations

from collections import deque
from typing import Any, Protocol

import dm_env
import numpy as np
from dm_env import specs

from drq_pref.envs.timestep import TimeStep
from drq_pref.foundations.errors import DrqPrefError


class SimulatorDiverged(DrqPrefError):
    """The simulator's state went invalid (NaN, inf or a blow-up) in a step or a reset, so its episode cannot go
    on: most often a diverged policy's non-finite actions. A source raises it in place of its simulator's own
    error; whoever steps the env decides what becomes of the run."""


class FrameSource(Protocol):
    action_dim: int
    has_success: bool
    max_steps: int  # simulator steps an episode
    max_reward: float  # largest reward of one simulator step
    rerenders: bool  # clips for people can be re-rendered from stored simulator states, at any size
    exact_resume: bool  # replay_episode puts the simulator back exactly where it stood

    def reset(self) -> None: ...
    def step(self, action: np.ndarray) -> tuple[float, float, bool, float | None]: ...
    def render(self, size: int | None = None) -> np.ndarray: ...
    def physics_state(self) -> np.ndarray | None: ...  # None: no simulator state to store (nor to re-render)
    def scene_state(self) -> np.ndarray | None: ...
    def render_state(self, state: np.ndarray, scene: np.ndarray, size: int) -> np.ndarray: ...
    def get_rng_state(self) -> Any: ...
    def set_rng_state(self, state: Any) -> None: ...
    def close(self) -> None: ...


class PixelEnv:
    """dm_env-style pixel environment: `reset()` and `step(action)` return `TimeStep`s."""

    def __init__(self, source: FrameSource, name: str, action_repeat: int, frame_stack: int, image_size: int):
        self.source = source
        self.name = name
        self.action_repeat = action_repeat
        self.frame_stack = frame_stack
        self.image_size = image_size
        self._frames: deque[np.ndarray] = deque(maxlen=frame_stack)
        self._success = 0.0

    @property
    def episode_length(self) -> int:
        """Agent steps an episode (time limit over the action repeat)."""
        return -(-self.source.max_steps // self.action_repeat)

    @property
    def rerenders(self) -> bool:
        """Clips for people can be re-rendered from stored states (`render_state`) at any size; where False
        they come from the frames the replay buffer stored, and steps carry no physics state."""
        return bool(self.source.rerenders)

    @property
    def exact_resume(self) -> bool:
        """`replay_episode` puts the simulator back exactly where an unfinished episode stood."""
        return bool(self.source.exact_resume)

    @property
    def max_step_reward(self) -> float:
        """Largest reward of one agent step (summed over the action repeat): the scale of R̂ in eval.csv."""
        return self.source.max_reward * self.action_repeat

    def observation_spec(self) -> specs.BoundedArray:
        shape = (3 * self.frame_stack, self.image_size, self.image_size)
        return specs.BoundedArray(shape, np.uint8, 0, 255, name="observation")

    def action_spec(self) -> specs.BoundedArray:
        return specs.BoundedArray((self.source.action_dim,), np.float32, -1.0, 1.0, name="action")

    def _frame(self) -> np.ndarray:
        return np.ascontiguousarray(self.source.render().transpose(2, 0, 1))

    def _observation(self) -> np.ndarray:
        return np.concatenate(list(self._frames), axis=0)

    @property
    def last_frame(self) -> np.ndarray:
        """The newest (3, H, W) frame: what the replay buffer stores."""
        return self._frames[-1]

    def reset(self) -> TimeStep:
        self.source.reset()
        frame = self._frame()
        for _ in range(self.frame_stack):
            self._frames.append(frame)
        self._success = 0.0
        action = np.zeros(self.source.action_dim, np.float32)
        success = 0.0 if self.source.has_success else None
        return TimeStep(dm_env.StepType.FIRST, 0.0, 1.0, self._observation(), action, success,
                        self.source.physics_state(), self.source.scene_state())

    def _repeat(self, action: np.ndarray) -> tuple[float, float, bool]:
        """`action_repeat` simulator steps, unrendered: the reward summed (discount-weighted), the discount."""
        reward, discount, last = 0.0, 1.0, False
        for _ in range(self.action_repeat):
            r, d, last, success = self.source.step(action)
            reward += r * discount
            discount *= d
            if success is not None:
                self._success = max(self._success, success)
            if last:
                break
        return reward, discount, last

    def step(self, action: np.ndarray) -> TimeStep:
        action = np.asarray(action, dtype=np.float32)
        reward, discount, last = self._repeat(action)
        self._frames.append(self._frame())
        step_type = dm_env.StepType.LAST if last else dm_env.StepType.MID
        success_flag = self._success if self.source.has_success else None
        return TimeStep(step_type, reward, discount, self._observation(), action, success_flag,
                        self.source.physics_state())

    def replay_episode(self, start_rng: Any, actions: np.ndarray, observation: np.ndarray) -> TimeStep:
        """Put the simulator back where an unfinished episode stood, for an exact resume.

        Resets from the RNG state the episode began with and repeats its actions unrendered: MuJoCo is
        deterministic, so physics, warm starts and whatever a task keeps outside the physics (targets, step
        counters) come back bit for bit, for any source whose `exact_resume` holds (DMC, Meta-World, MuJoCo
        Gymnasium envs, dm_control factories); elsewhere it is a best effort. The frames come from the replay buffer
        (`observation`, the stacked frames the agent saw last); the RNG ends where it stood before the call.
        """
        now = self.get_rng_state()
        self.source.set_rng_state(start_rng)
        self.source.reset()
        self._success = 0.0
        reward, discount = 0.0, 1.0
        for action in np.asarray(actions, np.float32):
            reward, discount, last = self._repeat(action)
            if last:
                raise DrqPrefError("the replayed episode ended early: the simulator did not replay exactly "
                                   "(another mujoco build than the one that wrote the checkpoint?)")
        self._frames.clear()
        self._frames.extend(observation.reshape(self.frame_stack, -1, *observation.shape[1:]))
        self.source.set_rng_state(now)
        step_type = dm_env.StepType.MID if len(actions) else dm_env.StepType.FIRST
        action = actions[-1] if len(actions) else np.zeros(self.source.action_dim, np.float32)
        success_flag = self._success if self.source.has_success else None
        return TimeStep(step_type, reward, discount, self._observation(), action, success_flag,
                        self.source.physics_state())

    def render(self, size: int = 256) -> np.ndarray:
        """An (H, W, 3) frame for videos, larger than what the agent sees."""
        return self.source.render(size)

    def render_state(self, state: np.ndarray, scene: np.ndarray, size: int = 256) -> np.ndarray:
        """An (H, W, 3) frame of a stored step (its physics and its episode's scene), at a size people can
        judge (labelling clips). Meta-World shows two views stacked, corner above top-down, as the paper's
        human study did."""
        return self.source.render_state(state, scene, size)

    def get_rng_state(self) -> Any:
        return self.source.get_rng_state()

    def set_rng_state(self, state: Any) -> None:
        self.source.set_rng_state(state)

    def close(self) -> None:
        self.source.close()
