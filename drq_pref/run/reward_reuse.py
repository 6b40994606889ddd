"""A reward model from elsewhere: another run's trained ensemble (`reward.init_from=RUN_DIR`), fine-tuned by this
run's sessions or frozen (`reward.init_mode`). Checked against this run before its directory is touched: an
ensemble of another shape, one that is not a mapping of tensors, or one holding a weight that is not finite is
one line, not a stack of size mismatches or a run trained on NaN."""
from __future__ import annotations

from pathlib import Path
from typing import Any

from drq_pref.foundations.errors import DrqPrefError


def ensemble_shapes(state: dict[str, Any]) -> dict[str, tuple[int, ...]]:
    return {name: tuple(value.shape) for name, value in state["members"].items()}


def other_members(cfg: Any, fresh: Any) -> dict[str, Any]:
    """The members' weights of `reward.init_from`'s newest checkpoint, checked to fit `fresh` (this run's ensemble)."""
    from drq_pref.run.saved_state import SavedState

    where = f"reward.init_from={cfg.reward.init_from}"
    if not Path(cfg.reward.init_from).is_dir():
        raise DrqPrefError(f"{where}: no such run directory")
    try:
        saved = SavedState(cfg.reward.init_from)
    except DrqPrefError as exc:
        raise DrqPrefError(f"{where}: {exc}") from None
    try:
        state = saved.feedback_state.get("ensemble")
    except DrqPrefError:
        raise DrqPrefError(f"{where}: that run learned no reward model (method {saved.config.method.name})") from None
    if state is None:
        raise DrqPrefError(f"{where}: that run's checkpoint holds no reward model: refused")
    check_members(where, state)
    here, there = ensemble_shapes(fresh.state_dict()), ensemble_shapes(state)  # shapes first, then each value
    if here != there:
        members = lambda shapes: len({k.split(".")[0] for k in shapes})  # noqa: E731
        differ = next((k for k in here if here[k] != there.get(k)), None)
        detail = (f"{members(there)} members there, {members(here)} here" if members(here) != members(there) else
                  f"{differ} is {there.get(differ)} there, {here[differ]} here")
        raise DrqPrefError(f"{where}: its reward model has another shape ({detail}; frames, frame stack, image "
                           f"size, actions and reward.hidden_dim / ensemble_size must match)")
    check_finite(where, state["members"])
    return state["members"]


def check_members(where: str, state: Any) -> None:
    """The saved ensemble is a mapping whose `members` map names to tensors."""
    import torch

    members = state.get("members") if isinstance(state, dict) else None
    if not isinstance(members, dict) or not members or not all(
            isinstance(k, str) and isinstance(v, torch.Tensor) for k, v in members.items()):
        raise DrqPrefError(f"{where}: its checkpoint's reward model is not a mapping of named tensors (found "
                           f"{type(members).__name__}): refused")


def check_finite(where: str, members: dict[str, Any]) -> None:
    """Every weight finite: a NaN would train on, or, frozen, give every step a NaN reward."""
    import torch

    bad = next((k for k, v in members.items() if v.is_floating_point() and not bool(torch.isfinite(v).all())), None)
    if bad is not None:
        raise DrqPrefError(f"{where}: its reward model's {bad} holds NaN or infinite weights: refused")


def check_init(cfg: Any, obs_shape: tuple[int, ...], action_dim: int) -> None:
    if cfg.reward.get("init_from") and not cfg.resume:  # a resume's checkpoint holds the ensemble already
        other_members(cfg, fresh_ensemble(cfg, obs_shape, action_dim))


def fresh_ensemble(cfg: Any, obs_shape: tuple[int, ...], action_dim: int) -> Any:
    """An ensemble of this run's shape on the CPU: what another's weights must fit."""
    import torch

    from drq_pref.preference.reward import RewardEnsemble

    return RewardEnsemble.from_settings(cfg.reward, obs_shape, action_dim, torch.device("cpu"))


def initialise(cfg: Any, feedback: Any) -> None:
    """This run's ensemble starts from `reward.init_from`'s weights (fresh Adam moments); frozen, it is never
    trained and no session asks for labels."""
    if not cfg.reward.get("init_from"):
        return
    feedback.frozen = cfg.reward.init_mode == "frozen"
    if not cfg.resume:  # a resume's checkpoint holds the ensemble: the other run may be gone by now
        feedback.ensemble.members.load_state_dict(other_members(cfg, feedback.ensemble))
