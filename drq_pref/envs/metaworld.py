"""Meta-World v3 as a frame source, seen from the paper's camera (`corner4` in metaworld 3.1.1)."""
from __future__ import annotations

import atexit
import weakref
from typing import Any

import numpy as np

from drq_pref.envs.rendering import FAST_OFF_FLAGS, prepare_fast, scene_state, set_scene

CAMERA = "corner4"
TOP_CAMERA = "topview"  # the second view of the paper's human study (Appendix D.6)


def metaworld_task_names() -> list[str]:
    from metaworld.env_dict import ALL_V3_ENVIRONMENTS

    return list(ALL_V3_ENVIRONMENTS)


class MetaWorldSource:
    """One Meta-World task with its goal observable and re-drawn every episode, as PEBBLE and SURF use it."""

    rerenders = True  # clips re-render from stored physics states (both views) at any size
    exact_resume = True  # replaying an episode's actions from its start RNG puts the task back bit for bit

    def __init__(self, name: str, seed: int, image_size: int, render_quality: str):
        import mujoco
        from metaworld.env_dict import ALL_V3_ENVIRONMENTS_GOAL_OBSERVABLE

        self._env = ALL_V3_ENVIRONMENTS_GOAL_OBSERVABLE[f"{name}-goal-observable"](seed=seed)
        self._env._freeze_rand_vec = False  # a new object/goal position each episode ...
        self._env.seeded_rand_vec = True  # ... drawn from the env's seeded generator, not numpy's global one
        self.max_steps = int(self._env.max_path_length)  # 500 simulator steps
        self.image_size = image_size
        self._fast = render_quality == "fast"
        if self._fast:
            prepare_fast(self._env.model)
        self._renderers: dict[int, Any] = {}
        self._mujoco = mujoco
        self.action_dim = int(self._env.action_space.shape[0])
        self.max_reward = 10.0  # v2/v3 rewards lie in [0, 10]
        self.has_success = True
        self._t = 0
        # Free GL buffers while the interpreter is still whole; at teardown EGL may already be gone.
        self._finalizer = weakref.finalize(self, MetaWorldSource._free, self._renderers)
        atexit.register(self._finalizer)

    @staticmethod
    def _free(renderers: dict[int, Any]) -> None:
        for renderer in renderers.values():
            try:
                renderer.close()
            except Exception:
                pass
        renderers.clear()

    def _renderer(self, size: int) -> Any:
        if size not in self._renderers:
            renderer = self._mujoco.Renderer(self._env.model, size, size)
            if self._fast:
                for flag in FAST_OFF_FLAGS:
                    renderer.scene.flags[getattr(self._mujoco.mjtRndFlag, f"mjRND_{flag.upper()}")] = 0
            self._renderers[size] = renderer
        return self._renderers[size]

    def reset(self) -> None:
        self._env.reset()
        self._t = 0

    def step(self, action: np.ndarray) -> tuple[float, float, bool, float | None]:
        _, reward, _, _, info = self._env.step(np.clip(action, -1.0, 1.0))
        self._t += 1
        # Time limit only: the episode is truncated, not terminated, so the discount stays 1.
        return float(reward), 1.0, self._t >= self.max_steps, float(info["success"])

    def render(self, size: int | None = None, camera: str = CAMERA) -> np.ndarray:
        renderer = self._renderer(size or self.image_size)
        renderer.update_scene(self._env.data, camera=camera)
        return renderer.render()

    def physics_state(self) -> np.ndarray:
        data = self._env.data
        return np.concatenate([data.qpos, data.qvel, data.mocap_pos.ravel(), data.mocap_quat.ravel()])

    def scene_state(self) -> np.ndarray:
        return scene_state(self._env.model)

    def render_state(self, state: np.ndarray, scene: np.ndarray, size: int) -> np.ndarray:
        data, model = self._env.data, self._env.model
        set_scene(model, scene)
        sizes = np.cumsum([model.nq, model.nv, data.mocap_pos.size])
        qpos, qvel, mocap_pos, mocap_quat = np.split(np.asarray(state, np.float64), sizes)
        data.qpos[:], data.qvel[:] = qpos, qvel
        data.mocap_pos[:], data.mocap_quat[:] = mocap_pos.reshape(-1, 3), mocap_quat.reshape(-1, 4)
        self._mujoco.mj_forward(model, data)
        # Meta-World's corner cameras were set up for mujoco-py's bottom-up rows: upright for people needs a
        # flip (the agent's frames are left as they are: it does not care, and earlier runs saw them so)
        return np.concatenate([np.flipud(self.render(size, CAMERA)), self.render(size, TOP_CAMERA)], axis=0)

    def get_rng_state(self) -> Any:
        return self._env.np_random.bit_generator.state

    def set_rng_state(self, state: Any) -> None:
        self._env.np_random.bit_generator.state = state

    def close(self) -> None:
        self._finalizer()
        self._env.close()
