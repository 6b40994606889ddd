"""Append-only CSV logs whose rows survive a crash, read back as a stranger's files; the code's commit.

Shared by every part that writes to a run directory; the writing itself is `folder.py`'s."""
from __future__ import annotations

import csv
import io
import os
from pathlib import Path
from typing import Any, Iterable

from drq_pref.foundations.errors import DrqPrefError
from drq_pref.foundations.folder import Folder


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


CSV_BYTES = 256 << 20  # a run's logs: a row an episode, an evaluation or a session, a few MB over a million frames
CSV_COLUMNS = 256


def read_rows(path: Path) -> list[dict[str, str]]:
    """A log's rows (none where it does not exist), read as a stranger's file: a regular file only (a FIFO would
    hang the reader), at most CSV_BYTES and CSV_COLUMNS (a 20 MB file of 300,000 empty columns held 1 GB)."""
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


def _declared_header(header: list[str] | None, fields: list[str], where: Path) -> list[str]:
    """The columns of a log found on resume: kept only when they are this project's own (an older version's
    file lacks the newer columns; a header naming anything else came from somewhere else)."""
    if not header:
        return fields
    strange = [name for name in header if name not in fields]
    if strange or len(set(header)) != len(header) or header[0] != fields[0]:
        shown = ", ".join(repr(name[:40]) for name in (strange or header)[:3])
        raise DrqPrefError(f"log {where} has a header this version never writes ({shown}): refused, not continued "
                           f"(move it aside to start the log again)")
    return header


class CSVLog:
    """Append-only CSV with a fixed header, in a run's folder; `truncate_after(frame)` drops rows a resumed run
    will redo.

    `fields` is the one list of the file's columns: a row naming a column it does not declare is refused, so a
    row's keys and the header cannot drift apart unseen. A log found on resume is continued only when its header
    is one this project writes."""

    def __init__(self, folder: Folder, name: str, fields: Iterable[str]):
        self.folder, self.name, self.path = folder, name, folder / name
        self.fields = list(fields)
        self.declared = frozenset(self.fields)
        rows = self._read() if folder.expect(name) else []
        new = not rows
        if not new:  # a run resumed by a newer version keeps its file's columns
            self.fields = _declared_header(rows[0], self.fields, self.path)
            if not self._whole:  # a row cut short (a full disk, a kill mid-write) goes
                self._rewrite(rows[1:])
        self._open(write_header=new)

    def _read(self) -> list[list[str]]:
        data = self.folder.read_bytes(self.name, CSV_BYTES)
        self._whole = data.endswith(b"\n") or not data
        if not self._whole:
            data = data[:data.rfind(b"\n") + 1]
        try:
            return list(csv.reader(io.StringIO(data.decode("utf-8"), newline="")))
        except (UnicodeDecodeError, csv.Error) as exc:
            raise DrqPrefError(f"log {self.path} is unreadable ({type(exc).__name__}): refused, not continued") from None

    def _open(self, write_header: bool) -> None:
        self._file = io.TextIOWrapper(self.folder.append(self.name), newline="", encoding="utf-8")
        self._writer = csv.DictWriter(self._file, fieldnames=self.fields, extrasaction="ignore")
        if write_header:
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
        self._file.close()
        rows = self._read()[1:]
        column = self.fields.index("frame")
        kept = [r for r in rows if len(r) > column and r[column] and int(float(r[column])) <= frame]
        self._rewrite(kept)
        self._open(write_header=False)

    def _rewrite(self, rows: list[list[str]]) -> None:
        text = io.StringIO(newline="")
        writer = csv.writer(text)
        writer.writerow(self.fields)
        writer.writerows(rows)
        self.folder.write(self.name, text.getvalue())

    def close(self) -> None:
        self._file.close()
