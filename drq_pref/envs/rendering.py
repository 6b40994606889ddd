"""Off-screen rendering: EGL by default, and the two visual qualities.

`MUJOCO_GL` must be set before mujoco or dm_control is first imported, so `drq_pref` imports this module
first. `MUJOCO_EGL_DEVICE_ID` is read by mujoco's own EGL backend; we only check it is a number.
"""
from __future__ import annotations

import ctypes.util
import os

import numpy as np

from drq_pref.errors import DrqPrefError



def egl_device_of_job(env: dict[str, str]) -> str | None:
    """The EGL device of the GPU a cluster job was given. EGL lists every GPU of the node whatever
    CUDA_VISIBLE_DEVICES says, so without this every job of a node would render on GPU 0. SLURM_JOB_GPUS holds
    physical indices (EGL's order); CUDA_VISIBLE_DEVICES is the fallback. An explicit MUJOCO_EGL_DEVICE_ID wins."""
    if "MUJOCO_EGL_DEVICE_ID" in env:
        return None
    for key in ("SLURM_STEP_GPUS", "SLURM_JOB_GPUS", "CUDA_VISIBLE_DEVICES"):
        first = env.get(key, "").split(",")[0].strip()
        if first.isdigit():
            return first
    return None


os.environ.setdefault("MUJOCO_GL", "egl")
if os.environ["MUJOCO_GL"] == "egl":
    os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
    _device = egl_device_of_job(dict(os.environ))
    if _device is not None:
        os.environ["MUJOCO_EGL_DEVICE_ID"] = _device

RENDER_QUALITIES = ("paper", "fast")
GL_BACKENDS = ("egl", "osmesa", "glfw")
# mjtRndFlag names that `fast` turns off; MSAA goes through model.vis.quality.offsamples.
FAST_OFF_FLAGS = ("shadow", "reflection")

_checked = False

try:  # dm_control announces its GL backend through absl at INFO level; keep stderr for real problems
    from absl import logging as _absl_logging

    _absl_logging.set_verbosity(_absl_logging.WARNING)
except ImportError:
    pass


def check_render_quality(quality: str) -> str:
    if quality not in RENDER_QUALITIES:
        raise DrqPrefError(f"unknown render_quality {quality!r}: choose one of {', '.join(RENDER_QUALITIES)}")
    return quality


def check_gl() -> None:
    """Start one tiny GL context so a broken EGL fails here, in one line, not deep inside a render call."""
    global _checked
    if _checked:
        return
    backend = os.environ.get("MUJOCO_GL", "egl")
    if backend not in GL_BACKENDS:
        raise DrqPrefError(f"MUJOCO_GL={backend!r} is not a renderer: use egl (headless, default), osmesa or glfw")
    device = os.environ.get("MUJOCO_EGL_DEVICE_ID")
    if device is not None and not device.isdigit():
        raise DrqPrefError(f"MUJOCO_EGL_DEVICE_ID must be a GPU index (0, 1, ...), got {device!r}")
    if backend == "egl":
        for lib, pkg in (("EGL", "libegl1"), ("OpenGL", "libopengl0")):
            if ctypes.util.find_library(lib) is None:
                raise DrqPrefError(
                    f"EGL rendering needs lib{lib}.so, which is not installed: install {pkg} "
                    f"(Debian/Ubuntu: apt-get install libegl1 libopengl0 libgl1-mesa-dri), "
                    f"or set MUJOCO_GL=osmesa"
                )
    try:
        import mujoco
        from dm_control import _render  # noqa: F401  (dm_control picks its backend at import)

        ctx = mujoco.GLContext(8, 8)
        ctx.make_current()
        ctx.free()
    except Exception as exc:  # any GL failure becomes one readable line
        hint = {
            "egl": "with a GPU, install the NVIDIA driver's EGL (libnvidia-egl) or pick another GPU with "
            "MUJOCO_EGL_DEVICE_ID; without one, install Mesa (apt-get install libegl1 libgl1-mesa-dri)",
            "osmesa": "install OSMesa (apt-get install libosmesa6) or use MUJOCO_GL=egl",
            "glfw": "glfw needs a display (set DISPLAY or run under xvfb-run); headless machines use MUJOCO_GL=egl",
        }[backend]
        raise DrqPrefError(
            f"could not start {backend} rendering ({type(exc).__name__}: {str(exc) or 'no message'}); {hint}"
        ) from None
    _checked = True


# Model fields a task may change when it starts an episode (Meta-World moves the window body and the goal
# site, DMC's reacher moves and resizes its target): with the per-step physics state they pin down a frame.
SCENE_FIELDS = ("body_pos", "body_quat", "geom_pos", "geom_quat", "geom_size", "geom_rgba", "site_pos",
                "site_quat", "site_size", "site_rgba")


def scene_state(model) -> np.ndarray:
    """The episode's scene, flat: what `set_scene` needs to re-render its steps in another env."""
    return np.concatenate([np.asarray(getattr(model, name), np.float64).ravel() for name in SCENE_FIELDS])


def set_scene(model, scene: np.ndarray) -> None:
    offset = 0
    for name in SCENE_FIELDS:
        field = getattr(model, name)
        field[...] = np.asarray(scene[offset:offset + field.size]).reshape(field.shape)
        offset += field.size
    if offset != len(scene):
        raise ValueError(f"a scene of {len(scene)} numbers does not fit this model ({offset})")
