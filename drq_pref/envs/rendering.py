"""Off-screen rendering: EGL by default, and the two visual qualities.

`MUJOCO_GL` must be set before mujoco or dm_control is first imported, so `drq_pref` imports this module
first. dm_control opens its EGL display once, on the device `MUJOCO_EGL_DEVICE_ID` names in EGL's order; unless
the user set it, `check_gl` sets it to the EGL device that is CUDA device 0, the GPU `device=auto` trains on.
"""
from __future__ import annotations

import ctypes.util
import logging
import os

import numpy as np

from drq_pref.foundations.errors import DrqPrefError

# PyOpenGL says at INFO that its optional accelerator is missing; under Hydra's logging that line opened every
# run. What it says is no concern of the user's: only its warnings get through.
logging.getLogger("OpenGL").setLevel(logging.WARNING)
os.environ.setdefault("MUJOCO_GL", "egl")
if os.environ["MUJOCO_GL"] == "egl":
    os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

EGL_CUDA_DEVICE_NV = 0x323A  # EGL_NV_device_cuda: the CUDA device an EGL device is
EGL_EXTENSIONS = 0x3055
SOFTWARE_RENDERERS = ("llvmpipe", "softpipe", "swrast", "software")


def egl_devices() -> list[dict[str, object]]:
    """EGL's devices in EGL's order (the order MUJOCO_EGL_DEVICE_ID counts in), each with its extensions and,
    where the driver says, the CUDA device it is. EGL lists every GPU of the machine, in an order of its own:
    not CUDA's, and blind to CUDA_VISIBLE_DEVICES."""
    import ctypes

    path = ctypes.util.find_library("EGL")
    if path is None:
        return []
    egl = ctypes.CDLL(path)
    egl.eglGetProcAddress.restype = ctypes.c_void_p
    egl.eglGetProcAddress.argtypes = [ctypes.c_char_p]

    def proc(name: str, restype, *argtypes):
        address = egl.eglGetProcAddress(name.encode())
        return ctypes.CFUNCTYPE(restype, *argtypes)(address) if address else None

    query_devices = proc("eglQueryDevicesEXT", ctypes.c_uint, ctypes.c_int, ctypes.POINTER(ctypes.c_void_p),
                         ctypes.POINTER(ctypes.c_int))
    query_string = proc("eglQueryDeviceStringEXT", ctypes.c_char_p, ctypes.c_void_p, ctypes.c_int)
    query_attrib = proc("eglQueryDeviceAttribEXT", ctypes.c_uint, ctypes.c_void_p, ctypes.c_int,
                        ctypes.POINTER(ctypes.c_ssize_t))
    if query_devices is None:
        return []
    handles, count = (ctypes.c_void_p * 16)(), ctypes.c_int()
    if not query_devices(16, handles, ctypes.byref(count)):
        return []
    devices = []
    for index in range(count.value):
        extensions = (query_string(handles[index], EGL_EXTENSIONS) or b"").decode() if query_string else ""
        cuda, value = None, ctypes.c_ssize_t()
        if "EGL_NV_device_cuda" in extensions and query_attrib is not None:
            if query_attrib(handles[index], EGL_CUDA_DEVICE_NV, ctypes.byref(value)):
                cuda = int(value.value)
        devices.append({"egl_index": index, "extensions": extensions.split(), "cuda_device": cuda})
    return devices


def egl_index_of_cuda_device(cuda_device: int, devices: list[dict[str, object]]) -> int | None:
    """The EGL device that is CUDA device `cuda_device` (in this process's numbering); None where no device
    says (no NVIDIA EGL: then dm_control takes the first device that initialises)."""
    return next((int(d["egl_index"]) for d in devices if d["cuda_device"] == cuda_device), None)


def is_software_renderer(renderer: str) -> bool:
    return any(name in renderer.lower() for name in SOFTWARE_RENDERERS)


