"""The checkpoint's format version, and the one migration from older ones: every reader of a checkpoint gets the
state this version writes, so no part keeps a shim for a key an older version did not write.

Format 1 is every checkpoint written before the version was stamped into meta.json (drq_pref 0.1.0 up to commit
632976e and its ancestors); format 2 holds the same state, stamped. A checkpoint of a newer format than this
version reads is refused in one line."""
from __future__ import annotations

from typing import Any

import numpy as np

from drq_pref.foundations.errors import DrqPrefError

FORMAT = 2
UNMIGRATED = (AttributeError, IndexError, KeyError, TypeError, ValueError)  # what a value of the wrong kind raises


def array_name(part: str, column: str) -> str:
    """The file (`<name>.npy`) a part's large array is written to: the part's registered name, then the column's."""
    return f"{part}_{column}"


def columns_of(part: str, arrays: dict[str, Any]) -> dict[str, Any]:
    """A part's arrays out of a checkpoint's, by their own column names."""
    prefix = array_name(part, "")
    return {k.removeprefix(prefix): v for k, v in arrays.items() if k.startswith(prefix)}


def format_of(meta: dict[str, Any], where: str) -> int:
    found = meta.get("format", 1)
    if type(found) is not int or not 1 <= found <= FORMAT:
        raise DrqPrefError(f"checkpoint {where} is of format {found!r}; this version of drq_pref reads formats 1 to "
                           f"{FORMAT} (a newer version wrote it: update drq_pref to read it)")
    return found


def migrate(state: dict[str, Any], arrays: dict[str, np.ndarray] | None, meta: dict[str, Any],
            where: str) -> dict[str, Any]:
    """`state` (and `arrays`, when read: in place) as format FORMAT holds them. A stranger's older checkpoint can
    hold anything where a value was expected: what does not migrate is one line."""
    if format_of(meta, where) == 1:
        try:
            state = _from_1(dict(state), arrays)
        except UNMIGRATED as exc:
            raise _unmigrated(where, exc) from None
    return state


def _unmigrated(where: str, exc: Exception) -> DrqPrefError:
    return DrqPrefError(f"checkpoint {where} (format 1) does not migrate to format {FORMAT} "
                        f"({type(exc).__name__}: {str(exc)[:160]}): refused")


def _from_1(state: dict[str, Any], arrays: dict[str, np.ndarray] | None) -> dict[str, Any]:
    """What format 1 checkpoints written by older versions may lack, as those versions' readers filled it in."""
    if "feedback" in state and "reward_source" not in state:
        state["reward_source"] = state.pop("feedback")
    for name, default in (("open_episode", None), ("guard", {}), ("eval_start", None), ("reward_source", None)):
        state.setdefault(name, default)
    if isinstance(state.get("counters"), dict):
        counters = state["counters"] = dict(state["counters"])
        for name, default in (("updates", 0), ("recent_returns", []), ("rollbacks", 0), ("last_episode_length", 0),
                              ("phase_seconds", {})):
            counters.setdefault(name, default)
    rng = state.get("rng")
    if isinstance(rng, dict) and "device" not in rng:  # every visible GPU's then: the run's own is the first
        state["rng"] = {**rng, "device": rng["cuda"][0] if rng.get("cuda") else None}
    if isinstance(state["guard"], dict):
        state["guard"] = {"poor_sessions": 0, "active": [], **state["guard"]}
    source = state["reward_source"]
    if isinstance(source, dict):
        source = state["reward_source"] = {"unlabeled": None, "cer": None, "sampler": None, "learner": None,
                                           "pretrained": True, **source}  # training on a dataset came later
        if "teacher" not in source and "teacher_rng" in source:
            source["teacher"] = {"rng": source.pop("teacher_rng")}
    replay = state.get("replay")
    if isinstance(replay, dict):
        state["replay"] = replay = {"scene_starts": [], **replay}
        replay.setdefault("committed", replay.get("total"))
        if arrays is not None:  # the run's parts' arrays are named <part>_<column>
            added = _replay_columns(replay, columns_of("replay", arrays))
            arrays.update({array_name("replay", k): v for k, v in added.items()})
    return state


def replay_arrays(meta: dict[str, Any], replay: dict[str, Any], columns: dict[str, np.ndarray],
                  where: str) -> dict[str, np.ndarray]:
    """A checkpoint's replay columns (by their own names, read apart from its state) as this format holds them."""
    if format_of(meta, where) != 1:
        return columns
    try:
        return {**columns, **_replay_columns(replay, columns)}
    except UNMIGRATED as exc:
        raise _unmigrated(where, exc) from None


def _replay_columns(replay: dict[str, Any], columns: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """The replay's columns that came later: true rewards (the rewards it was given), and the episode ends (a
    step is the last of its episode where the next step held begins one; the newest ends one). The row indices
    come from the counts the state declares, so those are held to the rows the arrays hold first: a few bytes
    declaring 3e8 rows would otherwise allocate gigabytes of indices."""
    added = {}
    if "rewards" in columns and "true_rewards" not in columns:
        added["true_rewards"] = np.array(columns["rewards"])
    steps = columns.get("step_in_episode")
    if steps is not None and "_last" not in columns and isinstance(replay.get("total"), int) \
            and isinstance(replay.get("capacity"), int) and replay["capacity"] > 0:
        capacity, total = replay["capacity"], replay["total"]
        if len(steps) != min(total, capacity):
            raise ValueError(f"its replay buffer says capacity {capacity:,} and total {total:,}, but its "
                             f"step_in_episode holds {len(steps):,} rows")
        index = np.arange(max(total - capacity, 0), total)
        last = np.zeros(len(steps), bool)
        last[index % capacity] = np.append(steps[index[1:] % capacity] == 0, True)
        added["_last"] = last
    return added
