"""The one way drq_pref writes a file: inside a folder held open, never through a link.

A run directory, a sweep or a label store may come from someone else, and a name in it may be a symbolic link
planted to point anywhere the user can write (`eval.csv.tmp -> ~/.bashrc`, `labels -> ~/.ssh`). So a `Folder` is
a directory opened once by descriptor, its last name not followed, and every name below it is reached from that
descriptor (`dir_fd`), never by a path that the kernel would walk again: a sub-folder is opened with O_NOFOLLOW,
a new file is created exclusively with O_NOFOLLOW beside its target and renamed over it, a file appended to is
opened with O_NOFOLLOW (and refused where it has a second name, a hard link), and a link found where something
would be written is refused in one line (a rename would only replace the link, but whoever planted it meant
something, and nothing is left half-done). Swapping a name for a link between the check and the write gains
nothing: the write itself does not follow links.

Writers that only take a path (ffmpeg through imageio, SQLite, TensorBoard) write into a private temporary
folder of their own (`write_by_path`), streamed in afterwards, or are handed a path only after `check_path` has
seen every name they will open there (a database's journal beside it included).
"""
from __future__ import annotations

import errno
import os
import secrets
import shutil
import stat
import tempfile
from contextlib import contextmanager
from pathlib import Path
from typing import BinaryIO, Callable, Iterable, Iterator

from drq_pref.foundations.errors import DrqPrefError

_CLOEXEC = getattr(os, "O_CLOEXEC", 0)
_NOFOLLOW = os.O_NOFOLLOW
_DIR = os.O_RDONLY | os.O_DIRECTORY | _NOFOLLOW | _CLOEXEC
COPY_BLOCK = 1 << 22


def _refused_link(path: Path) -> DrqPrefError:
    return DrqPrefError(f"{path} is a symbolic link: refused, nothing written through it (a file or folder "
                        f"drq_pref writes is never a link; remove it, or name what it points to)")


