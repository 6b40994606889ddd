"""Writing a preference dataset (docs/dataset.md): a run's labelled pairs, or a label service's, gathered from its
replay buffer and store and written whole into a new folder (`dataset.py` is the format and its reading)."""
from __future__ import annotations

import json
import os
import time
from pathlib import Path
from typing import Any

import numpy as np

from drq_pref.envs.trust import check_plain_name
from drq_pref.foundations.errors import DrqPrefError
from drq_pref.foundations.folder import Folder
from drq_pref.preference.dataset import (ARRAYS, CHOICES, COMPRESSED, FORMAT, LABEL_COLUMNS, LABELS_FILE, META_FILE,
                                         SETTINGS, VALUE_RANGES, VERSION, Dataset, LabelTable, StoreLike, bad_value,
                                         label_problem, stream_sha256)
from drq_pref.preference.preference_store import window_length


def write_dataset(out_dir: Path, buffer: Any, store: StoreLike, meta: dict[str, Any], labels: LabelTable) -> Dataset:
    """Write the pairs of `store` whose windows `buffer` (a ReplayBuffer) still holds, with their labels, as a
    dataset in `out_dir`, which must not exist or be empty. `meta` gives task, action_repeat, image_size,
    render_quality and whatever else the source should record (under `source`). Written in a folder beside it
    and renamed at the end: a reader finds a whole dataset or none. Returns the `Dataset` written; raises
    DrqPrefError (nothing written) for an existing folder, missing meta, or a value a reader would refuse."""
    out_dir = Path(out_dir)
    refuse_existing(out_dir)
    missing = [k for k in ("task", "action_repeat", "image_size", "render_quality") if k not in meta]
    if missing:
        raise DrqPrefError(f"a dataset needs {', '.join(missing)} to say what it is of")
    check_plain_name(meta["task"], "the run to export")  # a reader refuses any other: none is written
    refused = f"a reader would refuse the dataset: nothing was written to {out_dir}"
    for key in ("frame_stack", "image_size"):
        value = int(buffer.frame_stack if key == "frame_stack" else meta[key])
        if not SETTINGS[key][0] <= value <= SETTINGS[key][1]:
            raise DrqPrefError(f"the run's {key} is {value}; a dataset's is {SETTINGS[key][0]} to {SETTINGS[key][1]}, "
                               f"{refused}")
    arrays, kept = gather(buffer, store, labels)
    table = {"pair": [], "annotator": [], "choice": [], "time": []}
    new_index = {int(old): new for new, old in enumerate(kept)}
    for pair, annotator, choice, when in zip(labels.pair, labels.annotator, labels.choice, labels.time):
        if pair in new_index:
            for column, value in zip(LABEL_COLUMNS, (new_index[pair], annotator, choice, when)):
                table[column].append(value)
    bad = sorted({c for c in table["choice"] if c is not None and c not in CHOICES})
    if bad:
        raise DrqPrefError(f"label choices must be one of {', '.join(CHOICES)} (or null), got {bad[:3]}")
    problem = label_problem(table, len(kept))
    if problem:
        raise DrqPrefError(f"the labels to export have {problem}; {refused}")
    found = bad_value(arrays)  # the reader's own value checks, before anything is written
    if found:
        name, pair, value, count = found
        raise DrqPrefError(f"pair {int(kept[pair])} of the preference store holds {value} in its {name} ({count} "
                           f"pairs in all): {name} must be {VALUE_RANGES[name][2]}; {refused}")
    frames = arrays["frames"]
    info = {
        "format": FORMAT, "version": VERSION,
        "task": meta["task"], "segment": int(store.segment), "time_shift": int(store.time_shift),
        "window": window_length(store.segment, store.time_shift), "action_repeat": int(meta["action_repeat"]),
        "frame_stack": int(buffer.frame_stack), "image_size": int(meta["image_size"]),
        "channels": int(frames.shape[3]), "action_dim": int(arrays["actions"].shape[-1]),
        "render_quality": meta["render_quality"], "code": code_version(),
        "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "source": {k: v for k, v in meta.items() if k not in ("task", "action_repeat", "image_size",
                                                                "render_quality")},
        "counts": {"pairs": int(len(kept)), "labels": len(table["pair"]),
                   "pairs_evicted": int(len(store.targets) - len(kept))},
        "fields": sorted(arrays),
        "rerenders": "physics" in arrays,
    }
    parent = Folder.open(out_dir.parent, create=True, what="the dataset's folder")
    tmp_name = f".{out_dir.name}.partial-{os.getpid()}"
    try:
        with parent.make_fresh(tmp_name) as tmp:
            files = {}
            for name, array in arrays.items():
                files[f"{name}.npz" if name in COMPRESSED else f"{name}.npy"] = write_array(tmp, name, array)
            tmp.write(LABELS_FILE, json.dumps(table) + "\n")
            files[LABELS_FILE] = file_entry(tmp, LABELS_FILE)
            info["files"] = files
            tmp.write(META_FILE, json.dumps(info, indent=1) + "\n")  # last: it vouches for the rest
            tmp.sync_files()
        if parent.expect(out_dir.name, "folder"):
            parent.remove(out_dir.name)  # empty, as checked
        parent.rename(tmp_name, out_dir.name)
        parent.sync()
    except BaseException:
        parent.remove(tmp_name)
        raise
    return Dataset(info, arrays, table, out_dir)


