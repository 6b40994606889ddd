"""Preference datasets: labelled segment pairs that outlive the run that asked for them (docs/dataset.md).

A dataset is a folder of numpy files and JSON, never pickle, so that it travels between people and loads without
torch: `dataset.json` (what it is, of which task and settings, and each file's shape, dtype, size and SHA-256),
one array per file, and `labels.json` (every label: pair, annotator, choice, time). Each pair's two windows hold
everything reward training reads (the frames behind every stacked observation, actions) and what a person needs
to look again (true rewards, simulator states and the episode's scene: clips re-render). `to_replay` turns a
dataset back into a replay buffer and a preference store that train the reward exactly as the run's own did.

This module is the format and its reading (`dataset_export.py` writes one). The reading path (`load_dataset`,
`check_fits`, `observations`) needs numpy, not torch (importing drq_pref brings
its settings' omegaconf and hydra along; numpy alone reads the files, docs/dataset.md).
"""
from __future__ import annotations

import contextlib
import hashlib
import math
import os
import re
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, BinaryIO, Callable, Protocol

import numpy as np

from drq_pref.envs.trust import check_plain_name
from drq_pref.foundations.errors import DrqPrefError, is_number
from drq_pref.preference.preference_store import window_length
from drq_pref.foundations.untrusted import (NPY_HEADER_BYTES, nbytes, open_regular, read_json, read_npy,
                                            read_npy_member, zip_members)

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
ARRAY_FILES = {name: f"{name}.npz" if name in COMPRESSED else f"{name}.npy" for name in ARRAYS}
FILE_NAMES = (*ARRAY_FILES.values(), LABELS_FILE)  # a dataset's files: these names in its folder, nothing else
# dataset.json's integer settings, each with its least and (None: unbounded) greatest value. The greatest are sanity
# bounds, far above any run's (84-pixel frames stacked 3 deep): a frame of 3000 pixels a side is 27 MB, and a
# description that asks for it is a bomb's, not a run's
MAX_IMAGE_SIZE, MAX_FRAME_STACK = 1024, 64
SETTINGS = {"segment": (1, None), "time_shift": (0, None), "action_repeat": (1, None),
            "frame_stack": (1, MAX_FRAME_STACK), "image_size": (1, MAX_IMAGE_SIZE), "channels": (1, None),
            "action_dim": (1, None)}
# frames.npy inflates to at most this many times the bytes it is deflated to in frames.npz. Real exports deflate far
# less (measured with zlib's default level, as np.savez_compressed writes them): walker_walk 84 px paper 4.4x (a
# 100-pair export, docs/results/dataset_walker.json), cartpole_balance 20-28x (84 px, fast or paper), the tests'
# 32-px cartpole export 30x, and even one frame repeated for a whole 53-frame window only 50-56x (deflate's matches
# reach 32 KiB back and 258 bytes long). A stream of zeros deflates 1030x: a bound of 128x leaves real frames more
# than twice the room of a scene that never moves, and holds the frames a frames.npz of B bytes can make this
# reader inflate to 128 B (a 2 MB file, 256 MB), where zeros would make them 2 GB
MAX_DEFLATION = 128
# what each array's values may be: actions within the action spec, a target a probability, steps and frames
# counted from 0; NaN and infinity nowhere (frames are uint8: any byte is a pixel)
VALUE_RANGES = {"actions": (-1.0, 1.0, "finite, in [-1, 1]"), "target": (0.0, 1.0, "finite, in [0, 1]"),
                **dict.fromkeys(("rewards", "true_rewards", "physics", "scenes"), (-math.inf, math.inf, "finite")),
                **dict.fromkeys(("starts", "session", "frame"), (0, math.inf, ">= 0"))}
