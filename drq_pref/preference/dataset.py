"""Preference datasets: labelled segment pairs that outlive the run that asked for them (docs/dataset.md).

A dataset is a folder of numpy files and JSON, never pickle, so that it travels between people and loads without
torch: `dataset.json` (what it is, of which task and settings, and each file's shape, dtype, size and SHA-256),
one array per file, and `labels.json` (every label: pair, annotator, choice, time). Each pair's two windows hold
everything reward training reads (the frames behind every stacked observation, actions) and what a person needs
to look again (true rewards, simulator states and the episode's scene: clips re-render). `to_replay` turns a
dataset back into a replay buffer and a preference store that train the reward exactly as the run's own did.

The reading path (`load_dataset`, `check_fits`, `observations`) needs numpy, not torch (importing drq_pref brings
its settings' omegaconf and hydra along; numpy alone reads the files, docs/dataset.md).
"""
from __future__ import annotations

import hashlib
import json
import os
import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from drq_pref.foundations.errors import DrqPrefError

FORMAT = "drq_pref.preference_dataset"
VERSION = 1
CHOICES = ("left", "right", "equal", "skip")
CHOICE_OF_TARGET = {0.0: "left", 1.0: "right", 0.5: "equal"}  # a target is P(second segment preferred)
META_FILE, LABELS_FILE = "dataset.json", "labels.json"
COMPRESSED = ("frames",)  # rendered frames shrink several times under zlib; the rest is small or incompressible
# name -> (dtype, required): every array is per pair (N, ...) or per pair and side (N, 2, ...)
ARRAYS = {"frames": ("uint8", True), "actions": ("float32", True), "rewards": ("float32", True),
          "true_rewards": ("float32", True), "physics": ("float64", False), "scenes": ("float64", False),
          "starts": ("int64", True), "session": ("int64", True), "frame": ("int64", True),
          "target": ("float32", True)}
LABEL_COLUMNS = ("pair", "annotator", "choice", "time")


class StoreLike(Protocol):
    """What is read of a preference store: the pairs' starts and targets, and the segment they index."""

    segment: int
    time_shift: int
    starts_1: np.ndarray
    starts_2: np.ndarray
    targets: np.ndarray


@dataclass
class LabelTable:
    """Who said what of each pair of a store, indexed by the store's pair number (before evicted pairs are left
    out): per pair its feedback session and frame; per label its pair, annotator, choice and time."""

    session: np.ndarray
    frame: np.ndarray
    pair: list[int] = field(default_factory=list)
    annotator: list[str] = field(default_factory=list)
    choice: list[str | None] = field(default_factory=list)
    time: list[float | None] = field(default_factory=list)

    def add(self, pair: int, annotator: str, choice: str | None, when: float | None) -> None:
        self.pair.append(int(pair))
        self.annotator.append(str(annotator))
        self.choice.append(choice)
        self.time.append(None if when is None else float(when))


def scripted_labels(store: StoreLike, teacher: str, session: np.ndarray, frame: np.ndarray) -> LabelTable:
    """A scripted teacher's labels: one a pair, its target as a choice (null for a soft target of a teacher of
    your own), the teacher's name as annotator and no time (the pair's frame says when)."""
    table = LabelTable(np.asarray(session, np.int64), np.asarray(frame, np.int64))
    for i, target in enumerate(np.asarray(store.targets, np.float32)):
        table.add(i, teacher, CHOICE_OF_TARGET.get(float(target)), None)
    return table


@dataclass
class Dataset:
    """A loaded dataset: `meta` is dataset.json, `arrays` its numpy files by name, `labels` labels.json's
    columns (equal-length lists)."""

    meta: dict[str, Any]
    arrays: dict[str, np.ndarray]
    labels: dict[str, list[Any]]
    path: Path | None = None

    def __len__(self) -> int:
        return int(self.meta["counts"]["pairs"])

    @property
    def window(self) -> int:
        return int(self.meta["segment"]) + 2 * int(self.meta["time_shift"])

    @property
    def rerenders(self) -> bool:
        return "physics" in self.arrays and "scenes" in self.arrays

    def observations(self, pair: int, side: int) -> np.ndarray:
        """(window, frame_stack·C, H, W): the stacked observations of one side's window, as the run saw them."""
        frames, stack = self.arrays["frames"][pair, side], int(self.meta["frame_stack"])
        return np.stack([frames[j:j + stack].reshape(-1, *frames.shape[2:]) for j in range(self.window)])


