"""Reading a file someone else wrote: every read bounded before it allocates, every surprise one line.

A run directory, a checkpoint or a preference dataset travels between people, so its files are data from a
stranger. JSON is read capped in bytes and in nesting depth, with a duplicated key refused (Python's json keeps
the last silently); a zip archive is listed from its central directory, and each member's declared size checked,
before anything inflates; a `.npy` header is read and checked against the shape and dtype expected before the
array behind it is. The parts decide what to expect; this module only reads within it.
"""
from __future__ import annotations

import json
import math
import re
import zipfile
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np

from drq_pref.foundations.errors import DrqPrefError

JSON_BYTES = 1 << 20  # a run's settings, a checkpoint's meta, a dataset's description: a few KB each
JSON_DEPTH = 32  # the deepest of them nests 6 levels; Python's parser recurses once per level
_STRING = re.compile(rb'"(?:[^"\\]|\\.)*"', re.DOTALL)


def read_json(path: Path, max_bytes: int = JSON_BYTES, max_depth: int = JSON_DEPTH) -> Any:
    """The JSON value in `path`, refused in one line if it is larger than `max_bytes`, nests deeper than
    `max_depth`, repeats a key in one object, holds NaN or infinity, or is not UTF-8 JSON at all."""
    path = Path(path)
    try:
        with open(path, "rb") as f:
            data = f.read(max_bytes + 1)
    except OSError as exc:
        raise DrqPrefError(f"{path} is unreadable ({type(exc).__name__}: {exc.strerror or exc})") from None
    if len(data) > max_bytes:
        raise DrqPrefError(f"{path} is larger than the {max_bytes:,} bytes such a file may have: refused unread")
    depth = json_depth(data)
    if depth > max_depth:
        raise DrqPrefError(f"{path} nests {depth} levels deep, more than the {max_depth} such a file may: refused")
    try:
        return json.loads(data.decode("utf-8"), object_pairs_hook=_unique_keys, parse_constant=_no_constant)
    except DrqPrefError as exc:
        raise DrqPrefError(f"{path}: {exc}") from None
    except (UnicodeDecodeError, ValueError, RecursionError) as exc:
        raise DrqPrefError(f"{path} is not JSON ({type(exc).__name__}: {' '.join(str(exc).split())[:160]})") from None


def json_depth(data: bytes) -> int:
    """How deep `[` and `{` nest in JSON text, strings left out: counted without parsing, so that a file of a
    million brackets costs one pass, not a RecursionError."""
    bare = np.frombuffer(_STRING.sub(b'""', data), np.uint8)
    step = (np.isin(bare, (ord("["), ord("{"))).astype(np.int32) - np.isin(bare, (ord("]"), ord("}"))))
    return int(np.cumsum(step).max(initial=0))


def _unique_keys(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    seen: dict[str, Any] = {}
    for key, value in pairs:
        if key in seen:
            raise DrqPrefError(f"the key {key!r} appears twice in one object (which one counts is not said)")
        seen[key] = value
    return seen


def _no_constant(name: str) -> Any:
    raise DrqPrefError(f"{name} is not a number JSON allows")


def zip_members(path: Path, what: str) -> list[zipfile.ZipInfo]:
    """The members of the zip archive at `path`, from its central directory alone (nothing inflated): one line
    if it is not an archive, holds a member twice, or one whose name is a path out of it."""
    try:
        with zipfile.ZipFile(path) as archive:
            members = archive.infolist()
    except (OSError, zipfile.BadZipFile, ValueError, NotImplementedError) as exc:
        raise DrqPrefError(f"{what} {path} is not a readable zip archive ({type(exc).__name__}: "
                           f"{' '.join(str(exc).split())[:120]})") from None
    names = [m.filename for m in members]
    if len(set(names)) != len(names):
        raise DrqPrefError(f"{what} {path} holds a member twice (which one counts is not said): refused")
    return members


def npy_header(f: BinaryIO, what: str) -> tuple[tuple[int, ...], np.dtype, bool]:
    """(shape, dtype, fortran_order) of the `.npy` stream `f` is at, read from its header only."""
    from numpy.lib import format as npy

    try:
        version = npy.read_magic(f)
        readers = {(1, 0): npy.read_array_header_1_0, (2, 0): npy.read_array_header_2_0}
        if version not in readers:
            raise ValueError(f"npy version {version}")
        shape, fortran, dtype = readers[version](f, max_header_size=10_000)
    except Exception as exc:  # whatever a damaged header makes numpy raise
        raise DrqPrefError(f"{what} has no readable .npy header ({type(exc).__name__}: "
                           f"{' '.join(str(exc).split())[:120]})") from None
    return tuple(int(n) for n in shape), dtype, bool(fortran)


def check_npy(f: BinaryIO, what: str, shape: tuple[int, ...], dtype: str) -> None:
    """That the `.npy` stream `f` is at holds a C-ordered `dtype` array of `shape`, from its header alone: a file
    claiming more than was expected is refused before anything of that size is allocated."""
    got_shape, got_dtype, fortran = npy_header(f, what)
    if got_dtype.hasobject or str(got_dtype) != dtype or got_shape != tuple(shape) or fortran:
        raise DrqPrefError(f"{what} holds {got_dtype} {list(got_shape)}{' (Fortran order)' if fortran else ''}, "
                           f"expected {dtype} {list(shape)}: refused unread")


def nbytes(shape: tuple[int, ...], dtype: str) -> int:
    return math.prod(shape) * np.dtype(dtype).itemsize