ANNOTATOR_CHARS = 200  # a person's name on the label page has at most 64; a scripted teacher's is its name
LABEL_BYTES = 4096  # one label in labels.json at most: its pair, choice and time, and a name escaped as \uXXXX
LABELS_SLACK = 1024  # the table's own brackets and keys
LABELS_JSON_BYTES = 1 << 24  # labels.json's hard cap, 16 MiB: some 300,000 labels of an ordinary size
LABELS_DEPTH = 2  # an object of lists
CHECK_BLOCK = 1 << 22  # values checked 4 Mi at a time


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
        return window_length(self.meta["segment"], self.meta["time_shift"])

    @property
    def rerenders(self) -> bool:
        return "physics" in self.arrays and "scenes" in self.arrays

    def observations(self, pair: int, side: int) -> np.ndarray:
        """(window, frame_stack·C, H, W): the stacked observations of one side's window, as the run saw them."""
        frames, stack = self.arrays["frames"][pair, side], int(self.meta["frame_stack"])
        return np.stack([frames[j:j + stack].reshape(-1, *frames.shape[2:]) for j in range(self.window)])


# ---------------------------------------------------------------------------------------------------- checksums
def sha256(path: Path) -> str:
    with open(path, "rb") as f:
        return stream_sha256(f)


def stream_sha256(f: BinaryIO) -> str:
    """The SHA-256 of the whole file `f` is open on, read in blocks from its start."""
    digest = hashlib.sha256()
    f.seek(0)
    for block in iter(lambda: f.read(1 << 22), b""):
        digest.update(block)
    return digest.hexdigest()


# ---------------------------------------------------------------------------------------------------- reading
def load_dataset(path: Path, verify: bool = True, check: Callable[[Dataset], None] | None = None) -> Dataset:
    """The dataset in folder `path`, checked before anything trains on it (docs/dataset.md, "Checks on reading"):
    dataset.json first and whole (its task a name, its settings and counts integers, each file's declared shape
    the one those imply), then every file present, a regular file of its own, whole and (with `verify`) matching
    its SHA-256, each array's header against its declared shape before a byte of the array is read, then every
    array but the frames, labels.json and the values, and last the frames (their deflation bounded before they
    inflate): a bad value is refused before the one large read. `check` sees the described dataset (meta, no
    arrays) before any other file is opened: what does not fit the caller is refused unread. Anything else is one
    line (DrqPrefError). Returns the `Dataset` (meta, arrays, labels, path)."""
    path = Path(path)
    meta = read_description(path)
    if check is not None:
        check(Dataset(meta, {}, {}, path))
    files = meta["files"]
    with contextlib.ExitStack() as stack:
        opened = {name: stack.enter_context(open_regular(path / name, "preference dataset file")) for name in files}
        for name, f in opened.items():
            check_size(path / name, f, files[name]["bytes"])
        for name, f in opened.items() if verify else ():
            if stream_sha256(f) != files[name]["sha256"]:
                raise DrqPrefError(f"{path / name} does not match its SHA-256 in dataset.json: the file is damaged "
                                   f"or was changed")
        frames = ARRAY_FILES["frames"]
        arrays = {Path(name).stem: read_array(path / name, f, files[name])
                  for name, f in opened.items() if name not in (LABELS_FILE, frames)}
        labels = read_labels(path / LABELS_FILE, meta["counts"])
        check_values(path, arrays)  # all small: refused before frames.npz inflates
        check_deflation(path / frames, opened[frames], nbytes(tuple(files[frames]["shape"]), ARRAYS["frames"][0]))
        arrays = {"frames": read_array(path / frames, opened[frames], files[frames]), **arrays}
    return Dataset(meta, arrays, labels, path)


