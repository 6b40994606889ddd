"""The labels people give, in SQLite (WAL) in the run directory: each one is on disk the moment it is accepted.

The trainer publishes a feedback session's pairs; the label service (any number of annotators, possibly in
another process) adds at most one answer per pair; the trainer reads the answers and closes the session.
A session published before a crash is found again by number on resume, with the answers it already has.
"""
from __future__ import annotations

import csv
import io
import sqlite3
import time
from contextlib import closing, contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterator

CHOICES = ("left", "right", "equal", "skip")
# P(second segment preferred), the target a choice stands for; a skip has none
TARGETS = {"left": 0.0, "right": 1.0, "equal": 0.5}

SCHEMA = """
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS sessions (
    session INTEGER PRIMARY KEY, frame INTEGER NOT NULL, opened REAL NOT NULL, closed REAL);
CREATE TABLE IF NOT EXISTS pairs (
    id INTEGER PRIMARY KEY, session INTEGER NOT NULL REFERENCES sessions(session), idx INTEGER NOT NULL,
    start_1 INTEGER NOT NULL, start_2 INTEGER NOT NULL, clip_1 TEXT NOT NULL, clip_2 TEXT NOT NULL,
    UNIQUE (session, idx));
CREATE TABLE IF NOT EXISTS labels (
    pair_id INTEGER PRIMARY KEY REFERENCES pairs(id), choice TEXT NOT NULL, annotator TEXT NOT NULL,
    submitted REAL NOT NULL);
"""


class Rejected(Exception):
    """A submission that changes nothing, with the HTTP status that says why."""

    def __init__(self, status: int, reason: str):
        super().__init__(reason)
        self.status, self.reason = status, reason


@dataclass(frozen=True)
class Pair:
    id: int
    session: int
    idx: int
    start_1: int
    start_2: int
    clip_1: str
    clip_2: str