class Folder:
    """A directory held open by descriptor: `open` for one a person names, `sub` for a name inside one."""

    def __init__(self, fd: int, path: Path):
        self.fd, self.path = fd, path

    # ------------------------------------------------------------------ opening
    @classmethod
    def open(cls, path: Path | str, create: bool = False, what: str = "folder") -> "Folder":
        """The folder at `path`, made (with its parents) if `create`. The names above the last are walked as the
        system has them (the person typed them); the last is not followed: a handed-over run that is itself a
        link is refused, not written through."""
        path = Path(path)
        if create and not os.path.lexists(path):
            try:
                path.parent.mkdir(parents=True, exist_ok=True)
                os.mkdir(path)
            except FileExistsError:
                pass  # made in the meantime: opened below like any other
            except OSError as exc:
                raise DrqPrefError(f"cannot make {what} {path}: {exc.strerror or exc}") from None
        try:
            return cls(os.open(path, _DIR), path)
        except OSError as exc:
            raise _open_error(exc, path, what) from None

    def sub(self, name: str, create: bool = False, what: str = "folder") -> "Folder":
        """The folder `name` in this one, made if `create`; a link there is refused, never followed."""
        _check_name(name)
        if create:
            try:
                os.mkdir(name, 0o777, dir_fd=self.fd)
            except FileExistsError:
                pass
            except OSError as exc:
                raise DrqPrefError(f"cannot make {what} {self.path / name}: {exc.strerror or exc}") from None
        try:
            return Folder(os.open(name, _DIR, dir_fd=self.fd), self.path / name)
        except OSError as exc:
            raise _open_error(exc, self.path / name, what) from None

    def close(self) -> None:
        if self.fd >= 0:
            os.close(self.fd)
            self.fd = -1

    def __del__(self) -> None:
        try:
            self.close()
        except OSError:
            pass

    def __enter__(self) -> "Folder":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __truediv__(self, name: str) -> Path:
        """The path of `name` here, for messages and for readers (never for a write)."""
        return self.path / name

    # ------------------------------------------------------------------ looking
    def kind(self, name: str) -> str | None:
        """'file', 'folder', 'link' or 'other' (a FIFO, socket, device) for what `name` is here, not following a
        link; None where nothing is."""
        _check_name(name)
        try:
            mode = os.stat(name, dir_fd=self.fd, follow_symlinks=False).st_mode
        except FileNotFoundError:
            return None
        return ("link" if stat.S_ISLNK(mode) else "file" if stat.S_ISREG(mode) else
                "folder" if stat.S_ISDIR(mode) else "other")

    def exists(self, name: str) -> bool:
        """Anything at `name`, a dangling link included (Path.exists says False for one)."""
        return self.kind(name) is not None

    def names(self) -> list[str]:
        return sorted(os.listdir(self.fd))

    def expect(self, name: str, kind: str = "file") -> bool:
        """True where `name` is a `kind` here, False where nothing is; anything else (a link above all) is
        refused in one line before anything is written there."""
        found = self.kind(name)
        if found == "link":
            raise _refused_link(self.path / name)
        if found not in (None, kind):
            raise DrqPrefError(f"{self.path / name} is a {found}, not a {kind}: refused, nothing written there")
        return found is not None

    # ------------------------------------------------------------------ writing
    @contextmanager
    def writing(self, name: str, mode: int | None = None) -> Iterator[BinaryIO]:
        """A binary file to write `name` through: created beside it exclusively, on disk, then renamed over it,
        so that a kill half-way leaves the old file or the new one, never half of either. `mode`: its
        permissions from its creation on (0o600 for one holding a secret)."""
        self.expect(name)
        tmp = f".{name}.{secrets.token_hex(4)}.tmp"
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | _NOFOLLOW | _CLOEXEC,
                     0o666 if mode is None else mode, dir_fd=self.fd)
        try:
            with os.fdopen(fd, "wb") as f:
                if mode is not None:
                    os.fchmod(f.fileno(), mode)  # the umask would otherwise loosen nothing but may tighten
                yield f
                f.flush()
                os.fsync(f.fileno())
            self.expect(name)
            os.replace(tmp, name, src_dir_fd=self.fd, dst_dir_fd=self.fd)
        except OSError as exc:
            _unlink_quietly(tmp, self.fd)
            if exc.filename is None:  # a full disk while writing: say which file it was
                raise OSError(exc.errno, exc.strerror, str(self.path / name)) from None
            raise
        except BaseException:
            _unlink_quietly(tmp, self.fd)
            raise
        self.sync()

    def write(self, name: str, data: bytes | str, mode: int | None = None) -> None:
        """`data` (text as UTF-8) as the whole of `name`, atomically (`writing`)."""
        with self.writing(name, mode) as f:
            f.write(data.encode("utf-8") if isinstance(data, str) else data)

    def write_new(self, stem: str, suffix: str, data: bytes | Path, numbered: bool = True) -> str:
        """`data` (bytes, or a file of ours to stream) under `stem+suffix`, or stem_2, stem_3, ... where an earlier
        file (or a link) holds the name: never overwriting, the name taken atomically. Returns the name. Not
        `numbered`: a name already taken is refused in one line (a file the person named)."""
        tmp = f".{stem}{suffix}.{secrets.token_hex(4)}.tmp"
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | _NOFOLLOW | _CLOEXEC, 0o666, dir_fd=self.fd)
        try:
            with os.fdopen(fd, "wb") as f:
                _copy_into(f, data)
                os.fsync(f.fileno())
            for k in range(1, 10_000):
                name = f"{stem}{suffix}" if k == 1 else f"{stem}_{k}{suffix}"
                try:  # a hard link fails where anything, a dangling link included, holds the name
                    os.link(tmp, name, src_dir_fd=self.fd, dst_dir_fd=self.fd, follow_symlinks=False)
                    break
                except FileExistsError:
                    if self.kind(name) == "link":
                        raise _refused_link(self.path / name) from None
                    if not numbered:
                        raise DrqPrefError(f"{self.path / name} exists; choose another name (nothing was "
                                           f"overwritten)") from None
                    continue
            else:
                raise DrqPrefError(f"{self.path} holds {stem}{suffix} up to {stem}_9999{suffix}: clear some away")
        finally:
            _unlink_quietly(tmp, self.fd)
        self.sync()
        return name

    def make(self, name: str, mode: int = 0o666) -> bool:
        """`name` made here, empty, where nothing is (exclusively, never through a link), with `mode` from its
        creation on; True where this call made it, False where a regular file was there already."""
        if self.expect(name):
            return False
        try:
            os.close(os.open(name, os.O_WRONLY | os.O_CREAT | os.O_EXCL | _NOFOLLOW | _CLOEXEC, mode,
                             dir_fd=self.fd))
        except FileExistsError:  # made in the meantime (by another process of the run's): kept as it is
            self.expect(name)
            return False
        return True

    def append(self, name: str) -> BinaryIO:
        """`name` opened for appending (made if missing), never through a link; a regular file only."""
        return self._open(name, os.O_WRONLY | os.O_APPEND | os.O_CREAT, "ab")

    def open_locked_file(self, name: str) -> BinaryIO:
        """`name` opened to read and write (made if missing), for a lock file: never through a link."""
        return self._open(name, os.O_RDWR | os.O_CREAT, "r+b")

    def open_read(self, name: str) -> BinaryIO:
        """The regular file `name` opened for reading (a link, FIFO or device refused unread)."""
        return self._open(name, os.O_RDONLY | os.O_NONBLOCK, "rb")

    def read_bytes(self, name: str, limit: int) -> bytes:
        """At most `limit` bytes of the regular file `name` (a link, FIFO or device refused unread)."""
        with self.open_read(name) as f:
            data = f.read(limit + 1)
        if len(data) > limit:
            raise DrqPrefError(f"{self.path / name} is larger than the {limit:,} bytes it may have: refused unread")
        return data

    def _open(self, name: str, flags: int, how: str) -> BinaryIO:
        if self.expect(name) is False and not flags & os.O_CREAT:
            raise DrqPrefError(f"{self.path / name} is missing")
        try:
            fd = os.open(name, flags | _NOFOLLOW | _CLOEXEC, 0o666, dir_fd=self.fd)
        except OSError as exc:
            if exc.errno == errno.ELOOP:
                raise _refused_link(self.path / name) from None
            raise
        try:
            found = os.fstat(fd)
            if not stat.S_ISREG(found.st_mode):
                raise DrqPrefError(f"{self.path / name} is not a regular file: refused, nothing written there")
            if flags & (os.O_WRONLY | os.O_RDWR) and found.st_nlink > 1:
                raise _hard_link(self.path / name)
            os.set_blocking(fd, True)
            return os.fdopen(fd, how)
        except BaseException:
            os.close(fd)
            raise

    def write_by_path(self, name: str, make: Callable[[Path], None], new: bool = False) -> str:
        """`name` written by `make(path)`, a writer that only takes a path (ffmpeg): it writes into a fresh folder
        of this process's own, outside anything handed over, and what it wrote becomes `name` here, atomically,
        once it is done. `new`: never over an earlier file (`write_new`'s stem_2, stem_3, ...). Returns the name."""
        _check_name(name)
        with tempfile.TemporaryDirectory(prefix="drq_pref_") as private:
            path = Path(private) / name
            make(path)
            if new:
                stem, dot, suffix = name.rpartition(".")
                return self.write_new(stem, dot + suffix, path) if dot else self.write_new(name, "", path)
            with self.writing(name) as f:
                _copy_into(f, path)
        return name

    def check_path(self, name: str, beside: Iterable[str] = ()) -> Path:
        """The path of `name` here for a library that opens it by path (SQLite), once `name` and the files it
        makes `beside` (a journal, `name + suffix`) are seen to be regular files or absent, never links. Another
        process swapping one for a link afterwards is not caught: such a folder is the user's own."""
        for each in (name, *(name + suffix for suffix in beside)):
            if self.expect(each) and os.stat(each, dir_fd=self.fd, follow_symlinks=False).st_nlink > 1:
                raise _hard_link(self.path / each)
        return self.path / name

    # ------------------------------------------------------------------ folders and names
    def make_fresh(self, name: str) -> "Folder":
        """An empty folder `name` here, made now (whatever was left at that name by a crash, removed first)."""
        self.remove(name)
        return self.sub(name, create=True)

    def remove(self, name: str) -> None:
        """Whatever `name` is here, gone (a folder with all it holds; a link itself, never what it points to)."""
        found = self.kind(name)
        if found == "folder":
            shutil.rmtree(name, dir_fd=self.fd)
        elif found is not None:
            os.unlink(name, dir_fd=self.fd)

    def rename(self, old: str, new: str) -> None:
        """`old` renamed to `new` within this folder; a link at `new` is refused."""
        _check_name(old)
        self.expect(new, "folder" if self.kind(old) == "folder" else "file")
        os.replace(old, new, src_dir_fd=self.fd, dst_dir_fd=self.fd)

    def move_into(self, name: str, other: "Folder") -> None:
        """`name` (whatever it is, a link moved as a link) moved into `other`, a folder on the same disk."""
        _check_name(name)
        if other.exists(name):
            raise DrqPrefError(f"{other / name} exists: refused, nothing moved over it")
        os.rename(name, name, src_dir_fd=self.fd, dst_dir_fd=other.fd)

    def sync(self) -> None:
        """This folder's entries (new names, renames) on disk, not only its files."""
        os.fsync(self.fd)

    def sync_files(self) -> None:
        """Every file here, then the folder's entries, on disk: a checkpoint or a dataset is whole before it is
        renamed into place."""
        for name in self.names():
            if self.kind(name) == "file":
                fd = os.open(name, os.O_RDONLY | _NOFOLLOW | _CLOEXEC, dir_fd=self.fd)
                try:
                    os.fsync(fd)
                finally:
                    os.close(fd)
        self.sync()


