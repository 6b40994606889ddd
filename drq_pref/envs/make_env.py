"""`make_env`: the pixel environment of a task, from whichever suite or factory its name points at (the package's
docstring says how names, seeds, reward bounds and short episodes behave)."""
from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

from drq_pref.envs.factory import plain_kwargs
from drq_pref.envs.pixel_env import PixelEnv
from drq_pref.envs.rendering import check_render_quality
from drq_pref.envs.tasks import resolve_task
from drq_pref.foundations.errors import DrqPrefError, is_number, require_int


def check_reward_bound(reward_bound: object) -> float | None:
    if reward_bound is None:
        return None
    if not is_number(reward_bound) or not math.isfinite(reward_bound) or reward_bound <= 0:
        raise DrqPrefError(f"reward_bound must be a positive number (the largest reward of one simulator step) "
                           f"or null for the task's own, got {reward_bound!r}")
    return float(reward_bound)


def make_env(
    task_name: str,
    seed: int,
    action_repeat: int = 2,
    frame_stack: int = 3,
    image_size: int = 84,
    render_quality: str = "paper",
    env_kwargs: Mapping[str, Any] | None = None,
    reward_bound: float | None = None,
) -> PixelEnv:
    """A pixel environment: observations are uint8 (3 * frame_stack, image_size, image_size).

    ``task_name``: a DMC or Meta-World v3 name, gym:ID or module.path:factory; ``seed`` seeds the simulator (and
    a factory with a ``seed`` parameter); ``action_repeat``, ``frame_stack`` and ``image_size`` as the settings
    of those names; ``render_quality``: paper or fast. ``env_kwargs`` go to a custom task's env (DMC and
    Meta-World ignore them); ``reward_bound`` overrides the task's largest reward of one step (None: the task's
    own, 1.0 where a custom env does not say). Returns a ``PixelEnv`` (dm_env-style ``reset()`` and
    ``step(action)``, each returning a ``TimeStep``). Raises DrqPrefError for an unknown task, a bad value, or a
    custom env without bounded actions or a time limit."""
    for name, value in (("action_repeat", action_repeat), ("frame_stack", frame_stack), ("image_size", image_size)):
        require_int(name, value)
    check_render_quality(render_quality)
    bound = check_reward_bound(reward_bound)
    kwargs = plain_kwargs(env_kwargs)
    suite, name = resolve_task(task_name)
    if suite == "dmc":
        from drq_pref.envs.dmc import DMCSource, dmc_task_names

        domain, task = dmc_task_names()[name]
        source = DMCSource(domain, task, seed, image_size, render_quality)
    elif suite == "metaworld":
        from drq_pref.envs.metaworld import MetaWorldSource

        source = MetaWorldSource(name.removesuffix("-v3") + "-v3", seed, image_size, render_quality)
    else:
        from drq_pref.envs.factory import make_custom_source

        source = make_custom_source(suite, name, seed, image_size, render_quality, kwargs, bound)
    if bound is not None:
        source.max_reward = bound
    return PixelEnv(source, task_name, action_repeat, frame_stack, image_size)
