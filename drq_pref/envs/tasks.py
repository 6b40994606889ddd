"""Task names: which suite a name belongs to (DMC, Meta-World v3, `gym:ID`, `module.path:factory`), the valid
names, and |A| of a task without rendering anything, worked out once a process per (task, env_kwargs)."""
from __future__ import annotations

import difflib
import functools
from collections.abc import Mapping
from typing import Any

from drq_pref.envs.factory import plain_kwargs
from drq_pref.envs.rendering import check_gl
from drq_pref.foundations.errors import DrqPrefError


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
