"""A `torch.save` file looked at before torch reads it: what a checkpoint from elsewhere may hold.

torch's weights-only unpickler refuses globals it does not allow, but the ones it allows can still be called
with a stranger's arguments: `bytes(1 << 36)`, a numpy array of object dtype and 10⁹ elements, a tensor whose
size runs past its storage (stride 0: one float "expanded" to gigabytes the first time anything copies it), a
deflated record that inflates without bound. So the archive is checked first (every record stored, as
`torch.save` writes them, and all of them within the file), then its pickle is run with every global standing
in for itself (`_Stand`): nothing in it runs, and every call it would make is seen. Only the calls a checkpoint
of this project makes are allowed, each with the arguments it makes them with (`ALLOWED`).
"""
from __future__ import annotations

import math
import pickle
import re
import zipfile
from pathlib import Path
from typing import Any, BinaryIO, Callable

from drq_pref.foundations.errors import DrqPrefError
from drq_pref.foundations.untrusted import zip_members

STORAGE_BYTES = {"Float": 4, "Double": 8, "Half": 2, "BFloat16": 2, "Long": 8, "Int": 4, "Short": 2, "Char": 1,
                 "Byte": 1, "Bool": 1, "ComplexFloat": 8, "ComplexDouble": 16}
NUMERIC_CODE = re.compile(r"[<>|=]?(b1|\?|[iu][1248]|f[248]|c(8|16))")  # numpy's dtype codes of numbers


class _Stand:
    """What a global (or the result of calling one) stands for while a pickle is only looked at."""

    def __init__(self, name: str, calls: list[tuple[str, tuple[Any, ...]]], numel: int | None = None):
        self.name, self.calls, self.numel = name, calls, numel

    def __call__(self, *args: Any) -> "_Stand":
        self.calls.append((self.name, args))
        return _Stand(f"{self.name}()", self.calls)

    def __setstate__(self, state: Any) -> None:  # BUILD: numpy checks a state's bytes against its shape itself
        pass

    def __setitem__(self, key: Any, value: Any) -> None:  # SETITEM(S) into an OrderedDict's stand-in
        pass


def _tensor(args: tuple[Any, ...]) -> bool:
    """_rebuild_tensor_v2(storage, offset, size, stride, ...): a tensor that lies within its storage and has no
    more elements than it (stride 0 would "expand" one float to gigabytes the first time anything copies it)."""
    storage, offset, size, stride = args[:4]
    if not isinstance(storage, _Stand) or storage.numel is None or type(offset) is not int or offset < 0 or \
            not _ints(size) or not _ints(stride) or len(size) != len(stride):
        return False
    elements = math.prod(size)
    reach = offset + sum((n - 1) * s for n, s in zip(size, stride)) + 1 if elements else 0
    return elements <= storage.numel and reach <= storage.numel


def _ints(values: Any) -> bool:
    return isinstance(values, tuple) and all(type(v) is int and v >= 0 for v in values)


ALLOWED: dict[str, Callable[[tuple[Any, ...]], bool]] = {
    "collections.OrderedDict": lambda args: args == (),
    "torch._utils._rebuild_tensor_v2": _tensor,
    "_codecs.encode": lambda args: len(args) == 2 and isinstance(args[0], str) and args[1] == "latin1",
    "numpy._core.multiarray._reconstruct": lambda args: len(args) == 3 and args[1] == (0,),
    "numpy.core.multiarray._reconstruct": lambda args: len(args) == 3 and args[1] == (0,),
    "numpy._core.multiarray.scalar": lambda args: len(args) == 2,
    "numpy.core.multiarray.scalar": lambda args: len(args) == 2,
    "numpy.dtype": lambda args: bool(args) and isinstance(args[0], str) and NUMERIC_CODE.fullmatch(args[0]),
    "builtins.bytes": lambda args: args == (),  # how b"" pickles; bytes(n) would allocate n bytes
    "__builtin__.bytes": lambda args: args == (),
}


def check(f: BinaryIO, path: Path) -> int:
    """The bytes the tensors of the `torch.save` file `f` (at `path`) hold, refused in one line unless it is an
    archive of stored records within the file, whose pickle makes only the calls `ALLOWED` takes, with their
    arguments, and whose storages fit in the file."""
    f.seek(0, 2)
    size = f.tell()
    f.seek(0)
    members = zip_members(path, "checkpoint file", f)
    packed = [m.filename for m in members if m.compress_type != zipfile.ZIP_STORED]
    if packed or sum(m.file_size for m in members) > size:
        raise DrqPrefError(f"{path} holds compressed records ({', '.join(packed[:2]) or 'larger than the file'}), "
                           f"which torch.save never writes: refused unread")
    pickles = [m for m in members if m.filename.endswith("/data.pkl")]
    if len(pickles) != 1:
        raise DrqPrefError(f"{path} is not a file torch.save wrote (no single data.pkl): refused unread")
    calls, storages = _look(f, pickles[0], path)
    refused = next(((name, args) for name, args in calls if not ALLOWED.get(name, lambda a: False)(args)), None)
    if refused is not None:
        shown = ", ".join(a.name if isinstance(a, _Stand) else repr(a)[:40] for a in refused[1])[:160]
        raise DrqPrefError(f"{path} calls {refused[0]}({shown}), which a checkpoint of drq_pref never does (it "
                           f"could allocate or build anything): refused unread, nothing in it was run")
    declared = sum(storages.values())
    if declared > size:
        raise DrqPrefError(f"{path} declares {declared:,} bytes of tensors in a file of {size:,} bytes: refused "
                           f"unread")
    return declared


def _look(f: BinaryIO, member: zipfile.ZipInfo, path: Path) -> tuple[list[tuple[str, tuple[Any, ...]]],
                                                                        dict[str, int]]:
    """Every call the pickle would make and every storage's bytes, with nothing run."""
    calls: list[tuple[str, tuple[Any, ...]]] = []
    storages: dict[str, int] = {}

    class Looker(pickle.Unpickler):
        def find_class(self, module: str, name: str) -> _Stand:
            return _Stand(f"{module}.{name}", calls)

        def persistent_load(self, pid: Any) -> _Stand:
            kind, storage, key, _, numel = pid
            itemsize = STORAGE_BYTES.get(storage.name.removeprefix("torch.").removesuffix("Storage"))
            if kind != "storage" or itemsize is None or type(numel) is not int or numel < 0:
                raise ValueError(f"storage {pid!r}"[:80])
            storages[str(key)] = numel * itemsize
            return _Stand("storage", calls, numel)

    f.seek(0)
    with zipfile.ZipFile(f) as archive, archive.open(member) as data:
        try:
            Looker(data).load()
        except Exception as exc:  # whatever a malformed pickle raises: nothing ran, nothing is trusted
            raise DrqPrefError(f"{path} is not data this project wrote ({type(exc).__name__}: "
                               f"{' '.join(str(exc).split())[:120]}): refused unread") from None
    return calls, storages