RENDER_QUALITIES = ("paper", "fast")
GL_BACKENDS = ("egl", "osmesa", "glfw")
# mjtRndFlag names that `fast` turns off; MSAA goes through model.vis.quality.offsamples.
FAST_OFF_FLAGS = ("shadow", "reflection")
# `fast` draws spheres, capsules and cylinders with 12 slices and 6 stacks (MuJoCo's default: 28 and 16) and
# meshes of over FAST_MESH_MIN_FACES faces with about FAST_MESH_KEEP of them: at 84x84 a limb is a few pixels
# wide, and a software rasteriser's cost is the triangles (docs/results/README.md, "Speed targets").
FAST_SLICES, FAST_STACKS = 12, 6
FAST_MESH_KEEP, FAST_MESH_MIN_FACES = 0.1, 500

_checked = False
_gl_strings: dict[str, str] = {}

try:  # dm_control announces its GL backend through absl at INFO level; keep stderr for real problems
    from absl import logging as _absl_logging

    _absl_logging.set_verbosity(_absl_logging.WARNING)
except ImportError:
    pass


def check_render_quality(quality: str) -> str:
    if quality not in RENDER_QUALITIES:
        raise DrqPrefError(f"unknown render_quality {quality!r}: choose one of {', '.join(RENDER_QUALITIES)}")
    return quality


# what to do when a backend cannot start, by backend
GL_HINTS = {
    "egl": "with a GPU, install the NVIDIA driver's EGL (libnvidia-egl) or pick another GPU with "
    "MUJOCO_EGL_DEVICE_ID; without one, install Mesa (apt-get install libegl1 libgl1-mesa-dri)",
    "osmesa": "install OSMesa (apt-get install libosmesa6) or use MUJOCO_GL=egl",
    "glfw": "glfw needs a display (set DISPLAY or run under xvfb-run); headless machines use MUJOCO_GL=egl",
}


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
        # the libraries first: egl_devices() loads libEGL, and one that is missing or cannot be loaded (a
        # broken file, the wrong architecture) must be one line, not an OSError traceback
        for lib, pkg in (("EGL", "libegl1"), ("OpenGL", "libopengl0")):
            if ctypes.util.find_library(lib) is None:
                raise DrqPrefError(
                    f"EGL rendering needs lib{lib}.so, which is not installed: install {pkg} "
                    f"(Debian/Ubuntu: apt-get install libegl1 libopengl0 libgl1-mesa-dri), "
                    f"or set MUJOCO_GL=osmesa"
                )
        if device is None:  # render on the GPU that device=auto (cuda:0) trains on
            try:  # a libEGL that will not load, or lacks a function (eglGetProcAddress: AttributeError)
                index = egl_index_of_cuda_device(0, egl_devices())
            except Exception as exc:
                raise DrqPrefError(f"could not start egl rendering ({type(exc).__name__}: {exc}); "
                                   f"{GL_HINTS['egl']}") from None
            if index is not None:
                os.environ["MUJOCO_EGL_DEVICE_ID"] = str(index)
    try:
        import mujoco
        from dm_control import _render  # noqa: F401  (dm_control picks its backend at import)

        ctx = mujoco.GLContext(8, 8)
        ctx.make_current()
        _gl_strings.update(_read_gl_strings(), egl_device=os.environ.get("MUJOCO_EGL_DEVICE_ID", "first"))
        ctx.free()
    except Exception as exc:  # any GL failure becomes one readable line
        raise DrqPrefError(
            f"could not start {backend} rendering ({type(exc).__name__}: {str(exc) or 'no message'}); "
            f"{GL_HINTS[backend]}"
        ) from None
    _checked = True


def _read_gl_strings() -> dict[str, str]:
    """GL_VENDOR and GL_RENDERER of the current context: which GPU (or software rasteriser) draws."""
    try:
        from OpenGL import GL

        return {name: (GL.glGetString(getattr(GL, f"GL_{name.upper()}")) or b"").decode(errors="replace")
                for name in ("vendor", "renderer", "version")}
    except Exception as exc:  # an unreadable string must not stop a run that renders
        return {"error": f"{type(exc).__name__}: {exc}"}