def read_description(path: Path) -> dict[str, Any]:
    """dataset.json, checked whole before any other file of the dataset is opened: a description that does not
    add up is refused before anything it describes is read."""
    file = path / META_FILE
    if not os.path.lexists(file):
        raise DrqPrefError(f"{path} is not a preference dataset (no {META_FILE}; a dataset still being written "
                           f"has none yet)")
    open_regular(file, "preference dataset description").close()  # a link, FIFO or device: refused unread
    meta = read_json(file)
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        found = meta.get("format") if isinstance(meta, dict) else type(meta).__name__
        raise DrqPrefError(f"{path} is not a drq_pref preference dataset (format {shown(found)}, expected {FORMAT!r})")
    if type(meta.get("version")) is not int or meta["version"] != VERSION:
        raise DrqPrefError(f"{path} is a preference dataset of version {shown(meta.get('version'))}; this drq_pref "
                           f"reads version {VERSION}")
    check_meta(file, meta)
    check_files(file, meta)
    check_declared(path, meta)
    return meta


def check_meta(file: Path, meta: dict[str, Any]) -> None:
    """What the dataset is of: its task a name (never a path, docs/dataset.md), its settings and counts integers
    (not bools or words), its render quality a string."""
    needed = ("task", *SETTINGS, "render_quality", "counts", "files")
    missing = [k for k in needed if k not in meta]
    if missing:
        raise DrqPrefError(f"{file} lacks {', '.join(missing)}: not a whole dataset description")
    check_plain_name(meta["task"], f"preference dataset {file.parent}")
    for key, (minimum, maximum) in SETTINGS.items():
        integer(file, key, meta[key], minimum, maximum)
    if "window" in meta:
        integer(file, "window", meta["window"], 1)
    if not isinstance(meta["render_quality"], str):
        raise DrqPrefError(f"{file}: render_quality must be a name, got {shown(meta['render_quality'])}")
    counts = meta["counts"]
    if not isinstance(counts, dict) or not {"pairs", "labels"} <= set(counts):
        raise DrqPrefError(f"{file}: counts must hold pairs and labels, got {shown(counts)}")
    for key in ("pairs", "labels", "pairs_evicted"):
        if key in counts:
            integer(file, f"counts.{key}", counts[key], 0)
    if not isinstance(meta.get("rerenders", False), bool):
        raise DrqPrefError(f"{file}: rerenders must be true or false, got {shown(meta['rerenders'])}")


def integer(file: Path, key: str, value: object, minimum: int, maximum: int | None = None) -> None:
    """A setting or count of `file` an integer of at least `minimum` and at most `maximum` (not a bool, a float or a
    word), else one line that shows what it got cut short (a file's word may be a megabyte long)."""
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum or (
            maximum is not None and value > maximum):
        bounds = f">= {minimum}" if maximum is None else f"from {minimum} to {maximum}"
        raise DrqPrefError(f"{file}: {key} must be an integer {bounds}, got {shown(value)}")


def shown(value: object, chars: int = 80) -> str:
    """`value` as a message shows what a file said: its repr, cut short."""
    text = repr(value)
    return text if len(text) <= chars else f"{text[:chars]}..."


def check_files(file: Path, meta: dict[str, Any]) -> None:
    """The files listed: only the format's own names (no paths: nothing is read outside the folder; one file an
    array), each with its size, SHA-256 and, for an array, a shape of integers and the format's dtype."""
    files = meta["files"]
    if not isinstance(files, dict):
        raise DrqPrefError(f"{file}: files must map each file's name to its description, got {type(files).__name__}")
    for name in files:
        if name not in FILE_NAMES:
            raise DrqPrefError(f"{file} lists {shown(name, 200)}, which is none of a version {VERSION} dataset's files "
                               f"({', '.join(FILE_NAMES)}, in its own folder): refused")
    absent = [f for f in (*(ARRAY_FILES[n] for n, (_, required) in ARRAYS.items() if required), LABELS_FILE)
              if f not in files]
    if absent:
        raise DrqPrefError(f"{file} lists no {', '.join(absent)}: not a whole dataset")
    if (ARRAY_FILES["physics"] in files) != (ARRAY_FILES["scenes"] in files):
        raise DrqPrefError(f"{file} lists one of physics and scenes without the other (clips re-render from both)")
    for name, entry in files.items():
        keys = ("bytes", "sha256") if name == LABELS_FILE else ("bytes", "sha256", "shape", "dtype")
        if not isinstance(entry, dict) or not set(keys) <= set(entry):
            raise DrqPrefError(f"{file} describes {name} without its {', '.join(keys)}")
        integer(file, f"{name}'s bytes", entry["bytes"], 0)
        if not isinstance(entry["sha256"], str) or not re.fullmatch("[0-9a-f]{64}", entry["sha256"]):
            raise DrqPrefError(f"{file}: {name}'s sha256 must be 64 hex digits, got {shown(entry['sha256'])}")
        if name == LABELS_FILE:
            continue
        shape, stem = entry["shape"], Path(name).stem
        if not isinstance(shape, list) or not 1 <= len(shape) <= 8 or any(
                isinstance(d, bool) or not isinstance(d, int) or d < 0 for d in shape):
            raise DrqPrefError(f"{file}: {name}'s shape must be a list of integers >= 0, got {shown(shape)}")
        if entry["dtype"] != ARRAYS[stem][0]:
            raise DrqPrefError(f"{file} says {name} holds {shown(entry['dtype'])}; version {VERSION} stores "
                               f"{stem} as {ARRAYS[stem][0]}")


