"""Weights checked by what they are, before they are loaded.

A checkpoint or another run's reward model may be a stranger's file, and torch's `load_state_dict` takes what it
is given: a complex tensor's real part is copied with a warning, integers become floats, an Adam moment of
another shape waits for the first step to fail, and a NaN trains on (or, frozen, rewards every step with NaN).
`check_weights` holds a state dict against the module or optimiser it is about to be loaded into: the same
keys, each tensor of the dtype and shape its place holds, every number finite; one line naming the tensor
otherwise. Every part that loads weights calls it first (the agent, the reward ensemble, `reward.init_from`).
"""
from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import torch
from torch import nn

from drq_pref.foundations.errors import DrqPrefError

# a module, an optimiser, or a mapping of named ones (an agent's networks and optimisers)
Target = nn.Module | torch.optim.Optimizer | Mapping[str, Any]


def check_weights(what: str, target: Target, state: Any) -> None:
    """Raise DrqPrefError (`{what}'s {key} ...: refused`) unless `state` fits `target` exactly: a module's state
    dict has its keys, dtypes and shapes and finite values; an optimiser's has its param groups (parameters
    counted alike, hyperparameters finite) and per-parameter state whose tensors (Adam's `exp_avg`,
    `exp_avg_sq`) match their parameter's dtype and shape and are finite, and whose `step` is a finite count.
    For a mapping of named targets, `state` holds each name (keys beside them are the caller's, unchecked).
    Nothing is copied or changed."""
    _check(what, "", target, state)


def _check(what: str, at: str, target: Target, state: Any) -> None:
    if isinstance(target, torch.optim.Optimizer):
        _optimiser(what, at, target, state)
        return
    own = target.state_dict() if isinstance(target, nn.Module) else target
    if not isinstance(state, Mapping):
        kind = "a state dict" if isinstance(target, nn.Module) else f"a mapping of {', '.join(own)}"
        raise DrqPrefError(f"{_who(what, at)} is of type {type(state).__name__}, not {kind}: refused")
    missing = next((k for k in own if k not in state), None)
    if missing is not None:
        raise DrqPrefError(f"{_who(what, _at(at, missing))} is missing: refused")
    if not isinstance(target, nn.Module):
        for name, part in own.items():
            _check(what, _at(at, name), part, state[name])
        return
    extra = next((str(k) for k in state if k not in own), None)
    if extra is not None:
        raise DrqPrefError(f"{_who(what, _at(at, extra))} is not one of {type(target).__name__}'s weights: refused")
    for key, tensor in own.items():
        _tensor(what, _at(at, key), state[key], tensor.dtype, tuple(tensor.shape))