# ---------------------------------------------------------------------------------------------------- writing
def write_dataset(out_dir: Path, buffer: Any, store: StoreLike, meta: dict[str, Any], labels: LabelTable) -> Dataset:
    """Write the pairs of `store` whose windows `buffer` (a ReplayBuffer) still holds, with their labels, as a
    dataset in `out_dir`, which must not exist or be empty. `meta` gives task, action_repeat, image_size,
    render_quality and whatever else the source should record (under `source`). Written in a folder beside it
    and renamed at the end: a reader finds a whole dataset or none."""
    out_dir = Path(out_dir)
    refuse_existing(out_dir)
    missing = [k for k in ("task", "action_repeat", "image_size", "render_quality") if k not in meta]
    if missing:
        raise DrqPrefError(f"a dataset needs {', '.join(missing)} to say what it is of")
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
    frames = arrays["frames"]
    info = {
        "format": FORMAT, "version": VERSION,
        "task": meta["task"], "segment": int(store.segment), "time_shift": int(store.time_shift),
        "window": int(store.segment) + 2 * int(store.time_shift), "action_repeat": int(meta["action_repeat"]),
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
    tmp = out_dir.with_name(f".{out_dir.name}.partial-{os.getpid()}")
    shutil.rmtree(tmp, ignore_errors=True)
    try:
        tmp.mkdir(parents=True)
        files = {}
        for name, array in arrays.items():
            files[f"{name}.npz" if name in COMPRESSED else f"{name}.npy"] = write_array(tmp, name, array)
        (tmp / LABELS_FILE).write_text(json.dumps(table) + "\n")
        files[LABELS_FILE] = file_entry(tmp / LABELS_FILE)
        info["files"] = files
        (tmp / META_FILE).write_text(json.dumps(info, indent=1) + "\n")  # last: it vouches for the rest
        sync_folder(tmp)
        if out_dir.exists():
            out_dir.rmdir()  # empty, as checked
        tmp.rename(out_dir)
        sync_folder(out_dir.parent, files=False)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return Dataset(info, arrays, table, out_dir)


def refuse_existing(out_dir: Path) -> None:
    if out_dir.exists() and (not out_dir.is_dir() or any(out_dir.iterdir())):
        raise DrqPrefError(f"{out_dir} exists and is not an empty folder; choose another (nothing was written)")


def gather(buffer: Any, store: StoreLike, labels: LabelTable) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """Every array of the dataset, from the buffer's windows around the held pairs, and which pairs those are."""
    starts = np.stack([np.asarray(store.starts_1, np.int64), np.asarray(store.starts_2, np.int64)], axis=1)
    shift, length = int(store.time_shift), int(store.segment) + 2 * int(store.time_shift)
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


def write_array(folder: Path, name: str, array: np.ndarray) -> dict[str, Any]:
    if name in COMPRESSED:
        path = folder / f"{name}.npz"
        np.savez_compressed(path, **{name: array})
    else:
        path = folder / f"{name}.npy"
        np.save(path, array)
    return {"shape": list(array.shape), "dtype": str(array.dtype), **file_entry(path)}


def file_entry(path: Path) -> dict[str, Any]:
    return {"bytes": path.stat().st_size, "sha256": sha256(path)}


def sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 22), b""):
            digest.update(block)
    return digest.hexdigest()


def sync_folder(folder: Path, files: bool = True) -> None:
    """Every file in `folder` and the folder's own entries on disk (a dataset is made to be kept)."""
    from drq_pref.foundations.files import fsync_dir

    if files:
        for path in folder.iterdir():
            with open(path, "rb") as f:
                os.fsync(f.fileno())
    fsync_dir(folder)


def code_version() -> dict[str, Any]:
    """drq_pref's version, and the git commit of the checkout it runs from when there is one (None otherwise)."""
    import subprocess

    import drq_pref

    commit = None
    try:
        out = subprocess.run(["git", "-C", str(Path(drq_pref.__file__).parent), "rev-parse", "HEAD"],
                             capture_output=True, text=True, timeout=5)
        commit = out.stdout.strip() if out.returncode == 0 else None
    except (OSError, subprocess.SubprocessError):
        pass
    return {"drq_pref": drq_pref.__version__, "git_commit": commit}


