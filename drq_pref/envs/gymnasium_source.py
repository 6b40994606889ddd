"""A Gymnasium environment as a frame source: `gym:<ID>` tasks and factories that return a `gymnasium.Env`.

MuJoCo-based envs (gymnasium's MujocoEnv, or any env whose `unwrapped` holds a mujoco `model` and `data`) are
drawn here, from their simulator state, with their own camera setup: so a stored state re-renders at any size
and replaying an episode's actions puts the simulator back exactly. Any other env is drawn by its own
`render()`, resized: its clips come from the frames the replay buffer stored.
"""
from __future__ import annotations

import copy
from typing import Any

import numpy as np

from drq_pref.envs.gymnasium_frames import MujocoFrames, RgbFrames, is_mujoco
from drq_pref.foundations.errors import DrqPrefError
from drq_pref.foundations.imports import one_line

SUCCESS_KEYS = ("success", "is_success")  # Meta-World's and gymnasium-robotics' names
DEFAULT_REWARD_BOUND = 1.0  # the largest reward of one step when neither the env nor the user says


def box_bounds(space: Any, task: str) -> tuple[np.ndarray, np.ndarray]:
    """The finite (low, high) of a Box action space, as float64; anything else is refused in one line."""
    from gymnasium import spaces

    if not isinstance(space, spaces.Box):
        raise DrqPrefError(f"task {task!r} has a {type(space).__name__} action space ({space}): drq_pref's agent "
                           f"needs continuous actions, a gymnasium.spaces.Box with finite bounds")
    low, high = np.asarray(space.low, np.float64), np.asarray(space.high, np.float64)
    if not (np.isfinite(low).all() and np.isfinite(high).all()):
        raise DrqPrefError(f"task {task!r} has an unbounded action space ({space}): the agent's actions in [-1, 1] "
                           f"are rescaled to the bounds, so give the Box finite low and high")
    return low, high


def time_limit(env: Any, task: str) -> tuple[Any, int]:
    """The env (wrapped in a TimeLimit where only its spec names one) and its steps an episode."""
    import gymnasium
    from gymnasium.wrappers import TimeLimit

    layer = env
    while isinstance(layer, gymnasium.Wrapper):
        if isinstance(layer, TimeLimit):
            return env, int(layer._max_episode_steps)
        layer = layer.env
    steps = getattr(getattr(env, "spec", None), "max_episode_steps", None)
    if steps:
        return TimeLimit(env, int(steps)), int(steps)
    raise DrqPrefError(f"task {task!r} has no time limit: wrap its env in gymnasium.wrappers.TimeLimit(env, "
                       f"max_episode_steps=N), register it with max_episode_steps, or (gym:<ID>) pass "
                       f"env_kwargs={{max_episode_steps: N}}")


class GymnasiumSource:
    """One Gymnasium env, seeded once: `reset(seed=seed)` at construction, later resets draw from its RNG."""

    def __init__(self, env: Any, task: str, seed: int, image_size: int, render_quality: str,
                 reward_bound: float | None = None):
        self.task = task
        mode = getattr(env, "render_mode", None)
        if mode != "rgb_array":
            raise DrqPrefError(f"task {task!r}: its env renders with render_mode={mode!r}; drq_pref learns from "
                               f"pixels, so create it with render_mode='rgb_array'")
        space = env.action_space
        self._low, self._high = box_bounds(space, task)
        self._shape, self._dtype = space.shape, space.dtype
        self._env, self.max_steps = time_limit(env, task)
        self.action_dim = int(np.prod(self._shape))
        self.max_reward = DEFAULT_REWARD_BOUND if reward_bound is None else float(reward_bound)
        if is_mujoco(env.unwrapped):
            self._frames: MujocoFrames | RgbFrames = MujocoFrames(env.unwrapped, image_size, render_quality)
        else:
            self._frames = RgbFrames(self._env, task, image_size)
        self.rerenders = self.exact_resume = isinstance(self._frames, MujocoFrames)
        self.has_success = self._probe(seed)
        self._call("reset", lambda: self._env.reset(seed=seed))  # the probe's step undone: seed s is seed s
        self._env.action_space.seed(seed)

    def _call(self, what: str, call: Any) -> Any:
        try:
            return call()
        except DrqPrefError:
            raise
        except Exception as exc:  # a user's env failing at its first call: one line, no traceback
            raise DrqPrefError(f"task {self.task!r}: its env's {what} raised {one_line(exc)}") from None

    def _probe(self, seed: int) -> bool:
        """One seeded reset and step: whether the env reports success, and that it renders at all."""
        _, info = self._call("reset", lambda: self._env.reset(seed=seed))
        if isinstance(self._frames, RgbFrames):
            self._call("render", lambda: self._frames.render())
        middle = np.zeros(self.action_dim, np.float32)
        step_info = self._call("step", lambda: self._env.step(self._scaled(middle)))[4]
        return any(key in found for found in (info, step_info) for key in SUCCESS_KEYS)

    def _scaled(self, action: np.ndarray) -> np.ndarray:
        """[-1, 1] to the Box's bounds, in float64, clipped (an action may stray past ±1), in the space's dtype."""
        scaled = self._low + (action.astype(np.float64).reshape(self._shape) + 1.0) * 0.5 * (self._high - self._low)
        return np.clip(scaled, self._low, self._high).astype(self._dtype)

    def reset(self) -> None:
        self._env.reset()

    def step(self, action: np.ndarray) -> tuple[float, float, bool, float | None]:
        """One env step; the discount is 0 only where the episode terminated (a time limit keeps 1)."""
        _, reward, terminated, truncated, info = self._env.step(self._scaled(action))
        success = next((info[key] for key in SUCCESS_KEYS if key in info), None) if self.has_success else None
        return (float(reward), 0.0 if terminated else 1.0, bool(terminated or truncated),
                None if success is None else float(success))

    def render(self, size: int | None = None) -> np.ndarray:
        return self._frames.render(size)

    def physics_state(self) -> np.ndarray | None:
        return self._frames.physics_state()

    def scene_state(self) -> np.ndarray | None:
        return self._frames.scene_state()

    def render_state(self, state: np.ndarray, scene: np.ndarray, size: int) -> np.ndarray:
        if not isinstance(self._frames, MujocoFrames):
            raise DrqPrefError(f"task {self.task!r} is not MuJoCo-based: its steps keep no simulator state to "
                               f"re-render, so its clips come from the stored frames")
        return self._frames.render_state(state, scene, size)

    def get_rng_state(self) -> Any:
        return copy.deepcopy(self._env.unwrapped.np_random.bit_generator.state)

    def set_rng_state(self, state: Any) -> None:
        self._env.unwrapped.np_random.bit_generator.state = copy.deepcopy(state)

    def close(self) -> None:
        self._frames.close()
        self._env.close()
