"""`make_env(task_name, seed, ...)`: a pixel environment for any DMC suite task or Meta-World v3 task.

Naming: DMC tasks are `<domain>_<task>` as in DrQ-v2 (`walker_walk`, `cheetah_run`, `ball_in_cup_catch`,
`quadruped_walk`). Meta-World tasks are their v3 names, with or without `-v3` and with `_` or `-`
(`window_open`, `window-open`, `window-open-v3` are the same task).

The environments part owns the simulators behind one `PixelEnv` (DMC, Meta-World), EGL rendering and its quality
settings, and `TimeStep`. May import `foundations` only; knows nothing of agents, rewards learned or runs.
"""
from __future__ import annotations

import difflib
import functools

from drq_pref.envs import rendering  # noqa: F401  (sets MUJOCO_GL before mujoco is imported)
from drq_pref.envs.pixel_env import PixelEnv
from drq_pref.envs.rendering import check_gl, check_render_quality
from drq_pref.envs.timestep import TimeStep
from drq_pref.foundations.errors import DrqPrefError, require_int

__all__ = ["action_dim", "make_env", "resolve_task", "task_names", "PixelEnv", "TimeStep"]


def task_names() -> list[str]:
    from drq_pref.envs.dmc import dmc_task_names
    from drq_pref.envs.metaworld import metaworld_task_names

    return sorted(dmc_task_names()) + [n.removesuffix("-v3").replace("-", "_") for n in metaworld_task_names()]


def resolve_task(task_name: str) -> tuple[str, str]:
    """('dmc', 'walker_walk') or ('metaworld', 'window-open-v3'); an unknown name lists the valid ones."""
    check_gl()  # importing the suites starts their GL backends: a broken one must fail here, in one line
    from drq_pref.envs.dmc import dmc_task_names

    if task_name in dmc_task_names():
        return "dmc", task_name
    from drq_pref.envs.metaworld import metaworld_task_names  # only now: Meta-World takes a while to import

    mw = task_name.replace("_", "-")
    mw = mw if mw.endswith("-v3") else f"{mw}-v3"
    if mw in metaworld_task_names():
        return "metaworld", mw
    names = task_names()
    close = difflib.get_close_matches(str(task_name), names, n=3)
    hint = f" (did you mean {', '.join(close)}?)" if close else ""
    raise DrqPrefError(f"unknown task {task_name!r}{hint}; valid tasks: {', '.join(names)}")


@functools.cache
def action_dim(task_name: str) -> int:
    """|A| of a task without rendering anything: CER's default step size δ = 30/|A| needs it in the config."""
    suite, name = resolve_task(task_name)
    if suite == "dmc":
        from dm_control import suite as dmc_suite

        from drq_pref.envs.dmc import dmc_task_names

        return int(dmc_suite.load(*dmc_task_names()[name]).action_spec().shape[0])
    from metaworld.env_dict import ALL_V3_ENVIRONMENTS

    env = ALL_V3_ENVIRONMENTS[name]()
    try:
        return int(env.action_space.shape[0])
    finally:
        env.close()


def make_env(
    task_name: str,
    seed: int,
    action_repeat: int = 2,
    frame_stack: int = 3,
    image_size: int = 84,
    render_quality: str = "paper",
) -> PixelEnv:
    """A pixel environment: observations are uint8 (3 * frame_stack, image_size, image_size)."""
    for name, value in (("action_repeat", action_repeat), ("frame_stack", frame_stack), ("image_size", image_size)):
        require_int(name, value)
    check_render_quality(render_quality)
    suite, name = resolve_task(task_name)
    if suite == "dmc":
        from drq_pref.envs.dmc import DMCSource, dmc_task_names

        domain, task = dmc_task_names()[name]
        source = DMCSource(domain, task, seed, image_size, render_quality)
    else:
        from drq_pref.envs.metaworld import MetaWorldSource

        source = MetaWorldSource(name.removesuffix("-v3") + "-v3", seed, image_size, render_quality)
    return PixelEnv(source, task_name, action_repeat, frame_stack, image_size)