def check_declared(path: Path, meta: dict[str, Any]) -> None:
    """Every declared shape the one that the counts and settings imply (pairs x 2 sides x window x frame), the
    arrays' total within this machine's memory, labels.json within what its labels take: all before a byte of
    those files is read, so that no file's own word decides how much is allocated."""
    files, counts = meta["files"], meta["counts"]
    n, length, stack = counts["pairs"], window_length(meta["segment"], meta["time_shift"]), meta["frame_stack"]
    size, channels, act = meta["image_size"], meta["channels"], meta["action_dim"]
    declared = {Path(name).stem: tuple(e["shape"]) for name, e in files.items() if name != LABELS_FILE}
    implied = {"frames": (n, 2, stack + length, channels, size, size), "actions": (n, 2, length, act),
               "rewards": (n, 2, length), "true_rewards": (n, 2, length), "starts": (n, 2), "session": (n,),
               "frame": (n,), "target": (n,)}
    if "physics" in declared:  # the simulator's state and scene sizes are the task's: any, as long as per window
        implied["physics"] = (n, 2, length, declared["physics"][-1])
        implied["scenes"] = (n, 2, declared["scenes"][-1])
    for name, shape in implied.items():
        if declared[name] != shape:
            raise DrqPrefError(f"{path}: {name} should be {list(shape)} for {n} pairs of {length}-step windows, "
                               f"got {list(declared[name])}")
    if meta.get("window", length) != length:
        raise DrqPrefError(f"{path / META_FILE}: window {meta['window']} is not segment + 2 x time_shift ({length})")
    if meta.get("rerenders", "physics" in declared) != ("physics" in declared):
        raise DrqPrefError(f"{path / META_FILE}: rerenders is {meta['rerenders']}, but physics and scenes are "
                           f"{'' if 'physics' in declared else 'not '}listed")
    if "fields" in meta and meta["fields"] != sorted(declared):
        raise DrqPrefError(f"{path / META_FILE}: fields {shown(meta['fields'])} are not the arrays listed "
                           f"({', '.join(sorted(declared))})")
    total, memory = sum(nbytes(s, ARRAYS[name][0]) for name, s in declared.items()), physical_memory()
    if memory and total > memory:
        raise DrqPrefError(f"preference dataset {path} declares {total / 2**30:,.1f} GiB of arrays, more than this "
                           f"machine's {memory / 2**30:,.1f} GiB of memory: refused unread")
    cap = labels_bytes(counts["labels"])
    if files[LABELS_FILE]["bytes"] > cap:
        raise DrqPrefError(f"{path / LABELS_FILE} has {files[LABELS_FILE]['bytes']:,} bytes, more than "
                           f"{counts['labels']} labels take (at most {cap:,}): refused unread")


