"""Tasks beyond the two suites: `gym:<ID>` (a registered Gymnasium env) and `<module.path>:<callable>` (a user's
factory), built into a frame source; every way they can fail is one DrqPrefError line.

A factory is called with `**env_kwargs`, plus `seed=<seed>` when its signature has a `seed` parameter that
env_kwargs does not give. It returns a `gymnasium.Env` (seeded by `reset(seed=seed)` whatever it took) or a
dm_control environment (a `dm_env.Environment` with `.physics`): one without a seed parameter is seeded through
`env.task.random`, as `suite.load(..., task_kwargs={"random": seed})` would be.
"""
from __future__ import annotations

import difflib
import inspect
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from drq_pref.envs.gymnasium_source import box_bounds
from drq_pref.foundations.errors import DrqPrefError
from drq_pref.foundations.imports import import_module, import_named, one_line

GYM_PREFIX = "gym:"
KINDS = ("gym", "factory")


def parse_custom(task_name: str) -> tuple[str, str] | None:
    """('gym', ID) or ('factory', 'module.path:callable') for the two forms, None for any other name."""
    if task_name.startswith(GYM_PREFIX):
        env_id = task_name[len(GYM_PREFIX):]
        if not env_id:
            raise DrqPrefError(f"task {task_name!r} names no Gymnasium env: write gym:<ID>, e.g. "
                               f"gym:InvertedPendulum-v5")
        return "gym", env_id
    if ":" not in task_name:
        return None
    module, _, attr = task_name.partition(":")
    if not module or not attr or not all(part.isidentifier() for part in (*module.split("."), *attr.split("."))):
        raise DrqPrefError(f"task {task_name!r} is not <module.path>:<callable> (e.g. my_envs:make_env), nor "
                           f"gym:<ID> for a registered Gymnasium env")
    return "factory", task_name


def check_gym_id(env_id: str) -> None:
    """That gymnasium knows the ID (an unversioned name means its latest version, as gymnasium.make takes it)."""
    import gymnasium
    from gymnasium.envs.registration import find_highest_version, parse_env_id

    task = f"{GYM_PREFIX}{env_id}"
    if ":" in env_id:  # gymnasium's own `module:ID`: the module registers the ID when imported
        import_module(env_id.partition(":")[0], f"task {task!r}")
        env_id = env_id.partition(":")[2]
    try:
        gymnasium.spec(env_id)
        return
    except gymnasium.error.Error as exc:
        ns, name, version = parse_env_id(env_id)
        if version is None and find_highest_version(ns, name) is not None:
            return
        close = difflib.get_close_matches(env_id, list(gymnasium.envs.registry), n=3)
        hint = f" (close: {', '.join(close)})" if close and "Did you mean" not in str(exc) else ""
        raise DrqPrefError(f"unknown Gymnasium env in task {task!r}: {' '.join(str(exc).split())}{hint}") from None
    except Exception as exc:
        raise DrqPrefError(f"task {task!r}: looking up its Gymnasium env raised {one_line(exc)}") from None


def load_factory(name: str) -> Any:
    """The callable `module.path:callable` names (the callable may be dotted: `module:Class.build`)."""
    return import_named(name, f"task {name!r}", "an environment")


def takes_seed(factory: Any) -> bool:
    try:
        return "seed" in inspect.signature(factory).parameters
    except (TypeError, ValueError):  # a builtin or C callable without a signature: no seed passed
        return False


def plain_kwargs(env_kwargs: Any) -> dict[str, Any]:
    """env_kwargs as plain dicts and lists (a Hydra DictConfig is a Mapping), checked to be a mapping of names."""
    if env_kwargs is None:
        return {}
    if not isinstance(env_kwargs, Mapping) or not all(isinstance(key, str) for key in env_kwargs):
        raise DrqPrefError(f"env_kwargs must be a mapping of argument names to values, got {env_kwargs!r}")
    return _plain(env_kwargs)


def _plain(value: Any) -> Any:
    if isinstance(value, Mapping):
        return {key: _plain(item) for key, item in value.items()}
    if isinstance(value, Sequence) and not isinstance(value, (str, bytes)):
        return [_plain(item) for item in value]
    return value


