"""Reading a file someone else wrote: every read bounded before it allocates, every surprise one line.

A run directory, a checkpoint or a preference dataset travels between people, so its files are data from a
stranger. JSON and YAML are read capped in bytes and in nesting depth (JSON with a duplicated key refused:
Python's json keeps the last silently; YAML with safe tags only and no aliases); a zip archive is listed from its
central directory, and each member's declared size checked, before anything inflates; a `.npy` header is read and
checked against the shape and dtype expected before the array behind it is. The parts decide what to expect; this module only reads within it.
"""
from __future__ import annotations

import errno
import json
import math
import os
import re
import stat
import zipfile
import zlib
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np

from drq_pref.foundations.errors import DrqPrefError

JSON_BYTES = 1 << 20  # a run's settings, a checkpoint's meta, a dataset's description: a few KB each
JSON_DEPTH = 32  # the deepest of them nests 6 levels; Python's parser recurses once per level
YAML_BYTES = 1 << 20  # Hydra's multirun.yaml: a sweep's whole config, some 20 KB
YAML_DEPTH = 32  # the same nests 6 levels; Python's composer recurses once per level
READ_BLOCK = 1 << 22  # an array is read in blocks of 4 MiB: a stream never holds more than one in flight
NPY_HEADER_BYTES = 10_012  # magic, version, length and the 10,000 bytes npy_header reads at most
_STRING = re.compile(rb'"(?:[^"\\]|\\.)*"', re.DOTALL)


def read_json(path: Path, max_bytes: int = JSON_BYTES, max_depth: int = JSON_DEPTH, regular: bool = True) -> Any:
    """The JSON value in `path`, refused in one line if it is larger than `max_bytes`, nests deeper than
    `max_depth`, repeats a key in one object, holds a number that is not finite (NaN, Infinity, 1e999), or is
    not UTF-8 JSON at all; with `regular`, also a link, FIFO or device (`open_regular`)."""
    path = Path(path)
    data = read_capped(path, max_bytes, regular)
    _check_depth(path, json_depth(data), max_depth)
    try:
        return json.loads(data.decode("utf-8"), object_pairs_hook=_unique_keys, parse_constant=_no_constant,
                          parse_float=_finite)
    except DrqPrefError as exc:
        raise DrqPrefError(f"{path}: {exc}") from None
    except (UnicodeDecodeError, ValueError, RecursionError) as exc:
        raise DrqPrefError(f"{path} is not JSON ({type(exc).__name__}: {' '.join(str(exc).split())[:160]})") from None


def read_yaml(path: Path, max_bytes: int = YAML_BYTES, max_depth: int = YAML_DEPTH) -> Any:
    """The YAML value in the regular file `path`, read as read_json reads JSON: refused in one line if it is a
    link, FIFO or device, larger than `max_bytes`, nests deeper than `max_depth` (counted on the parser's events
    before a node is built: the composer recurses once per level, and 200,000 `[` were a RecursionError), uses an
    alias (`*name`: a few bytes of them stand for an exponentially large tree), or is not UTF-8 YAML. Only YAML's
    safe tags are built: nothing the file names is imported or called."""
    import yaml

    path = Path(path)
    data = read_capped(path, max_bytes, True)
    loader = getattr(yaml, "CSafeLoader", yaml.SafeLoader)  # libyaml where PyYAML has it: 10 times faster
    try:
        text = data.decode("utf-8")
        _check_depth(path, yaml_depth(path, text, loader, max_depth), max_depth, at_least=True)
        return yaml.load(text, Loader=loader)
    except (UnicodeDecodeError, yaml.YAMLError, ValueError, OverflowError, RecursionError) as exc:
        raise DrqPrefError(f"{path} is not YAML ({type(exc).__name__}: {' '.join(str(exc).split())[:160]})") from None


def read_capped(path: Path, max_bytes: int, regular: bool = True) -> bytes:
    """The bytes of `path`, refused in one line past `max_bytes` (read no further than one byte past them); with
    `regular`, opened only as a regular file of its own (`open_regular`)."""
    try:
        with (open_regular(path, "file") if regular else open(path, "rb")) as f:
            data = f.read(max_bytes + 1)
    except OSError as exc:
        raise DrqPrefError(f"{path} is unreadable ({type(exc).__name__}: {exc.strerror or exc})") from None
    if len(data) > max_bytes:
        raise DrqPrefError(f"{path} is larger than the {max_bytes:,} bytes such a file may have: refused unread")
    return data