def _hard_link(path: Path) -> DrqPrefError:
    return DrqPrefError(f"{path} has another name (a hard link): refused, nothing written to it (what is written "
                        f"there would change the other file too)")


def _check_name(name: str) -> None:
    if not name or name in (".", "..") or "/" in name or "\0" in name:
        raise ValueError(f"{name!r} is not one name in a folder")


def _open_error(exc: OSError, path: Path, what: str) -> DrqPrefError:
    if exc.errno == errno.ELOOP or os.path.islink(path):
        return _refused_link(path)
    if exc.errno == errno.ENOTDIR:
        return DrqPrefError(f"{what} {path} is not a folder: refused, nothing written there")
    if exc.errno == errno.ENOENT:
        return DrqPrefError(f"{what} {path} does not exist")
    return DrqPrefError(f"cannot open {what} {path}: {exc.strerror or exc}")


def _unlink_quietly(name: str, dir_fd: int) -> None:
    try:
        os.unlink(name, dir_fd=dir_fd)
    except OSError:
        pass


def _copy_into(f: BinaryIO, data: bytes | Path) -> None:
    if isinstance(data, (bytes, bytearray, memoryview)):
        f.write(data)
        return
    with open(data, "rb") as source:  # our own private file
        while block := source.read(COPY_BLOCK):
            f.write(block)