def check_renderer_fits(device, allow_software: bool) -> None:
    """A run that trains on a GPU but renders in software is bound by its renderer: refused unless asked for.
    One that trains on another GPU than the one it renders on is told how to put both on one."""
    if device.type != "cuda":
        return
    renderer = _gl_strings.get("renderer", "")
    if is_software_renderer(renderer) and not allow_software:
        raise DrqPrefError(
            f"training on {device} but rendering in software ({renderer}): the NVIDIA driver's EGL is missing "
            f"(install libnvidia-egl; in a container add 'graphics' to NVIDIA_DRIVER_CAPABILITIES); "
            f"allow_software_rendering=true runs anyway")
    if (device.index or 0) != 0 and _gl_strings.get("egl_device") not in (None, "first"):
        from drq_pref.foundations.machine import warn_once

        warn_once(f"frames render on CUDA device 0 while training runs on {device}; CUDA_VISIBLE_DEVICES="
                  f"<that GPU> with device=cuda puts both on one GPU")


def gl_strings() -> dict[str, str]:
    """What the renderer said about itself when `check_gl` started it (empty before)."""
    return dict(_gl_strings)


def prepare_fast(model) -> None:
    """What `render_quality=fast` changes in a model; before its first render, since GL buffers are built
    from the model then. Only what is drawn changes: the simulation reads none of these fields."""
    model.vis.quality.offsamples = 0
    model.vis.quality.numslices, model.vis.quality.numstacks = FAST_SLICES, FAST_STACKS
    thin_meshes(model, FAST_MESH_KEEP, FAST_MESH_MIN_FACES)


def thin_meshes(model, keep: float, min_faces: int) -> None:
    """Draw each large mesh with about `keep` of its faces, by vertex clustering onto its own vertices.

    Only the face lists change (`mesh_face`, `mesh_facenormal`, `mesh_facenum`), never the vertices, which
    collisions read through the convex hull; rays (rangefinders) do read faces, so a model with a rangefinder
    is left whole, as are textured meshes (their texture coordinates are per face corner).
    """
    import mujoco

    if model.nsensor and (model.sensor_type == mujoco.mjtSensor.mjSENS_RANGEFINDER).any():
        return
    for i in range(model.nmesh):
        count, first = int(model.mesh_facenum[i]), int(model.mesh_faceadr[i])
        if count < min_faces or model.mesh_texcoordadr[i] >= 0:
            continue
        vert = model.mesh_vert[model.mesh_vertadr[i]:model.mesh_vertadr[i] + model.mesh_vertnum[i]]
        faces = model.mesh_face[first:first + count]
        normal_of = np.empty(len(vert), np.int32)  # a normal for each vertex: one of the faces' corners
        normal_of[faces.ravel()] = model.mesh_facenormal[first:first + count].ravel()
        kept = _cluster_faces(vert, faces, max(1, int(keep * count)))
        model.mesh_face[first:first + len(kept)] = kept
        model.mesh_facenormal[first:first + len(kept)] = normal_of[kept]
        model.mesh_facenum[i] = len(kept)


def _cluster_faces(vert: np.ndarray, faces: np.ndarray, target: int) -> np.ndarray:
    """The faces left when vertices sharing a grid cell merge into the cell's first one (degenerate and
    repeated faces dropped), on the finest grid (cells per axis, by bisection) leaving at most `target`."""
    low, extent = vert.min(0), np.maximum(np.ptp(vert, 0), 1e-9)

    def clustered(cells: int) -> np.ndarray:
        keys = np.minimum((cells * (vert - low) / extent).astype(np.int64), cells - 1)
        _, first, inverse = np.unique(keys[:, 0] * cells * cells + keys[:, 1] * cells + keys[:, 2],
                                      return_index=True, return_inverse=True)
        merged = first[inverse.ravel()][faces]
        merged = merged[(merged[:, 0] != merged[:, 1]) & (merged[:, 1] != merged[:, 2]) & (merged[:, 0] != merged[:, 2])]
        _, unique = np.unique(np.sort(merged, axis=1), axis=0, return_index=True)
        return merged[np.sort(unique)].astype(faces.dtype)

    lo, hi = 1, 1024
    while lo < hi:
        mid = (lo + hi + 1) // 2
        if len(clustered(mid)) <= target:
            lo = mid
        else:
            hi = mid - 1
    return clustered(lo)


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