class LabelDB:
    """One connection per call: the trainer and the service's threads never share one."""

    def __init__(self, path: Path):
        self.path = Path(path)
        if not self.path.exists():  # who labelled what, and when: the owner's to read
            import os

            os.close(os.open(self.path, os.O_WRONLY | os.O_CREAT, 0o600))
        with self._connect() as db:
            db.execute("PRAGMA journal_mode=WAL")
            db.executescript(SCHEMA)

    @contextmanager
    def _connect(self) -> Iterator[sqlite3.Connection]:
        with closing(sqlite3.connect(self.path, timeout=30, isolation_level=None)) as db:
            db.execute("PRAGMA synchronous=FULL")  # an accepted label survives a power cut, not only a kill
            db.execute("PRAGMA foreign_keys=ON")
            yield db

    @contextmanager
    def _write(self) -> Iterator[sqlite3.Connection]:
        with self._connect() as db:
            db.execute("BEGIN IMMEDIATE")
            try:
                yield db
            except BaseException:
                db.execute("ROLLBACK")
                raise
            db.execute("COMMIT")

    # ------------------------------------------------------------------ the trainer's side
    def set_meta(self, **values: Any) -> None:
        with self._write() as db:
            db.executemany("INSERT OR REPLACE INTO meta VALUES (?, ?)", [(k, str(v)) for k, v in values.items()])

    def meta(self) -> dict[str, str]:
        with self._connect() as db:
            return dict(db.execute("SELECT key, value FROM meta"))

    def publish(self, session: int, frame: int, pairs: list[tuple[int, int, str, str]]) -> list[Pair]:
        """Open a session with its pairs (start_1, start_2, clip_1, clip_2); a session published before
        (a resumed run) keeps its own pairs and answers, and those are returned instead."""
        with self._write() as db:
            if db.execute("SELECT 1 FROM sessions WHERE session = ?", (session,)).fetchone() is None:
                db.execute("INSERT INTO sessions VALUES (?, ?, ?, NULL)", (session, frame, time.time()))
                db.executemany("INSERT INTO pairs (session, idx, start_1, start_2, clip_1, clip_2) "
                               "VALUES (?, ?, ?, ?, ?, ?)",
                               [(session, i, int(a), int(b), c1, c2) for i, (a, b, c1, c2) in enumerate(pairs)])
        return self.pairs(session)

    def pairs(self, session: int) -> list[Pair]:
        with self._connect() as db:
            rows = db.execute("SELECT id, session, idx, start_1, start_2, clip_1, clip_2 FROM pairs "
                              "WHERE session = ? ORDER BY idx", (session,)).fetchall()
        return [Pair(*row) for row in rows]

    def answers(self, session: int) -> dict[int, str]:
        """idx -> choice for the pairs of `session` answered so far."""
        with self._connect() as db:
            return dict(db.execute("SELECT p.idx, l.choice FROM labels l JOIN pairs p ON p.id = l.pair_id "
                                   "WHERE p.session = ?", (session,)))

    def close_session(self, session: int) -> None:
        with self._write() as db:
            db.execute("UPDATE sessions SET closed = ? WHERE session = ? AND closed IS NULL", (time.time(), session))

    # ------------------------------------------------------------------ the annotators' side
    def submit(self, pair_id: Any, choice: Any, annotator: Any) -> None:
        if not isinstance(pair_id, int) or isinstance(pair_id, bool) or not 0 < pair_id < 2**63:
            raise Rejected(400, "pair_id must be a positive integer")
        if choice not in CHOICES:
            raise Rejected(400, f"choice must be one of {', '.join(CHOICES)}")
        if not isinstance(annotator, str) or not 0 < len(annotator.strip()) <= 64:
            raise Rejected(400, "annotator must be a name of 1 to 64 characters")
        with self._write() as db:
            row = db.execute("SELECT s.closed FROM pairs p JOIN sessions s ON s.session = p.session WHERE p.id = ?",
                             (pair_id,)).fetchone()
            if row is None:
                raise Rejected(404, f"no pair {pair_id}")
            if row[0] is not None:
                raise Rejected(409, f"pair {pair_id} belongs to a session that has closed")
            if db.execute("SELECT 1 FROM labels WHERE pair_id = ?", (pair_id,)).fetchone() is not None:
                raise Rejected(409, f"pair {pair_id} is already labelled")
            db.execute("INSERT INTO labels VALUES (?, ?, ?, ?)", (pair_id, choice, annotator.strip(), time.time()))

    def open_pairs(self) -> list[Pair]:
        """Pairs of open sessions that still wait for an answer, oldest session first."""
        with self._connect() as db:
            rows = db.execute(
                "SELECT p.id, p.session, p.idx, p.start_1, p.start_2, p.clip_1, p.clip_2 FROM pairs p "
                "JOIN sessions s ON s.session = p.session LEFT JOIN labels l ON l.pair_id = p.id "
                "WHERE s.closed IS NULL AND l.pair_id IS NULL ORDER BY p.session, p.idx").fetchall()
        return [Pair(*row) for row in rows]

    def progress(self) -> dict[str, Any]:
        with self._connect() as db:
            sessions = db.execute(
                "SELECT s.session, s.frame, s.closed IS NOT NULL, COUNT(p.id), COUNT(l.pair_id) FROM sessions s "
                "LEFT JOIN pairs p ON p.session = s.session LEFT JOIN labels l ON l.pair_id = p.id "
                "GROUP BY s.session ORDER BY s.session").fetchall()
        return {"sessions": [{"session": s, "frame": f, "closed": bool(c), "pairs": n, "answered": a}
                             for s, f, c, n, a in sessions],
                "answered": sum(row[4] for row in sessions), "published": sum(row[3] for row in sessions)}

    def export_csv(self, out: Path) -> int:
        """Every answer with its pair, who gave it and when; returns the number of rows."""
        text = self.export_csv_text()
        out.write_text(text)
        return text.count("\n") - 1

    def export_csv_text(self) -> str:
        with self._connect() as db:
            rows = db.execute(
                "SELECT p.session, s.frame, p.idx, p.start_1, p.start_2, l.choice, l.annotator, l.submitted "
                "FROM labels l JOIN pairs p ON p.id = l.pair_id JOIN sessions s ON s.session = p.session "
                "ORDER BY p.session, p.idx").fetchall()
        buffer = io.StringIO(newline="")
        writer = csv.writer(buffer, lineterminator="\n")
        writer.writerow(["session", "frame", "pair", "start_1", "start_2", "choice", "annotator", "submitted"])
        # a cell a spreadsheet would read as a formula (an annotator named "=HYPERLINK(...)") is quoted as text
        writer.writerows([["'" + c if isinstance(c, str) and c[:1] in ("=", "+", "-", "@") else c for c in row]
                          for row in rows])
        return buffer.getvalue()
