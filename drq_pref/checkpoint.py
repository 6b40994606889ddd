"""Atomic checkpoints: a run directory holds `checkpoint/` (whole) or nothing, never a half-written one.

Small state goes through torch.save; large arrays (replay frames) as .npy files beside it, so loading
them is a plain read. A write goes to `checkpoint.tmp/` and is swapped in by renames.
"""
from __future__ import annotations

import json
import os
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import torch

from drq_pref.errors import DrqPrefError

NAME = "checkpoint"


def _fsync_dir(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def save(run_dir: Path, state: dict[str, Any], arrays: dict[str, np.ndarray], meta: dict[str, Any]) -> Path:
    final, tmp, old = run_dir / NAME, run_dir / f"{NAME}.tmp", run_dir / f"{NAME}.old"
    shutil.rmtree(tmp, ignore_errors=True)
    try:
        tmp.mkdir(parents=True)
        torch.save(state, tmp / "state.pt")
        for name, array in arrays.items():
            np.save(tmp / f"{name}.npy", np.ascontiguousarray(array))
        (tmp / "meta.json").write_text(json.dumps(meta, indent=2) + "\n")  # written last: marks it complete
        for path in tmp.iterdir():
            with open(path, "rb") as f:
                os.fsync(f.fileno())
        _fsync_dir(tmp)
    except BaseException:  # a full disk, an interrupt: the half-written copy goes, the previous one stays
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    if final.exists():
        shutil.rmtree(old, ignore_errors=True)
        final.rename(old)
    tmp.rename(final)
    _fsync_dir(run_dir)
    shutil.rmtree(old, ignore_errors=True)
    return final


def find(run_dir: Path) -> Path | None:
    """The newest complete checkpoint; after a crash between the two renames that is `checkpoint.old`."""
    for name in (NAME, f"{NAME}.old"):
        path = run_dir / name
        if (path / "meta.json").exists():
            return path
    return None


def load(run_dir: Path) -> tuple[dict[str, Any], dict[str, np.ndarray], dict[str, Any]]:
    path = find(run_dir)
    if path is None:
        raise DrqPrefError(f"no checkpoint to resume from in {run_dir} (expected {run_dir / NAME}/meta.json)")
    try:
        meta = json.loads((path / "meta.json").read_text())
        state = torch.load(path / "state.pt", map_location="cpu", weights_only=False)
        arrays = {p.stem: np.load(p) for p in sorted(path.glob("*.npy"))}
    except Exception as exc:
        raise DrqPrefError(f"checkpoint {path} is unreadable ({type(exc).__name__}: {exc}); it may be corrupted") from None
    return state, arrays, meta
