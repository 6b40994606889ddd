"""How a Gymnasium env's frames are drawn: from its MuJoCo state where it has one, else by its own render().

MuJoCo frames are drawn from a scratch `MjData` that is given the live state (mj_setState + mj_forward) before
each render, by gymnasium's own off-screen viewer, one per size, set up from the env's renderer (camera id,
default camera config, max_geom, visual options). Two things differ from `env.render()`, both so that a stored
state re-renders to the very frame seen live, in any env of the task: kinematics are up to date (gymnasium
renders after mj_step, whose positions lag the state by one substep), and a free camera looks at the median
geom position of the model's rest pose (gymnasium takes it from whatever state its first render saw).
The live simulation is never touched by drawing.
"""
from __future__ import annotations

import atexit
import weakref
from typing import Any

import numpy as np

from drq_pref.envs.rendering import FAST_OFF_FLAGS, prepare_fast, scene_state, set_scene
from drq_pref.foundations.errors import DrqPrefError


def is_mujoco(unwrapped: Any) -> bool:
    """An env whose simulator is MuJoCo, with its model and data in reach (gymnasium's MujocoEnv does)."""
    import mujoco

    return (isinstance(getattr(unwrapped, "model", None), mujoco.MjModel)
            and isinstance(getattr(unwrapped, "data", None), mujoco.MjData))


class MujocoFrames:
    """Frames, states and scenes of a MuJoCo-based env."""

    def __init__(self, unwrapped: Any, image_size: int, render_quality: str):
        import mujoco

        self._mujoco = mujoco
        self._model, self._live = unwrapped.model, unwrapped.data
        self._data = mujoco.MjData(self._model)  # the rest pose until the first draw
        mujoco.mj_forward(self._model, self._data)
        self._spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
        self.image_size = image_size
        renderer = getattr(unwrapped, "mujoco_renderer", None)
        camera_id = getattr(renderer, "camera_id", None)
        self._camera_id = -1 if camera_id is None else int(camera_id)
        self._camera_config = dict(getattr(renderer, "default_cam_config", None) or {})
        self._max_geom = int(getattr(renderer, "max_geom", 1000))
        self._visual_options = dict(getattr(renderer, "_vopt", None) or {})
        self._lookat = np.median(self._data.geom_xpos, axis=0) if self._model.ngeom else np.zeros(3)
        self._fast = render_quality == "fast"
        if self._fast:  # before the first viewer: its GL buffers are built from the model
            prepare_fast(self._model)
        self._viewers: dict[int, Any] = {}
        self._finalizer = weakref.finalize(self, MujocoFrames._free, self._viewers)

    @staticmethod
    def _free(viewers: dict[int, Any]) -> None:
        for viewer in viewers.values():
            try:
                viewer.make_context_current()
                viewer.con.free()
                viewer.free()
            except Exception:
                pass
        viewers.clear()

    def _viewer(self, size: int) -> Any:
        viewer = self._viewers.get(size)
        if viewer is None:
            from gymnasium.envs.mujoco.mujoco_rendering import OffScreenViewer

            sizes = self._model.vis.global_
            sizes.offwidth, sizes.offheight = max(sizes.offwidth, size), max(sizes.offheight, size)
            viewer = OffScreenViewer(self._model, self._data, size, size, self._max_geom, self._visual_options)
            viewer.cam.lookat[:] = self._lookat
            viewer.cam.distance = self._model.stat.extent
            for key, value in self._camera_config.items():  # as gymnasium's MujocoRenderer applies it
                if isinstance(value, np.ndarray):
                    getattr(viewer.cam, key)[:] = value
                else:
                    setattr(viewer.cam, key, value)
            if self._fast:
                for flag in FAST_OFF_FLAGS:
                    viewer.scn.flags[getattr(self._mujoco.mjtRndFlag, f"mjRND_{flag.upper()}")] = 0
            if not self._viewers:
                # Free GL buffers while the interpreter is still whole: registered after the first GL context,
                # so it runs before mujoco's own exit hook terminates the EGL display.
                atexit.register(self._finalizer)
            self._viewers[size] = viewer
        viewer.make_context_current()  # one GL context per size: the one drawing must be current
        return viewer

    def _draw(self, state: np.ndarray, size: int) -> np.ndarray:
        mujoco = self._mujoco
        mujoco.mj_setState(self._model, self._data, state, self._spec)
        mujoco.mj_forward(self._model, self._data)
        return np.ascontiguousarray(self._viewer(size).render("rgb_array", camera_id=self._camera_id))

    def render(self, size: int | None = None) -> np.ndarray:
        return self._draw(self.physics_state(), size or self.image_size)

    def physics_state(self) -> np.ndarray:
        state = np.empty(self._mujoco.mj_stateSize(self._model, self._spec), np.float64)
        self._mujoco.mj_getState(self._model, self._live, state, self._spec)
        return state

    def scene_state(self) -> np.ndarray:
        return scene_state(self._model)

    def render_state(self, state: np.ndarray, scene: np.ndarray, size: int) -> np.ndarray:
        state = np.ascontiguousarray(state, np.float64)
        expected = self._mujoco.mj_stateSize(self._model, self._spec)
        if state.shape != (expected,):
            raise DrqPrefError(f"a stored state of {state.size} numbers does not fit this model ({expected})")
        set_scene(self._model, scene)
        return self._draw(state, size)

    def close(self) -> None:
        self._finalizer()


class RgbFrames:
    """Frames of any other env: its `render()` (rgb_array), resized with area averaging."""

    def __init__(self, env: Any, task: str, image_size: int):
        self._env, self.task, self.image_size = env, task, image_size

    def render(self, size: int | None = None) -> np.ndarray:
        import cv2

        size = size or self.image_size
        frame = self._env.render()
        if frame is None:
            raise DrqPrefError(f"task {self.task!r}: its env's render() returned None: create it with "
                               f"render_mode='rgb_array' so that render() returns an (H, W, 3) picture")
        frame = np.asarray(frame)
        if frame.ndim != 3 or frame.shape[2] not in (3, 4):
            raise DrqPrefError(f"task {self.task!r}: its env's render() returned an array of shape {frame.shape}, "
                               f"not an (H, W, 3) picture")
        frame = np.ascontiguousarray(frame[:, :, :3], np.uint8)
        if frame.shape[:2] != (size, size):
            frame = cv2.resize(frame, (size, size), interpolation=cv2.INTER_AREA)
        return frame

    def physics_state(self) -> None:
        return None

    def scene_state(self) -> None:
        return None

    def close(self) -> None:
        pass