def _optimiser(what: str, at: str, opt: torch.optim.Optimizer, state: Any) -> None:
    """Param groups as `opt` has them; each parameter's state fits that parameter. torch maps saved parameter
    ids to `opt`'s parameters in order, so the same is done here."""
    if not isinstance(state, Mapping) or not isinstance(state.get("param_groups"), list) or \
            not isinstance(state.get("state"), Mapping):
        raise DrqPrefError(f"{_who(what, at)} is of type {type(state).__name__}, not an optimiser's state (with "
                           f"param_groups and state): refused")
    groups = state["param_groups"]
    if len(groups) != len(opt.param_groups):
        raise DrqPrefError(f"{_who(what, _at(at, 'param_groups'))} holds {len(groups)} groups, not "
                           f"{len(opt.param_groups)}: refused")
    params: dict[int, torch.Tensor] = {}
    for i, (saved, own) in enumerate(zip(groups, opt.param_groups)):
        where = _at(at, f"param_groups.{i}")
        ids = saved.get("params") if isinstance(saved, Mapping) else None
        if not isinstance(ids, list) or any(type(k) is not int for k in ids) or len(ids) != len(own["params"]):
            raise DrqPrefError(f"{_who(what, where)} does not list {len(own['params'])} parameter indices: refused")
        for key, value in saved.items():
            if key != "params" and not _hyperparameter(value):
                raise DrqPrefError(f"{_who(what, _at(where, str(key)))} is {str(value)[:40]}, not a finite number: "
                                   f"refused")
        params.update(zip(ids, own["params"]))
    if len(params) != sum(len(g["params"]) for g in groups):
        raise DrqPrefError(f"{_who(what, _at(at, 'param_groups'))} lists a parameter twice: refused")
    for pid, entry in state["state"].items():
        where = _at(at, f"state.{pid}")
        if pid not in params:
            raise DrqPrefError(f"{_who(what, where)} is the state of a parameter no group holds: refused")
        if not isinstance(entry, Mapping):
            raise DrqPrefError(f"{_who(what, where)} is of type {type(entry).__name__}, not a parameter's state: "
                               f"refused")
        for key, value in entry.items():
            if key == "step":
                _step(what, _at(where, "step"), value)
            elif isinstance(value, torch.Tensor):
                _tensor(what, _at(where, str(key)), value, params[pid].dtype, tuple(params[pid].shape))
            elif not _number(value):
                raise DrqPrefError(f"{_who(what, _at(where, str(key)))} is {str(value)[:40]}, not a tensor or a "
                                   f"finite number: refused")


def _tensor(what: str, at: str, value: Any, dtype: torch.dtype, shape: tuple[int, ...]) -> None:
    if not isinstance(value, torch.Tensor):
        raise DrqPrefError(f"{_who(what, at)} is of type {type(value).__name__}, not a tensor: refused")
    if value.layout != torch.strided:
        raise DrqPrefError(f"{_who(what, at)} is a tensor of layout {value.layout}, not a dense one: refused")
    if value.dtype != dtype:
        raise DrqPrefError(f"{_who(what, at)} has dtype {_name(value.dtype)}, not {_name(dtype)}: refused")
    if tuple(value.shape) != shape:
        raise DrqPrefError(f"{_who(what, at)} has shape {list(value.shape)}, not {list(shape)}: refused")
    if value.is_floating_point() and not bool(torch.isfinite(value).all()):
        raise DrqPrefError(f"{_who(what, at)} holds NaN or infinite values: refused")


def _step(what: str, at: str, value: Any) -> None:
    """Adam's step count: a number, or a one-element float tensor as torch keeps it; finite and not negative."""
    if isinstance(value, torch.Tensor):
        if value.numel() != 1 or value.layout != torch.strided or not value.is_floating_point():
            raise DrqPrefError(f"{_who(what, at)} has dtype {_name(value.dtype)} and shape {list(value.shape)}, "
                               f"not a step count's: refused")
        value = value.item()
    if not _number(value) or value < 0:
        raise DrqPrefError(f"{_who(what, at)} is {str(value)[:40]}, not a finite count of steps: refused")


def _number(value: Any) -> bool:
    """A finite real number (a bool is a flag, not a number)."""
    return not isinstance(value, bool) and isinstance(value, (int, float)) and math.isfinite(value)


def _hyperparameter(value: Any) -> bool:
    """A param group's value: finite numbers (a one-element real tensor, a tuple of them: Adam's betas), or a
    flag that holds no number (a bool, None, a word)."""
    if isinstance(value, (list, tuple)):
        return all(_hyperparameter(v) for v in value)
    if isinstance(value, torch.Tensor):
        return value.numel() == 1 and not value.is_complex() and bool(torch.isfinite(value).all())
    return value is None or isinstance(value, (bool, str)) or _number(value)


def _name(dtype: torch.dtype) -> str:
    return str(dtype).removeprefix("torch.")


def _at(at: str, key: str) -> str:
    return f"{at}.{key}" if at else key


def _who(what: str, at: str) -> str:
    """What a line names: `what`'s key, or `what` itself."""
    return f"{what}'s {at}" if at else what