def labels_bytes(labels: int) -> int:
    """The most bytes labels.json may have for `labels` labels: a generous bound a label, within a hard cap."""
    return min(LABELS_SLACK + labels * LABEL_BYTES, LABELS_JSON_BYTES)


def physical_memory() -> int | None:
    """This machine's memory in bytes (None where the system does not say)."""
    try:
        return os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return None


def check_size(file: Path, f: BinaryIO, declared: int) -> None:
    size = os.fstat(f.fileno()).st_size
    if size != declared:
        raise DrqPrefError(f"{file} has {size} bytes, dataset.json says {declared}: "
                           f"{'truncated' if size < declared else 'changed'}")


def read_array(file: Path, f: BinaryIO, entry: dict[str, Any]) -> np.ndarray:
    """One array of the dataset, its header checked against its declared shape and its format's dtype before any
    of its bytes are read (or, for frames.npz, inflated); never more than those bytes are read."""
    name, shape = file.stem, tuple(entry["shape"])
    f.seek(0)
    if name in COMPRESSED:
        return read_npy_member(f, file, "preference dataset file", f"{name}.npy", shape, ARRAYS[name][0])
    return read_npy(f, str(file), shape, ARRAYS[name][0], entry["bytes"])


def check_deflation(file: Path, f: BinaryIO, expected: int) -> None:
    """frames.npz's member inflating to at most MAX_DEFLATION times its deflated bytes, from the central directory
    alone (nothing inflated). Its deflated size is taken as at most the archive's: a directory that overstates it
    gains nothing. An archive of other members than one, a member not deflated (stored, it inflates nothing) or one
    whose declared size is not the frames' (`expected` bytes and a header) is left to read_npy_member: its line
    says what is wrong."""
    members = zip_members(file, "preference dataset file")
    if len(members) != 1 or members[0].compress_type != zipfile.ZIP_DEFLATED \
            or not expected < members[0].file_size <= expected + NPY_HEADER_BYTES:
        return
    info = members[0]
    packed = max(1, min(info.compress_size, os.fstat(f.fileno()).st_size))
    if info.file_size > MAX_DEFLATION * packed:
        raise DrqPrefError(f"preference dataset file {file}: {info.filename[:80]!r} inflates to {info.file_size:,} "
                           f"bytes from {packed:,} ({info.file_size / packed:,.0f}x; rendered frames deflate some "
                           f"4 to 60x, a dataset's may at most {MAX_DEFLATION}x): refused uninflated")


def read_labels(file: Path, counts: dict[str, int]) -> dict[str, list[Any]]:
    """labels.json, capped in bytes by its declared labels, each column a list of one entry a label."""
    pairs, labels = counts["pairs"], counts["labels"]
    table = read_json(file, max_bytes=labels_bytes(labels), max_depth=LABELS_DEPTH)
    if not isinstance(table, dict) or set(table) != set(LABEL_COLUMNS) \
            or any(not isinstance(table[c], list) for c in LABEL_COLUMNS):
        raise DrqPrefError(f"{file} is no label table (lists {', '.join(LABEL_COLUMNS)}, nothing else)")
    lengths = sorted({len(table[c]) for c in LABEL_COLUMNS})
    if lengths != [labels]:
        raise DrqPrefError(f"{file} has columns of {', '.join(map(str, lengths))} labels; dataset.json counts "
                           f"{labels}")
    problem = label_problem(table, pairs)
    if problem:
        raise DrqPrefError(f"{file} has {problem}")
    return table


def label_problem(table: dict[str, list[Any]], pairs: int) -> str | None:
    """What is wrong with the labels of a table of equal-length columns over `pairs` pairs (None: nothing), as the
    reader checks them and the writer before it writes them."""
    if any(type(p) is not int or not 0 <= p < pairs for p in table["pair"]):
        return f"labels of pairs the dataset does not hold (it holds {pairs})"
    if any(not isinstance(a, str) or not 0 < len(a) <= ANNOTATOR_CHARS for a in table["annotator"]):
        return f"an annotator that is no name of 1 to {ANNOTATOR_CHARS} characters"
    if any(c is not None and c not in CHOICES for c in table["choice"]):
        return f"a choice that is none of {', '.join(CHOICES)} or null"
    if any(t is not None and not (is_number(t) and 0 <= t < math.inf) for t in table["time"]):
        return "a time that is neither null nor Unix seconds (a number >= 0)"
    return None