def build_env(kind: str, name: str, seed: int, env_kwargs: dict[str, Any]) -> tuple[Any, bool]:
    """The environment a custom task names, and whether it was given the seed already (a factory's `seed`)."""
    if kind == "gym":
        import gymnasium

        try:  # the ID was checked by resolve_task
            return gymnasium.make(name, **{"render_mode": "rgb_array", **env_kwargs}), False
        except Exception as exc:
            raise DrqPrefError(f"task {GYM_PREFIX + name!r}: gymnasium.make raised {one_line(exc)}") from None
    factory = load_factory(name)
    kwargs = dict(env_kwargs)
    seeded = takes_seed(factory) and "seed" not in kwargs
    if seeded:
        kwargs["seed"] = seed
    try:
        env = factory(**kwargs)
    except DrqPrefError:
        raise
    except Exception as exc:
        raise DrqPrefError(f"task {name!r}: the factory raised {one_line(exc)}") from None
    return env, seeded or "seed" in kwargs


def _is_gymnasium(env: Any) -> bool:
    import gymnasium

    return isinstance(env, gymnasium.Env)


def _is_dm_control(env: Any) -> bool:
    return hasattr(env, "physics") and callable(getattr(env, "action_spec", None)) and hasattr(env, "step")


def _refuse_other(env: Any, task: str) -> None:
    raise DrqPrefError(f"task {task!r}: the factory returned a {type(env).__name__}, not a gymnasium.Env nor a "
                       f"dm_control environment (a dm_env.Environment with .physics)")


def _task_name(kind: str, name: str) -> str:
    return GYM_PREFIX + name if kind == "gym" else name


def dm_control_bounds(env: Any, task: str) -> int:
    """|A| of a dm_control env whose actions are bounded and whose episodes end; else refused in one line."""
    spec = env.action_spec()
    low, high = getattr(spec, "minimum", None), getattr(spec, "maximum", None)
    if low is None or high is None or not (np.isfinite(low).all() and np.isfinite(high).all()):
        raise DrqPrefError(f"task {task!r} has an unbounded action spec ({spec}): the agent's actions in [-1, 1] "
                           f"are rescaled to the bounds, so give it a BoundedArray with finite minimum and maximum")
    if not np.isfinite(getattr(env, "_step_limit", np.inf)):
        raise DrqPrefError(f"task {task!r} has no time limit: build its control.Environment with a finite "
                           f"time_limit (seconds)")
    return int(np.prod(spec.shape))


def make_custom_source(kind: str, name: str, seed: int, image_size: int, render_quality: str,
                       env_kwargs: dict[str, Any], reward_bound: float | None) -> Any:
    """The frame source of a `gym:` or factory task, seeded with `seed`."""
    from drq_pref.envs.dmc import DMCSource
    from drq_pref.envs.gymnasium_source import GymnasiumSource

    task = _task_name(kind, name)
    env, seeded = build_env(kind, name, seed, env_kwargs)
    try:
        if _is_gymnasium(env):
            return GymnasiumSource(env, task, seed, image_size, render_quality, reward_bound)
        if not _is_dm_control(env):
            _refuse_other(env, task)
        dm_control_bounds(env, task)
    except DrqPrefError:
        _close(env)  # a refused env lets go of what it holds
        raise
    random = getattr(getattr(env, "task", None), "random", None)
    if not seeded and random is not None:
        random.seed(seed)
    camera = 0 if env.physics.model.ncam > 0 else -1  # a domain without a camera of its own: the free camera
    source = DMCSource.from_env(env, image_size, render_quality, 1.0 if reward_bound is None else reward_bound, camera)
    _probe(source, task)
    return source


def _probe(source: Any, task: str) -> None:
    """One reset and one frame before the run starts, so that an env that cannot do either is one line now, not a
    traceback after the run directory is written; the generator is put back, so the run's episodes are unchanged."""
    try:
        state = source.get_rng_state()
        source.reset()
        source.render()
    except Exception as exc:
        source.close()
        raise DrqPrefError(f"task {task!r}: its environment's reset or render raised {one_line(exc)}") from None
    source.set_rng_state(state)


def _close(env: Any) -> None:
    close = getattr(env, "close", None)
    if callable(close):
        try:
            close()
        except Exception:
            pass


def custom_action_dim(kind: str, name: str, env_kwargs: dict[str, Any]) -> int:
    """|A| of a custom task, from one env built with seed 0 and closed again (nothing rendered)."""
    task = _task_name(kind, name)
    env, _ = build_env(kind, name, 0, env_kwargs)
    try:
        if _is_gymnasium(env):
            return int(np.prod(box_bounds(env.action_space, task)[0].shape))
        if not _is_dm_control(env):
            _refuse_other(env, task)
        return dm_control_bounds(env, task)
    finally:
        _close(env)