def refuse_existing(out_dir: Path) -> None:
    if os.path.islink(out_dir):
        raise DrqPrefError(f"{out_dir} is a symbolic link: refused, nothing written through it")
    if out_dir.exists() and (not out_dir.is_dir() or any(out_dir.iterdir())):
        raise DrqPrefError(f"{out_dir} exists and is not an empty folder; choose another (nothing was written)")


def gather(buffer: Any, store: StoreLike, labels: LabelTable) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """Every array of the dataset, from the buffer's windows around the held pairs, and which pairs those are."""
    starts = np.stack([np.asarray(store.starts_1, np.int64), np.asarray(store.starts_2, np.int64)], axis=1)
    shift, length = int(store.time_shift), window_length(store.segment, store.time_shift)
    if len(labels.session) != len(starts) or len(labels.frame) != len(starts):
        raise DrqPrefError(f"the label table covers {len(labels.session)} pairs, the store holds {len(starts)}")
    kept = np.flatnonzero(starts.min(axis=1) - shift >= buffer.oldest)
    if len(kept) == 0:
        raise DrqPrefError(f"no labelled pair to export: the store holds {len(starts)}, the replay buffer none of "
                           f"their windows" if len(starts) else "no labelled pair to export: the store is empty")
    starts, w = starts[kept], starts[kept] - shift
    stack = buffer.frame_stack
    # the frames of observation w (episode-start clamping done by the buffer), then those of w+1 .. w+L
    first = buffer.observations(w).reshape(*w.shape, stack, *buffer.frame_shape)
    (after, actions, rewards, true_rewards) = buffer.window(w, length, "frame", "action", "reward", "true_reward")
    arrays = {"frames": np.concatenate([first, after], axis=2), "actions": actions, "rewards": rewards,
              "true_rewards": true_rewards, "starts": starts,
              "session": np.asarray(labels.session, np.int64)[kept],
              "frame": np.asarray(labels.frame, np.int64)[kept],
              "target": np.asarray(store.targets, np.float32)[kept]}
    scenes = [buffer.scenes.get(buffer.episode_start(int(s))) for s in w.ravel()]
    if buffer.physics is not None and all(s is not None for s in scenes):
        (arrays["physics"],) = buffer.window(w, length, "physics")
        arrays["scenes"] = np.stack(scenes).reshape(*w.shape, -1)
    for name, (dtype, _) in ARRAYS.items():
        if name in arrays:
            arrays[name] = np.ascontiguousarray(arrays[name], dtype)
    return arrays, kept


def write_array(folder: Folder, name: str, array: np.ndarray) -> dict[str, Any]:
    file = f"{name}.npz" if name in COMPRESSED else f"{name}.npy"
    with folder.writing(file) as f:
        if name in COMPRESSED:
            np.savez_compressed(f, **{name: array})
        else:
            np.save(f, array)
    return {"shape": list(array.shape), "dtype": str(array.dtype), **file_entry(folder, file)}


def file_entry(folder: Folder, name: str) -> dict[str, Any]:
    with folder.open_read(name) as f:
        return {"bytes": os.fstat(f.fileno()).st_size, "sha256": stream_sha256(f)}


def code_version() -> dict[str, Any]:
    """drq_pref's version, and the git commit of the checkout it runs from when there is one (None otherwise)."""
    import drq_pref
    from drq_pref.foundations.files import git_commit

    return {"drq_pref": drq_pref.__version__, "git_commit": git_commit()}