def _check_depth(path: Path, depth: int, max_depth: int, at_least: bool = False) -> None:
    if depth > max_depth:
        raise DrqPrefError(f"{path} nests {'at least ' if at_least else ''}{depth} levels deep, more than the "
                           f"{max_depth} such a file may: refused")


def yaml_depth(path: Path, text: str, loader: type, stop_past: int) -> int:
    """How deep sequences and mappings nest in YAML `text` (read from `path`), from the parser's events (a state
    machine: no frame per level), counting stopped once past `stop_past`; an alias is refused on sight."""
    import yaml

    depth = deepest = 0
    for event in yaml.parse(text, Loader=loader):
        if isinstance(event, yaml.CollectionStartEvent):
            depth += 1
            deepest = max(deepest, depth)
            if deepest > stop_past:
                break
        elif isinstance(event, yaml.CollectionEndEvent):
            depth -= 1
        elif isinstance(event, yaml.AliasEvent):
            raise DrqPrefError(f"{path} uses an alias (*{str(event.anchor)[:40]}): refused (a few bytes of "
                               f"them can stand for a tree of any size)")
    return deepest


def json_depth(data: bytes) -> int:
    """How deep `[` and `{` nest in JSON text, strings left out: counted without parsing, so that a file of a
    million brackets costs one pass, not a RecursionError."""
    return bracket_depth(data, _STRING, b"[{", b"]}")


def bracket_depth(data: bytes, strings: re.Pattern[bytes], opens: bytes, closes: bytes) -> int:
    """How deep the brackets `opens` (closed by `closes`) nest in `data`, what `strings` matches left out: one
    vectorised pass over the bytes, whatever the depth."""
    bare = np.frombuffer(strings.sub(b'""', data), np.uint8)
    step = np.isin(bare, list(opens)).astype(np.int32) - np.isin(bare, list(closes))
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


def _finite(text: str) -> float:
    value = float(text)
    if not math.isfinite(value):
        raise DrqPrefError(f"{text[:40]} is not a finite number")
    return value


def zip_members(path: Path, what: str, f: BinaryIO | None = None) -> list[zipfile.ZipInfo]:
    """The members of the zip archive at `path` (read from `f` where it is open already), from its central
    directory alone (nothing inflated): one line if it is not an archive or holds a member twice."""
    try:
        with zipfile.ZipFile(path if f is None else f) as archive:
            members = archive.infolist()
    except (OSError, zipfile.BadZipFile, ValueError, NotImplementedError) as exc:
        raise DrqPrefError(f"{what} {path} is unreadable, not a zip archive ({type(exc).__name__}: "
                           f"{' '.join(str(exc).split())[:120]}); it may be damaged") from None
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


def check_npy_file(path: Path, what: str) -> tuple[tuple[int, ...], np.dtype]:
    """(shape, dtype) of the `.npy` file at `path`, from its header, refused unless its data is exactly what is
    left of the file: a header claiming terabytes over a few bytes is refused before numpy allocates them."""
    with open_regular(path, what) as f:
        shape, dtype, _ = npy_header(f, what)
        offset = f.tell()
        size = os.fstat(f.fileno()).st_size
    if dtype.hasobject or offset + math.prod(shape) * dtype.itemsize != size:
        raise DrqPrefError(f"{what} declares {dtype} {list(shape)} in a file of {size:,} bytes: refused unread")
    return shape, dtype