def check_values(path: Path, arrays: dict[str, np.ndarray]) -> None:
    """Every value training, rendering or scoring reads, within what it can mean: NaN or infinity in a target, an
    action or a reward would train a reward model to NaN (and a NaN state crashes the simulator); a target is a
    probability, an action within the action spec, a step or a frame never negative."""
    found = bad_value(arrays)
    if found:
        name, pair, value, count = found
        raise DrqPrefError(f"{path / ARRAY_FILES[name]} holds {value} in pair {pair} ({count} pairs in all): {name} "
                           f"must be {VALUE_RANGES[name][2]}; refused")


def bad_value(arrays: dict[str, np.ndarray]) -> tuple[str, int, Any, int] | None:
    """The first value of `arrays` out of its range (VALUE_RANGES), as (array, pair, value, pairs holding one),
    or None: read a few pairs at a time, so that the masks stay small."""
    for name, (low, high, _) in VALUE_RANGES.items():
        values = arrays.get(name)
        if values is None or not values.size:
            continue
        rows = values.reshape(len(values), -1)
        step = max(1, CHECK_BLOCK // rows.shape[1])  # a few pairs at a time: the masks stay small
        for start in range(0, len(rows), step):
            block = rows[start:start + step]
            ok = np.isfinite(block) & (block >= low) & (block <= high)
            if not ok.all():
                bad_rows = np.flatnonzero(~ok.all(axis=1))
                bad = block[bad_rows[0]][~ok[bad_rows[0]]][0]
                count = int((~(np.isfinite(rows) & (rows >= low) & (rows <= high))).any(axis=1).sum())
                return name, int(start + bad_rows[0]), bad, count
    return None


def check_fits(dataset: Dataset, task_name: str, segment: int, time_shift: int | None = None,
               frame_stack: int | None = None, image_size: int | None = None,
               action_dim: int | None = None, action_repeat: int | None = None,
               render_quality: str | None = None) -> None:
    """One line naming everything in which `dataset` differs from the run that would train on it (another action
    repeat makes another agent step: its reward and its frames' spacing differ; another render quality draws other
    frames of the same states, which a reward model fitted to one would meet as new). An argument left None is
    not compared. Returns None; raises DrqPrefError when anything differs."""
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
    side s is episode 2i + s. Reward training reads from them exactly what it read in the run. `nstep`,
    `discount` and `seed` as the buffer's own. Raises DrqPrefError for a dataset with no pairs."""
    from drq_pref.preference.preference_store import PreferenceStore
    from drq_pref.rl.replay import ReplayBuffer

    a, n = dataset.arrays, len(dataset)
    if n == 0:
        raise DrqPrefError(f"preference dataset {dataset.path} holds no pairs")
    shift = int(dataset.meta["time_shift"])
    per_episode = lambda name: a[name].reshape(2 * n, *a[name].shape[2:])  # noqa: E731  (pair i, side s: 2i + s)
    buffer, first_rows = ReplayBuffer.from_windows(
        per_episode("frames"), per_episode("actions"), per_episode("rewards"), per_episode("true_rewards"),
        int(dataset.meta["frame_stack"]), nstep, discount, seed,
        per_episode("physics") if dataset.rerenders else None, per_episode("scenes") if dataset.rerenders else None)
    starts = (first_rows + shift).reshape(n, 2)
    store = PreferenceStore(int(dataset.meta["segment"]), shift)
    store.add(starts[:, 0], starts[:, 1], a["target"])
    return buffer, store
