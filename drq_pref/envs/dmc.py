"""DeepMind Control Suite as a frame source: physics steps and camera renders, nothing stacked yet."""
from __future__ import annotations

from typing import Any

import numpy as np
from dm_control.rl.control import PhysicsError

from drq_pref.envs.pixel_env import SimulatorDiverged
from drq_pref.envs.rendering import FAST_OFF_FLAGS, prepare_fast, scene_state, set_scene


def dmc_task_names() -> dict[str, tuple[str, str]]:
    """`walker_walk` -> ('walker', 'walk'), for every task in the suite (DrQ-v2's naming)."""
    from dm_control import suite

    return {f"{domain}_{task}": (domain, task) for domain, task in suite.ALL_TASKS}


def diverged(error: PhysicsError, action: np.ndarray | None = None) -> SimulatorDiverged:
    """dm_control's PhysicsError (MuJoCo flagged a NaN, inf or huge value) as one line with its likely cause."""
    flagged = str(error).rsplit(": ", 1)[-1]  # "Physics state is invalid. Warning(s) raised: mjWARN_BADCTRL"
    if action is None:
        cause = "at a reset"
    elif np.isfinite(action).all():
        cause = "on a finite action (an unstable model, or a policy driving it to extremes)"
    else:
        cause = f"on a non-finite action {np.array2string(action, precision=3)}: the policy has diverged"
    return SimulatorDiverged(f"the simulator diverged ({flagged}) {cause}")


class DMCSource:
    """One DMC task. Seeded as dm_control does it, so seed s replays `suite.load(..., random=s)` exactly.

    `from_env` wraps a dm_control environment a user's factory built (a custom domain, `suite.load(...)`): both
    paths share `_attach`, so a factory returning `suite.load(d, t, task_kwargs={"random": s})` is this task.
    """

    rerenders = True  # clips re-render from stored physics states at any size
    exact_resume = True  # MuJoCo replays an episode's actions bit for bit

    def __init__(self, domain: str, task: str, seed: int, image_size: int, render_quality: str):
        from dm_control import suite

        env = suite.load(domain, task, task_kwargs={"random": seed}, visualize_reward=False)
        self._attach(env, 2 if domain == "quadruped" else 0, image_size, render_quality, 1.0)

    @classmethod
    def from_env(cls, env: Any, image_size: int, render_quality: str, max_reward: float = 1.0,
                 camera_id: int = 0) -> "DMCSource":
        """A frame source over an environment built elsewhere; its step limit is `env._step_limit`."""
        source = cls.__new__(cls)
        source._attach(env, camera_id, image_size, render_quality, max_reward)
        return source

    def _attach(self, env: Any, camera_id: int, image_size: int, render_quality: str, max_reward: float) -> None:
        self._env = env
        self.camera_id = camera_id
        self.image_size = image_size
        self._flags: dict[str, bool] | None = None
        self._cameras: dict[int, Any] = {}
        if render_quality == "fast":
            # Must happen before the first render: dm_control builds its GL buffers lazily from the model.
            prepare_fast(self._env.physics.model.ptr)
            self._flags = {flag: False for flag in FAST_OFF_FLAGS}
        spec = self._env.action_spec()
        self.action_dim = int(spec.shape[0])
        self._low, self._high = spec.minimum, spec.maximum
        self.max_reward = max_reward  # 1 for the suite: every suite reward lies in [0, 1]
        self.has_success = False
        self.max_steps = int(round(self._env._step_limit))  # simulator steps an episode (1000 in the suite)

    def reset(self) -> None:
        try:
            self._env.reset()
        except PhysicsError as error:
            raise diverged(error) from None

    def step(self, action: np.ndarray) -> tuple[float, float, bool, float | None]:
        """One simulator step from an action in [-1, 1]; returns reward, discount, last, success."""
        scaled = self._low + (action.astype(np.float64) + 1.0) * 0.5 * (self._high - self._low)
        try:
            ts = self._env.step(scaled)
        except PhysicsError as error:
            raise diverged(error, action) from None
        return float(ts.reward or 0.0), float(ts.discount if ts.discount is not None else 1.0), ts.last(), None

    def render(self, size: int | None = None) -> np.ndarray:
        """(H, W, 3) uint8 from the task's camera."""
        size = size or self.image_size
        camera = self._cameras.get(size)
        if camera is None:
            # physics.render would build a Camera, and with it a whole mjvScene, on every call: a third of a
            # fast 84x84 render. One per size; the physics object (and so the camera) outlives env.reset().
            from dm_control.mujoco.engine import Camera

            camera = self._cameras[size] = Camera(self._env.physics, size, size, self.camera_id)
        return camera.render(render_flag_overrides=self._flags)

    def physics_state(self) -> np.ndarray:
        return self._env.physics.get_state()  # a fresh array every call

    def scene_state(self) -> np.ndarray:
        return scene_state(self._env.physics.model.ptr)

    def render_state(self, state: np.ndarray, scene: np.ndarray, size: int) -> np.ndarray:
        physics = self._env.physics
        set_scene(physics.model.ptr, scene)
        with physics.reset_context():  # sets the state, then mj_forward so positions of bodies follow
            physics.set_state(state)
        return self.render(size)

    def get_rng_state(self) -> Any:
        return self._env.task.random.get_state()

    def set_rng_state(self, state: Any) -> None:
        self._env.task.random.set_state(state)

    def close(self) -> None:
        self._env.close()