# ---------------------------------------------------------------------------------------------------- reading
def load_dataset(path: Path, verify: bool = True) -> Dataset:
    """The dataset in folder `path`, checked: its format and version, every file present, whole and (with
    `verify`) matching its SHA-256, every array of the shape and dtype dataset.json says. Anything else is one
    line (DrqPrefError)."""
    path = Path(path)
    if not (path / META_FILE).is_file():
        raise DrqPrefError(f"{path} is not a preference dataset (no {META_FILE}; a dataset still being written "
                           f"has none yet)")
    try:
        meta = json.loads((path / META_FILE).read_text())
    except (OSError, ValueError) as exc:
        raise DrqPrefError(f"{path / META_FILE} is unreadable ({type(exc).__name__}: {exc})") from None
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        found = meta.get("format") if isinstance(meta, dict) else type(meta).__name__
        raise DrqPrefError(f"{path} is not a drq_pref preference dataset (format {found!r}, expected {FORMAT!r})")
    if meta.get("version") != VERSION:
        raise DrqPrefError(f"{path} is a preference dataset of version {meta.get('version')!r}; this drq_pref "
                           f"reads version {VERSION}")
    check_meta(path, meta)
    arrays = {}
    for name, entry in meta["files"].items():
        file = path / name
        if not file.is_file():
            raise DrqPrefError(f"{file} is missing: the dataset is incomplete")
        size = file.stat().st_size
        if size != entry["bytes"]:
            raise DrqPrefError(f"{file} has {size} bytes, dataset.json says {entry['bytes']}: "
                               f"{'truncated' if size < entry['bytes'] else 'changed'}")
        if verify and sha256(file) != entry["sha256"]:
            raise DrqPrefError(f"{file} does not match its SHA-256 in dataset.json: the file is damaged or was "
                               f"changed")
        if name != LABELS_FILE:
            arrays[Path(name).stem] = read_array(file, entry)
    labels = read_labels(path / LABELS_FILE, int(meta["counts"]["pairs"]))
    dataset = Dataset(meta, arrays, labels, path)
    check_shapes(dataset)
    return dataset


def check_meta(path: Path, meta: dict[str, Any]) -> None:
    needed = ("task", "segment", "time_shift", "action_repeat", "frame_stack", "image_size", "channels",
              "action_dim", "render_quality", "counts", "files")
    missing = [k for k in needed if k not in meta]
    if missing:
        raise DrqPrefError(f"{path / META_FILE} lacks {', '.join(missing)}: not a whole dataset description")
    files = meta["files"]
    names = {Path(n).stem for n in files if n != LABELS_FILE} if isinstance(files, dict) else set()
    absent = [n for n, (_, required) in ARRAYS.items() if required and n not in names]
    if not isinstance(files, dict) or LABELS_FILE not in files or absent:
        raise DrqPrefError(f"{path / META_FILE} lists no {', '.join(absent) or LABELS_FILE}: not a whole dataset")
    unknown = sorted(names - set(ARRAYS))
    if unknown:
        raise DrqPrefError(f"{path / META_FILE} lists arrays version {VERSION} has not: {', '.join(unknown)}")
    for name, entry in files.items():
        if not isinstance(entry, dict) or not {"bytes", "sha256"} <= set(entry) or (
                name != LABELS_FILE and not {"shape", "dtype"} <= set(entry)):
            raise DrqPrefError(f"{path / META_FILE} describes {name} without its bytes, sha256, shape and dtype")


def read_array(file: Path, entry: dict[str, Any]) -> np.ndarray:
    name = file.stem
    try:
        if file.suffix == ".npz":
            with np.load(file, allow_pickle=False) as archive:
                array = archive[name]
        else:
            array = np.load(file, allow_pickle=False)
    except Exception as exc:  # a damaged header or archive, whatever numpy or zipfile make of it
        raise DrqPrefError(f"{file} is unreadable ({type(exc).__name__}: {str(exc)[:160]})") from None
    if list(array.shape) != list(entry["shape"]) or str(array.dtype) != entry["dtype"]:
        raise DrqPrefError(f"{file} holds {array.dtype} {list(array.shape)}, dataset.json says {entry['dtype']} "
                           f"{entry['shape']}")
    if str(array.dtype) != ARRAYS[name][0]:
        raise DrqPrefError(f"{file} holds {array.dtype}; version {VERSION} stores {name} as {ARRAYS[name][0]}")
    return array


def read_labels(file: Path, pairs: int) -> dict[str, list[Any]]:
    try:
        table = json.loads(file.read_text())
    except (OSError, ValueError) as exc:
        raise DrqPrefError(f"{file} is unreadable ({type(exc).__name__}: {exc})") from None
    if not isinstance(table, dict) or any(not isinstance(table.get(c), list) for c in LABEL_COLUMNS) \
            or len({len(table[c]) for c in LABEL_COLUMNS}) != 1:
        raise DrqPrefError(f"{file} is no label table (equal-length lists {', '.join(LABEL_COLUMNS)})")
    if any(type(p) is not int or not 0 <= p < pairs for p in table["pair"]):
        raise DrqPrefError(f"{file} has labels of pairs the dataset does not hold (it holds {pairs})")
    if any(c is not None and c not in CHOICES for c in table["choice"]):
        raise DrqPrefError(f"{file} has a choice that is none of {', '.join(CHOICES)} or null")
    return table


