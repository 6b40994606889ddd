"""What a learned-reward run is handed from elsewhere: another run's trained ensemble (`reward.init_from=RUN_DIR`),
fine-tuned by this run's sessions or frozen (`reward.init_mode`), and a preference dataset to train the ensemble on first
(`reward.pretrain_from`). Each is read once and checked against this run before its directory is touched: an
ensemble of another shape, one that is not a mapping of tensors, or one whose weights or Adam state are not what
this run's ensemble holds (dtype, shape, finite values: `foundations/weights.check_weights`) is one line, not a
stack of size mismatches or a run trained on NaN; the feedback session is built with them."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

from drq_pref.foundations.errors import DrqPrefError
from drq_pref.foundations.weights import check_weights


def ensemble_shapes(state: dict[str, Any]) -> dict[str, tuple[int, ...]]:
    return {name: tuple(value.shape) for name, value in state["members"].items()}


def other_members(cfg: Any, fresh: Any) -> dict[str, Any]:
    """The members' weights of `reward.init_from`'s newest checkpoint, checked to fit `fresh` (this run's ensemble):
    its Adam state too, which is not loaded (a fresh Adam starts here) but is part of the model as saved."""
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
    check_weights(f"{where}: its reward model", fresh.weights(), state)
    return state["members"]


def check_members(where: str, state: Any) -> None:
    """The saved ensemble is a mapping whose `members` map names to tensors."""
    import torch

    members = state.get("members") if isinstance(state, dict) else None
    if not isinstance(members, dict) or not members or not all(
            isinstance(k, str) and isinstance(v, torch.Tensor) for k, v in members.items()):
        raise DrqPrefError(f"{where}: its checkpoint's reward model is not a mapping of named tensors (found "
                           f"{type(members).__name__}): refused")


@dataclass
class Handed:
    members: dict[str, Any] | None = None  # the ensemble's starting weights (None: fresh, or a resume's own)
    frozen: bool = False  # reward.init_mode=frozen: never trained here
    dataset: Callable[[], Any] | None = None  # reward.pretrain_from's dataset, read at the first call only


def handed(cfg: Any, obs_shape: tuple[int, ...], action_dim: int) -> Handed:
    """Read and check what the settings hand the run. A resume's checkpoint holds the ensemble (the other run
    may be gone by now) and says whether it trained on it already: the dataset is read only when it has not."""
    rw = cfg.reward
    members = None
    if rw.get("init_from") and not cfg.resume:
        members = other_members(cfg, fresh_ensemble(cfg, obs_shape, action_dim))
    dataset = None
    if rw.get("pretrain_from"):
        dataset = once(lambda: handed_dataset(cfg, obs_shape, action_dim))
        if not cfg.resume:
            dataset()
    return Handed(members, bool(rw.get("init_from")) and rw.init_mode == "frozen", dataset)


def once(load: Callable[[], Any]) -> Callable[[], Any]:
    """`load`, called at the first call only: later calls get what it returned."""
    kept: list[Any] = []

    def loaded() -> Any:
        if not kept:
            kept.append(load())
        return kept[0]
    return loaded


def handed_dataset(cfg: Any, obs_shape: tuple[int, ...], action_dim: int) -> Any:
    """reward.pretrain_from's dataset, checked against this run (task, segment, window, frames, actions)."""
    from drq_pref.preference.dataset_training import fitting_dataset

    return fitting_dataset(cfg.reward.pretrain_from, cfg.task_name, cfg.feedback.segment, cfg.reward.time_shift,
                           cfg.frame_stack, cfg.image_size, action_dim, cfg.action_repeat, cfg.render_quality)


def fresh_ensemble(cfg: Any, obs_shape: tuple[int, ...], action_dim: int) -> Any:
    """An ensemble of this run's shape on the CPU: what another's weights must fit."""
    import torch

    from drq_pref.preference.reward import RewardEnsemble

    return RewardEnsemble.from_settings(cfg.reward, obs_shape, action_dim, torch.device("cpu"))
