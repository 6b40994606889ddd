"""`make_env(task_name, seed, ...)`: a pixel environment for a DMC or Meta-World task, any Gymnasium env, or an
environment a user's own factory builds.

Naming: DMC tasks are `<domain>_<task>` as in DrQ-v2 (`walker_walk`, `cheetah_run`, `ball_in_cup_catch`,
`quadruped_walk`). Meta-World tasks are their v3 names, with or without `-v3` and with `_` or `-`
(`window_open`, `window-open`, `window-open-v3` are the same task). `gym:<ID>` is a registered Gymnasium env,
`gymnasium.make(ID, render_mode="rgb_array", **env_kwargs)` (`gym:InvertedPendulum-v5`; env_kwargs may set
`max_episode_steps`). `<module.path>:<callable>` (a colon, no `gym:`) imports the module from sys.path
(PYTHONPATH) and calls the callable with `**env_kwargs`; it returns a `gymnasium.Env` (render_mode="rgb_array")
or a dm_control environment (a `dm_env.Environment` with `.physics`, e.g. `suite.load(...)` or a domain of one's
own). Custom envs need a continuous action space with finite bounds (the agent's [-1, 1] is rescaled to them)
and a time limit (a TimeLimit wrapper, a registered max_episode_steps, or dm_control's time_limit).

Seeds: a factory whose signature has a `seed` parameter that env_kwargs does not set is called with
`seed=<seed>` (`action_dim`, which builds the env once to read |A|, passes seed=0). Every Gymnasium env, from
`gym:` or a factory, is reset once with `reset(seed=seed)` (its action space seeded too) and later resets draw
from its own generator; a dm_control env from a factory without a seed parameter is seeded through
`env.task.random`, so a factory returning `suite.load(d, t)` runs as the suite task `d_t` with the same seed.

Reward bound (`max_reward`, the largest reward of one simulator step, the scale of R̂): 1 for DMC, 10 for
Meta-World, 1 for custom envs, which do not say; `reward_bound=<number>` overrides it for any task.

Short episodes: a custom env may end an episode before its time limit. A terminated episode's last step has
discount 0; a truncated one (the time limit) keeps discount 1. `episode_length` (the time limit over the action
repeat, rounded up) is then an upper bound, not every episode's length; a short time limit makes it small too
(`max_episode_steps=5` with action_repeat 2 is 3 agent steps), and a terminating step inside an action repeat
ends that agent step early. Whatever cuts fixed-length segments from episodes must allow for shorter ones.

Only MuJoCo-based envs (DMC, Meta-World, gymnasium's MuJoCo envs, dm_control factories) store simulator states:
they re-render clips at any size and resume exactly (`env.rerenders`, `env.exact_resume`); any other env's
steps carry no physics state (`TimeStep.physics` is None) and its clips come from the stored frames.

The environments part owns the simulators behind one `PixelEnv` (DMC, Meta-World, Gymnasium, factories), EGL
rendering and its quality settings, and `TimeStep`. May import `foundations` only; knows nothing of agents,
rewards learned or runs.
"""
from __future__ import annotations

import difflib
import functools
import math
from collections.abc import Mapping
from typing import Any

from drq_pref.envs import rendering  # noqa: F401  (sets MUJOCO_GL before mujoco is imported)
from drq_pref.envs.factory import plain_kwargs
from drq_pref.envs.pixel_env import PixelEnv
from drq_pref.envs.rendering import check_gl, check_render_quality
from drq_pref.envs.timestep import TimeStep
from drq_pref.foundations.errors import DrqPrefError, is_number, require_int

__all__ = ["action_dim", "make_env", "resolve_task", "task_names", "PixelEnv", "TimeStep"]


def task_names() -> list[str]:
    from drq_pref.envs.dmc import dmc_task_names
    from drq_pref.envs.metaworld import metaworld_task_names

    return sorted(dmc_task_names()) + [n.removesuffix("-v3").replace("-", "_") for n in metaworld_task_names()]


def resolve_task(task_name: str) -> tuple[str, str]:
    """('dmc', 'walker_walk'), ('metaworld', 'window-open-v3'), ('gym', 'InvertedPendulum-v5') or
    ('factory', 'my_envs:make_env'); an unknown name lists the valid ones."""
    check_gl()  # importing the suites starts their GL backends: a broken one must fail here, in one line
    from drq_pref.envs.factory import check_gym_id, parse_custom

    custom = parse_custom(str(task_name))
    if custom is not None:
        if custom[0] == "gym":
            check_gym_id(custom[1])
        return custom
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
    raise DrqPrefError(f"unknown task {task_name!r}{hint}; valid tasks: {', '.join(names)}; or gym:<ID> for a "
                       f"Gymnasium env, <module.path>:<callable> for an env your own code builds")


class _Kwargs:
    """env_kwargs as a cache key: equal when their contents are, whatever mapping type they came in."""

    def __init__(self, kwargs: dict[str, Any]):
        self.kwargs = kwargs
        self._key = _frozen(kwargs)

    def __hash__(self) -> int:
        return hash(self._key)

    def __eq__(self, other: object) -> bool:
        return isinstance(other, _Kwargs) and self._key == other._key


def _frozen(value: Any) -> Any:
    if isinstance(value, dict):
        return ("dict", tuple(sorted((key, _frozen(item)) for key, item in value.items())))
    if isinstance(value, list):
        return ("list", tuple(_frozen(item) for item in value))
    return (type(value).__name__, value)


def action_dim(task_name: str, env_kwargs: Mapping[str, Any] | None = None) -> int:
    """|A| of a task without rendering anything: CER's default step size δ = 30/|A| needs it in the config.
    A custom task is built once (seed 0) to read it; each (task, env_kwargs) is worked out once a process."""
    kwargs = plain_kwargs(env_kwargs)
    try:
        key = _Kwargs(kwargs)
        hash(key)
    except TypeError:  # a value that cannot be hashed: worked out every time
        return _action_dim(task_name, kwargs)
    return _cached_action_dim(task_name, key)


@functools.cache
def _cached_action_dim(task_name: str, key: _Kwargs) -> int:
    return _action_dim(task_name, key.kwargs)


action_dim.cache_info = _cached_action_dim.cache_info  # type: ignore[attr-defined]  (as when it was cached itself)
action_dim.cache_clear = _cached_action_dim.cache_clear  # type: ignore[attr-defined]


def _action_dim(task_name: str, env_kwargs: dict[str, Any]) -> int:
    suite, name = resolve_task(task_name)
    if suite == "dmc":
        from dm_control import suite as dmc_suite

        from drq_pref.envs.dmc import dmc_task_names

        return int(dmc_suite.load(*dmc_task_names()[name]).action_spec().shape[0])
    if suite in ("gym", "factory"):
        from drq_pref.envs.factory import custom_action_dim

        return custom_action_dim(suite, name, env_kwargs)
    from metaworld.env_dict import ALL_V3_ENVIRONMENTS

    env = ALL_V3_ENVIRONMENTS[name]()
    try:
        return int(env.action_space.shape[0])
    finally:
        env.close()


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

    `env_kwargs` go to a custom task's env (DMC and Meta-World ignore them); `reward_bound` overrides the
    task's largest reward of one step (None: the task's own, 1.0 where a custom env does not say)."""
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
