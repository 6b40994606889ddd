"""Files that survive a crash: folders whose entries reach the disk, and append-only CSV logs whose rows do.

Shared by every part that writes to a run directory (checkpoints, logs, people's labels and clips)."""
from __future__ import annotations

import csv
import os
from pathlib import Path
from typing import Any, Iterable


def write_atomic(path: Path, data: bytes, mode: int | None = None) -> None:
    """`data` as the whole of `path`: written beside it, on disk, then renamed over it, so that a kill or a power
    cut half-way leaves the old file or the new one, never half of either, and a reader never sees it empty.
    `mode`: the file's permissions from its creation on (0o600 for one holding a secret)."""
    tmp = path.with_name(path.name + ".tmp")
    if mode is not None:
        tmp.unlink(missing_ok=True)  # a leftover of another mode
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o666 if mode is None else mode)
    with os.fdopen(fd, "wb") as f:
        if mode is not None:
            os.fchmod(f.fileno(), mode)
        f.write(data)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def git_commit() -> str | None:
    """The git commit of the checkout drq_pref runs from, None where it runs from no checkout (an installed
    wheel) or git is missing: what run_info.json and a dataset record of the code that made them."""
    import subprocess

    try:
        out = subprocess.run(["git", "-C", str(Path(__file__).resolve().parents[1]), "rev-parse", "HEAD"],
                             capture_output=True, text=True, timeout=5)
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip() or None if out.returncode == 0 else None


def fsync_dir(path: Path) -> None:
    """A folder's entries (new names, renames) on disk, not only its files."""
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


CSV_BYTES = 256 << 20  # a run's logs: a row an episode, an evaluation or a session, a few MB over a million frames
CSV_COLUMNS = 256


def sync_folder(folder: Path, files: bool = True) -> None:
    """Every file in `folder` (unless not `files`) and the folder's own entries on disk: a checkpoint or a dataset
    written beside its final name is whole on disk before it is renamed into place."""
    if files:
        for path in folder.iterdir():
            with open(path, "rb") as f:
                os.fsync(f.fileno())
    fsync_dir(folder)


def read_rows(path: Path) -> list[dict[str, str]]:
    """A log's rows (none where it does not exist), read as a stranger's file: a regular file only (a FIFO would
    hang the reader), at most CSV_BYTES and CSV_COLUMNS (a 20 MB file of 300,000 empty columns held 1 GB)."""
    import io

    from drq_pref.foundations.errors import DrqPrefError
    from drq_pref.foundations.untrusted import open_regular

    if not os.path.lexists(path):
        return []
    with open_regular(path, "log") as f:
        data = f.read(CSV_BYTES + 1)
    if len(data) > CSV_BYTES:
        raise DrqPrefError(f"log {path} is larger than the {CSV_BYTES:,} bytes a log may have: refused unread")
    widest = max((line.count(b",") + 1 for line in data.splitlines()), default=0)
    if widest > CSV_COLUMNS:  # counted on the bytes, before a row of them is made into strings
        raise DrqPrefError(f"log {path} has a line of {widest:,} fields, more than a log's {CSV_COLUMNS}: refused")
    try:
        return list(csv.DictReader(io.StringIO(data.decode("utf-8"), newline="")))
    except (UnicodeDecodeError, csv.Error) as exc:
        raise DrqPrefError(f"log {path} is unreadable ({type(exc).__name__}: {str(exc)[:120]})") from None


def _drop_torn_line(path: Path) -> None:
    """A row cut short (a full disk, a kill mid-write) is dropped, so the next row starts on a line of its own."""
    data = path.read_bytes()
    if not data.endswith(b"\n"):
        write_atomic(path, data[:data.rfind(b"\n") + 1])


class CSVLog:
    """Append-only CSV with a fixed header; `truncate_after(frame)` drops rows a resumed run will redo.

    `fields` is the one list of the file's columns: a row naming a column it does not declare is refused, so a
    row's keys and the header cannot drift apart unseen."""

    def __init__(self, path: Path, fields: Iterable[str]):
        self.path = path
        self.fields = list(fields)
        self.declared = frozenset(self.fields)
        new = not path.exists() or path.stat().st_size == 0
        if not new:
            _drop_torn_line(path)
            with open(path, newline="") as f:  # a run resumed by a newer version keeps its file's columns
                self.fields = next(csv.reader(f), None) or self.fields
        self._file = open(path, "a", newline="")
        self._writer = csv.DictWriter(self._file, fieldnames=self.fields, extrasaction="ignore")
        if new:
            self._writer.writeheader()
            self._file.flush()

    def write(self, row: dict[str, Any]) -> None:
        undeclared = row.keys() - self.declared
        if undeclared:
            raise KeyError(f"{self.path.name}: columns {sorted(undeclared)} are not among its declared fields")
        self._writer.writerow({k: ("" if row.get(k) is None else row[k]) for k in self.fields})
        self._file.flush()

    def sync(self) -> None:
        """On disk, not only in the kernel's cache: called before a checkpoint that counts these rows is written,
        so that after a power cut no checkpoint is ahead of its logs."""
        self._file.flush()
        os.fsync(self._file.fileno())

    def truncate_after(self, frame: int) -> None:
        """Rewritten beside and renamed over: a kill half-way leaves the whole old log, never half of it."""
        import io

        self._file.close()
        with open(self.path, newline="") as f:
            rows = [r for r in csv.DictReader(f) if r.get("frame") and int(float(r["frame"])) <= frame]
        text = io.StringIO(newline="")
        writer = csv.DictWriter(text, fieldnames=self.fields, extrasaction="ignore")
        writer.writeheader()
        writer.writerows(rows)
        write_atomic(self.path, text.getvalue().encode())
        self._file = open(self.path, "a", newline="")
        self._writer = csv.DictWriter(self._file, fieldnames=self.fields, extrasaction="ignore")

    def close(self) -> None:
        self._file.close()
