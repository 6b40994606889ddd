"""Atomic checkpoints: a run directory holds `checkpoint/` (whole) or nothing, never a half-written one.

Small state goes through torch.save; large arrays (replay frames) as .npy files beside it, so loading
them is a plain read. A write goes to `checkpoint.tmp/` and is swapped in by renames.

A checkpoint is data: run directories travel between people and nodes, and sweeps resume by themselves, so
loading never unpickles an arbitrary object, nor lets a small file claim a large allocation. `state.pt` is read
with torch's weights-only unpickler, allowed tensors, plain Python values and numeric numpy arrays and scalars (RNG
states) and nothing else, after `torch_file.check` has looked at it (every record stored, as torch.save writes
them, never deflated; only the calls a checkpoint makes, with their arguments; its tensors within the file);
`.npy` files are read without pickle, their headers first checked against their files' sizes. Every file of a
checkpoint must be a regular file of its own: a symbolic link or a FIFO is refused, never followed or waited on.
"""
from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from drq_pref.foundations.errors import DrqPrefError
from drq_pref.foundations.folder import Folder
from drq_pref.foundations.untrusted import check_npy_file, open_regular, read_json
from drq_pref.run import torch_file
from drq_pref.run.checkpoint_format import FORMAT, migrate

NAME = "checkpoint"


def save(run: Folder, state: dict[str, Any], arrays: dict[str, np.ndarray], meta: dict[str, Any]) -> Path:
    import torch  # in here: a report reads meta.json without loading torch

    tmp_name, old_name = f"{NAME}.tmp", f"{NAME}.old"
    for name in (NAME, tmp_name, old_name):
        run.expect(name, "folder")  # a link planted at any of them is refused before anything is written
    try:
        with run.make_fresh(tmp_name) as tmp:
            with tmp.writing("state.pt") as f:
                torch.save(state, f)
            for name, array in arrays.items():
                with tmp.writing(f"{name}.npy") as f:
                    np.save(f, np.ascontiguousarray(array))
            tmp.write("meta.json", json.dumps({**meta, "format": FORMAT}, indent=2) + "\n")  # last: complete
            tmp.sync_files()
    except BaseException:  # a full disk, an interrupt: the half-written copy goes, the previous one stays
        run.remove(tmp_name)
        raise
    if run.exists(NAME):
        run.remove(old_name)
        run.rename(NAME, old_name)
    run.rename(tmp_name, NAME)
    run.sync()
    run.remove(old_name)
    return run / NAME


def find(run_dir: Path) -> Path | None:
    """The newest complete checkpoint; after a crash between the two renames that is `checkpoint.old`."""
    for name in (NAME, f"{NAME}.old"):
        path = run_dir / name
        if (path / "meta.json").exists():
            return path
    return None


def _numpy_globals() -> list[Any]:
    """What pickled numeric numpy arrays and scalars need: their constructors and dtypes, never object dtype."""
    try:
        from numpy._core import multiarray
    except ImportError:  # numpy 1.x
        from numpy.core import multiarray
    kinds = ("Bool", "Int8", "Int16", "Int32", "Int64", "UInt8", "UInt16", "UInt32", "UInt64", "Float16",
             "Float32", "Float64")
    return [multiarray._reconstruct, multiarray.scalar, np.ndarray, np.dtype, bytes,  # bytes: how b"" pickles
            *(getattr(np.dtypes, f"{kind}DType") for kind in kinds)]


def load_data(path: Path) -> Any:
    """torch.load of a file this project wrote, as data only: a file holding any other object, or claiming more
    memory than it holds, is refused in one line, and nothing in it runs."""
    import pickle

    import torch

    path = Path(path)
    try:
        with open_regular(path, "checkpoint file") as f, torch.serialization.safe_globals(_numpy_globals()):
            torch_file.check(f, path)
            f.seek(0)
            return torch.load(f, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as exc:
        import re

        found = re.search(r"GLOBAL (\S+)|got <class '([^']+)'>", str(exc))
        if found is None:
            raise  # a damaged file, not a foreign object: load() calls it unreadable
        what = next(g for g in found.groups() if g)
        raise DrqPrefError(f"{path} holds {what}, which is not data (tensors, arrays, numbers, strings): refused "
                           f"unread, nothing in it was run") from None


def load(run_dir: Path) -> tuple[dict[str, Any], dict[str, np.ndarray], dict[str, Any]]:
    path = find(run_dir)
    if path is None:
        raise DrqPrefError(f"no checkpoint to resume from in {run_dir} (expected {run_dir / NAME}/meta.json)")
    return load_at(path)


def load_at(path: Path, arrays: bool = True) -> tuple[dict[str, Any], dict[str, np.ndarray], dict[str, Any]]:
    """The checkpoint in folder `path`: its state, its arrays (unless `arrays` is false: a replay buffer's
    frames can run to gigabytes that an evaluation does not need) and its meta, each checked, and migrated to
    this version's format (`checkpoint_format.py`)."""
    meta = read_meta(path)
    regular_files(path)
    try:
        state = load_data(path / "state.pt")
        arrays = {p.stem: _read_npy(p) for p in sorted(path.glob("*.npy"))} if arrays else {}
    except DrqPrefError:
        raise
    except Exception as exc:
        raise DrqPrefError(f"checkpoint {path} is unreadable ({type(exc).__name__}: {_gist(exc)}); it may be "
                           f"corrupted") from None
    if not isinstance(state, dict):
        raise DrqPrefError(f"checkpoint {path} holds a {type(state).__name__}, not a run's state: refused")
    return migrate(state, arrays if arrays else None, meta, str(path)), arrays, meta


def regular_files(path: Path) -> None:
    """Every entry of the checkpoint folder a regular file, seen without following links: a FIFO would hang its
    reader, a link would read what it points at."""
    import stat

    odd = next((p for p in sorted(path.iterdir()) if not stat.S_ISREG(p.lstat().st_mode)), None)
    if odd is not None:
        raise DrqPrefError(f"checkpoint {path} holds {odd.name}, which is not a regular file (a link, FIFO, folder "
                           f"or device): refused unread")


def _read_npy(path: Path) -> np.ndarray:
    check_npy_file(path, f"checkpoint array {path}")
    return np.load(path, allow_pickle=False)


def _gist(exc: Exception) -> str:
    """One line of an exception whose text may run to a paragraph (torch's unpickler explains itself at length)."""
    lines = [line.strip() for line in str(exc).splitlines() if line.strip()]
    telling = [line for line in lines if not line.startswith(("Check the documentation", "Please file", "("))]
    return (telling[-1] if len(lines) > 1 and telling else (lines[0] if lines else type(exc).__name__))[:200]


def read_meta(path: Path) -> dict[str, Any]:
    """A checkpoint's meta.json (frame, step, what run it is), checked: a damaged one is one line."""
    try:
        meta = read_json(path / "meta.json", regular=True)
    except DrqPrefError as exc:
        raise DrqPrefError(f"checkpoint {path} is unreadable ({exc}); it may be corrupted") from None
    if not isinstance(meta, dict) or type(meta.get("frame")) is not int or meta["frame"] < 0:
        raise DrqPrefError(f"checkpoint {path}/meta.json has no frame count (got {str(meta)[:80]}); it may be corrupted")
    return meta