def open_regular(path: Path, what: str) -> BinaryIO:
    """`path` opened for reading if it is a regular file of its own: a symbolic link is refused, not followed
    (O_NOFOLLOW: a link to /dev/zero or out of the folder reads nothing), and a folder, FIFO or device is refused
    before a byte is read (opened without blocking, so a FIFO with no writer cannot hang the reader)."""
    flags = os.O_RDONLY | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_CLOEXEC", 0)
    try:
        fd = os.open(path, flags)
    except FileNotFoundError:
        raise DrqPrefError(f"{what} {path} is missing") from None
    except OSError as exc:
        if exc.errno == errno.ELOOP or os.path.islink(path):
            raise DrqPrefError(f"{what} {path} is a symbolic link: refused, not followed") from None
        raise DrqPrefError(f"{what} {path} is unreadable ({type(exc).__name__}: {exc.strerror or exc})") from None
    try:
        if not stat.S_ISREG(os.fstat(fd).st_mode):
            raise DrqPrefError(f"{what} {path} is not a regular file (a folder, FIFO or device): refused unread")
        os.set_blocking(fd, True)
        return os.fdopen(fd, "rb")
    except BaseException:
        os.close(fd)
        raise


def read_npy(f: BinaryIO, what: str, shape: tuple[int, ...], dtype: str, size: int) -> np.ndarray:
    """The C-ordered `dtype` array of `shape` that the `.npy` stream `f` holds, `size` bytes in all (the file's,
    or a zip member's declared size): its header is checked first, then exactly the array's bytes are read, in
    blocks, into the one array allocated for them. A stream longer or shorter than header + data is refused."""
    check_npy(f, what, shape, dtype)
    expected = nbytes(shape, dtype)
    data = size - f.tell()
    if data != expected:
        raise DrqPrefError(f"{what} holds {data:,} bytes after its header; {dtype} {list(shape)} is {expected:,}: "
                           f"refused unread")
    array = np.empty(shape, dtype)
    flat = array.reshape(-1).view(np.uint8)
    got = 0
    try:
        while got < expected:
            block = f.read(min(expected - got, READ_BLOCK))
            if not block:
                raise DrqPrefError(f"{what} ends after {got:,} of its {expected:,} bytes of data: truncated")
            flat[got:got + len(block)] = np.frombuffer(block, np.uint8)
            got += len(block)
        if f.read(1):
            raise DrqPrefError(f"{what} goes on past the {expected:,} bytes of data its header says: refused")
    except (OSError, EOFError, zipfile.BadZipFile, zlib.error, ValueError) as exc:  # a bad CRC, a broken stream
        raise DrqPrefError(f"{what} is unreadable past its header ({type(exc).__name__}: "
                           f"{' '.join(str(exc).split())[:120]})") from None
    return array


def read_npy_member(f: BinaryIO, path: Path, what: str, member: str, shape: tuple[int, ...],
                    dtype: str) -> np.ndarray:
    """The array of `shape` and `dtype` in the zip archive `f` (opened from `path`), which must hold the one
    `.npy` member named `member`, stored or deflated: its size as the central directory declares it is checked
    against the array's before the member is opened, its `.npy` header before the array's bytes are inflated, and
    no more than those bytes are ever inflated (a member whose stream inflates past its declared size is read to
    that size only, and zipfile's CRC check then refuses it)."""
    members = zip_members(path, what)
    if [m.filename for m in members] != [member]:
        names = ", ".join(repr(m.filename[:80]) for m in members[:4]) or "nothing"
        raise DrqPrefError(f"{what} {path} holds {names}{' ...' if len(members) > 4 else ''}, expected the one "
                           f"member {member!r}: refused unread")
    info = members[0]
    if info.compress_type not in (zipfile.ZIP_STORED, zipfile.ZIP_DEFLATED) or info.flag_bits & 0x1:
        raise DrqPrefError(f"{what} {path}: {member} is encrypted or compressed by method {info.compress_type} "
                           f"(np.savez writes stored or deflated members only): refused unread")
    expected = nbytes(shape, dtype)
    if not expected < info.file_size <= expected + NPY_HEADER_BYTES:
        raise DrqPrefError(f"{what} {path}: {member} inflates to {info.file_size:,} bytes; {dtype} {list(shape)} "
                           f"takes {expected:,} and a header: refused uninflated")
    try:
        with zipfile.ZipFile(f) as archive, archive.open(info) as stream:
            return read_npy(stream, f"{what} {path}: {member}", shape, dtype, info.file_size)
    except (OSError, EOFError, zipfile.BadZipFile, zlib.error, ValueError, NotImplementedError) as exc:
        raise DrqPrefError(f"{what} {path} is not a readable zip archive ({type(exc).__name__}: "
                           f"{' '.join(str(exc).split())[:120]})") from None