def check_shapes(dataset: Dataset) -> None:
    """The arrays agree with each other and with dataset.json (a hand-edited description fails here)."""
    m, a = dataset.meta, dataset.arrays
    n, length, stack = len(dataset), dataset.window, int(m["frame_stack"])
    size, channels, act = int(m["image_size"]), int(m["channels"]), int(m["action_dim"])
    expected = {"frames": (n, 2, stack + length, channels, size, size), "actions": (n, 2, length, act),
                "rewards": (n, 2, length), "true_rewards": (n, 2, length), "starts": (n, 2), "session": (n,),
                "frame": (n,), "target": (n,)}
    if "physics" in a:
        expected["physics"] = (n, 2, length, a["physics"].shape[-1])
        expected["scenes"] = (n, 2, a["scenes"].shape[-1] if "scenes" in a else 0)
    for name, shape in expected.items():
        if name not in a or a[name].shape != shape:
            got = list(a[name].shape) if name in a else "nothing"
            raise DrqPrefError(f"{dataset.path}: {name} should be {list(shape)} for {n} pairs of {length}-step "
                               f"windows, got {got}")


def check_fits(dataset: Dataset, task_name: str, segment: int, time_shift: int | None = None,
               frame_stack: int | None = None, image_size: int | None = None,
               action_dim: int | None = None, action_repeat: int | None = None,
               render_quality: str | None = None) -> None:
    """One line naming everything in which `dataset` differs from the run that would train on it (another action
    repeat makes another agent step: its reward and its frames' spacing differ; another render quality draws other
    frames of the same states, which a reward model fitted to one would meet as new)."""
    m = dataset.meta
    wanted = {"task": task_name, "segment": segment, "time_shift": time_shift, "frame_stack": frame_stack,
              "image_size": image_size, "action_dim": action_dim, "action_repeat": action_repeat,
              "render_quality": render_quality}
    differ = [f"{k} {m.get(k)!r} (the run's: {v!r})" for k, v in wanted.items() if v is not None and m.get(k) != v]
    if differ:
        raise DrqPrefError(f"preference dataset {dataset.path} does not fit this run: {', '.join(differ)}")


# ---------------------------------------------------------------------------------------------------- training
def to_replay(dataset: Dataset, nstep: int = 1, discount: float = 0.99, seed: int = 0) -> tuple[Any, Any]:
    """(ReplayBuffer, PreferenceStore) holding each window of the dataset as an episode of its own, led by the
    frame_stack - 1 rows that stacked observations reach back to, and a store whose starts point into it: pair i,
    side s is episode 2i + s. Reward training reads from them exactly what it read in the run."""
    from drq_pref.preference.preferences import PreferenceStore
    from drq_pref.rl.replay import ReplayBuffer

    a, n = dataset.arrays, len(dataset)
    if n == 0:
        raise DrqPrefError(f"preference dataset {dataset.path} holds no pairs")
    stack, length, shift = int(dataset.meta["frame_stack"]), dataset.window, int(dataset.meta["time_shift"])
    rows = stack + length  # one episode: observation indices w-stack+1 .. w+L of the window from w
    episodes = 2 * n
    frames = a["frames"].reshape(episodes * rows, *a["frames"].shape[3:])
    step = np.tile(np.arange(rows, dtype=np.int32), episodes)

    def after_prefix(values: np.ndarray) -> np.ndarray:  # rows w+1 .. w+L hold the window's transitions
        out = np.zeros((episodes, rows, *values.shape[3:]), values.dtype)
        out[:, stack:] = values.reshape(episodes, length, *values.shape[3:])
        return out.reshape(episodes * rows, *values.shape[3:])

    arrays = {"frames": frames, "actions": after_prefix(a["actions"]), "rewards": after_prefix(a["rewards"]),
              "true_rewards": after_prefix(a["true_rewards"]), "step_in_episode": step,
              "discounts": np.ones(len(step), np.float32), "_last": step == rows - 1,
              "valid": step + nstep <= rows - 1}
    state: dict[str, Any] = {"total": len(step), "committed": len(step)}
    if dataset.rerenders:
        arrays["physics"] = after_prefix(a["physics"])
        arrays["scenes"] = a["scenes"].reshape(episodes, -1)
        state["scene_starts"] = [e * rows for e in range(episodes)]
    capacity = max(len(step), stack + nstep + 1)
    channels, size = a["frames"].shape[3], a["frames"].shape[4:]
    buffer = ReplayBuffer(capacity, (stack * channels, *size), a["actions"].shape[3:], stack, nstep, discount, seed)
    buffer.load_state_dict({**state, "capacity": capacity, "rng": buffer.rng.bit_generator.state}, arrays)
    starts = (np.arange(episodes, dtype=np.int64) * rows + stack - 1 + shift).reshape(n, 2)
    store = PreferenceStore(int(dataset.meta["segment"]), shift)
    store.add(starts[:, 0], starts[:, 1], a["target"])
    return buffer, store
