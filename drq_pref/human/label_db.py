"""The labels people give, in SQLite (WAL) in the run directory: each one is on disk the moment it is accepted.

The trainer publishes a feedback session's pairs with k (`teacher.human.labels_per_pair`); the label service (any
number of annotators, possibly in another process) adds at most one answer per pair and annotator, k per pair;
the trainer reads each pair's aggregate (drq_pref/human/agreement.py) and closes the session. A session published
before a crash is found again by number on resume, with the answers it already has.

Schema version 3 (`meta.schema_version`): a label is keyed by (pair, annotator); a session keeps its own k; a pair
keeps the oracle's choice (the label by true return, NULL where the task has none), which no route serves; an
annotator issued a link of their own (`drq-pref-label RUN --add-annotator NAME`) has a row in `annotators`: the
name, bound to one key, of which only the SHA-256 is kept (the key is random, so a plain hash is as strong as
the key). An older store is migrated in place as it is opened, in one transaction (all of it or none): version 1
(one answer per pair: `labels.pair_id` its primary key, no version) gets the v2 tables, every row kept, each
session's k 1; version 2 gets the empty `annotators` table. A version newer than this code's is refused, so an
older drq_pref never serves a store with links while ignoring them.

A store is a file a stranger may hand over (a run directory copied for a report): it is opened only if its
`sqlite_master` holds exactly tables and indexes of a schema some version wrote (no view, no trigger, no other
table, index or column; `check_shape`), and every connection has a compute budget (STORE_SECONDS), a cap on one
value's size and an untrusted schema, so that no query over it runs unbounded.
"""
from __future__ import annotations

import csv
import functools
import hashlib
import hmac
import io
import re
import secrets
import sqlite3
import time
from contextlib import closing, contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterator, NamedTuple

from drq_pref.foundations.errors import DrqPrefError
from drq_pref.foundations.folder import Folder
from drq_pref.foundations.text import check_name, for_csv
from drq_pref.human.agreement import aggregate

LABELS = "labels"  # the folder in a run directory that holds its label store, clips and service.json
STORE = "labels.sqlite"
BESIDE = ("-journal", "-wal", "-shm")  # what SQLite makes beside a store, by the store's path + suffix
CHOICES = ("left", "right", "equal", "skip")
# P(second segment preferred), the target a choice stands for; a skip has none
TARGETS = {"left": 0.0, "right": 1.0, "equal": 0.5}
SCHEMA_VERSION = 3
# a name an annotator's link is issued for: plain enough for a shell, a URL, a CSV cell and a report's table
ANNOTATOR_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.@-]{0,63}")

SCHEMA = (
    "CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL)",
    "CREATE TABLE IF NOT EXISTS sessions (session INTEGER PRIMARY KEY, frame INTEGER NOT NULL, opened REAL NOT NULL, "
    "closed REAL, labels_per_pair INTEGER NOT NULL DEFAULT 1)",
    "CREATE TABLE IF NOT EXISTS pairs (id INTEGER PRIMARY KEY, session INTEGER NOT NULL REFERENCES sessions(session), "
    "idx INTEGER NOT NULL, start_1 INTEGER NOT NULL, start_2 INTEGER NOT NULL, clip_1 TEXT NOT NULL, "
    "clip_2 TEXT NOT NULL, oracle TEXT, UNIQUE (session, idx))",
    "CREATE TABLE IF NOT EXISTS labels (pair_id INTEGER NOT NULL REFERENCES pairs(id), annotator TEXT NOT NULL, "
    "choice TEXT NOT NULL, submitted REAL NOT NULL, PRIMARY KEY (pair_id, annotator))",
    # version 3: who holds a link (version 2 → 3 is this table, created by the line itself)
    "CREATE TABLE IF NOT EXISTS annotators (name TEXT PRIMARY KEY, key_sha256 TEXT NOT NULL UNIQUE, "
    "added REAL NOT NULL)",
)
# version 1 as it wrote its tables (the oldest store this version migrates): recognised by check_shape
SCHEMA_1 = (
    "CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL)",
    "CREATE TABLE IF NOT EXISTS sessions (session INTEGER PRIMARY KEY, frame INTEGER NOT NULL, opened REAL NOT NULL, "
    "closed REAL)",
    "CREATE TABLE IF NOT EXISTS pairs (id INTEGER PRIMARY KEY, session INTEGER NOT NULL REFERENCES sessions(session), "
    "idx INTEGER NOT NULL, start_1 INTEGER NOT NULL, start_2 INTEGER NOT NULL, clip_1 TEXT NOT NULL, "
    "clip_2 TEXT NOT NULL, UNIQUE (session, idx))",
    "CREATE TABLE IF NOT EXISTS labels (pair_id INTEGER PRIMARY KEY REFERENCES pairs(id), choice TEXT NOT NULL, "
    "annotator TEXT NOT NULL, submitted REAL NOT NULL)",
)
# version 1 → 2: the new labels table beside the old, every row copied, the old dropped, the new renamed
MIGRATE_1 = (
    "ALTER TABLE sessions ADD COLUMN labels_per_pair INTEGER NOT NULL DEFAULT 1",
    "ALTER TABLE pairs ADD COLUMN oracle TEXT",
    "CREATE TABLE labels_v2 (pair_id INTEGER NOT NULL REFERENCES pairs(id), annotator TEXT NOT NULL, "
    "choice TEXT NOT NULL, submitted REAL NOT NULL, PRIMARY KEY (pair_id, annotator))",
    "INSERT INTO labels_v2 (pair_id, annotator, choice, submitted) SELECT pair_id, annotator, choice, submitted "
    "FROM labels",
    "DROP TABLE labels",
    "ALTER TABLE labels_v2 RENAME TO labels",
)
STORE_SECONDS = 60.0  # what one connection may compute: every query of a label store takes milliseconds
MAX_VALUE = 1 << 24  # bytes in one stored string or blob: a store holds names, clip names and short JSON


class StoreRefused(DrqPrefError, sqlite3.DatabaseError):
    """A file that is not a label store this version opens (see check_shape). Both a DrqPrefError (one line from
    any command) and a sqlite3.DatabaseError, so that the readers' callers, which turn an unreadable store into one
    line or a section left out, treat it as the unreadable store it is."""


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


class Answer(NamedTuple):
    annotator: str
    choice: str
    submitted: float


def _normal(sql: str) -> str:
    """A table's text as compared: case, identifier quotes and spacing are SQLite's or the writer's choice (a
    rename rewrites `labels_v2` as `"labels"`), not its meaning."""
    text = re.sub(r"\s+", " ", sql.replace('"', "").lower())
    return re.sub(r" ?([(),]) ?", r"\1", text).strip()


@functools.cache
def _known_shapes() -> frozenset[tuple[str, str, str | None]]:
    """Every (type, name, text) a store of a version this one opens may hold: version 1, 2 and 3 as written, and
    1 → 3 as migrated, each made in memory by this SQLite, so that its own rewriting of migrated text matches."""
    versions = (SCHEMA_1, SCHEMA[:4], SCHEMA, (*SCHEMA_1, *MIGRATE_1, *SCHEMA))
    shapes: set[tuple[str, str, str | None]] = set()
    for statements in versions:
        with closing(sqlite3.connect(":memory:")) as db:
            for statement in statements:
                db.execute(statement)
            shapes |= {(kind, name, sql and _normal(sql))
                       for kind, name, sql in db.execute("SELECT type, name, sql FROM sqlite_master")}
    return frozenset(shapes)


def check_shape(db: sqlite3.Connection) -> None:
    """Refuse a store whose schema holds anything no drq_pref writes: a view named `labels` makes one SELECT
    generate millions of rows, a trigger runs on a write, a generated column or CHECK computes what it likes. So a
    store from elsewhere is read only if every entry of `sqlite_master` is a table or index of ours, as written;
    an empty file (a new store) passes. Raises StoreRefused naming the first entry that is not."""
    known = _known_shapes()
    names = {name for _, name, _ in known}
    rows = db.execute("SELECT type, name, sql FROM sqlite_master LIMIT ?", (len(known) + 1,)).fetchall()
    for kind, name, sql in rows:
        if (kind, name, sql and _normal(sql)) in known:
            continue
        shown = repr(str(name)[:40])  # the name is the file's: one short line, whatever it holds
        if kind in ("table", "index") and name in names:
            raise StoreRefused(f"its {kind} {shown} is not as any drq_pref writes it")
        raise StoreRefused(f"it holds the {kind} {shown}, which no drq_pref writes (a label store holds its own "
                           f"tables only)")


def _bound(db: sqlite3.Connection) -> None:
    """Defence in depth for a store from elsewhere: past STORE_SECONDS of work on this connection any query is
    interrupted (sqlite3.OperationalError), no single value may exceed MAX_VALUE, and the schema is not trusted
    to call functions with side effects. The budget counts from here, busy waits included: it is more than the
    30 s a writer waits for the lock."""
    until = time.monotonic() + STORE_SECONDS
    db.set_progress_handler(lambda: time.monotonic() > until, 10_000)
    if hasattr(db, "setlimit"):  # Python 3.11+
        db.setlimit(sqlite3.SQLITE_LIMIT_LENGTH, MAX_VALUE)
    db.execute("PRAGMA trusted_schema=OFF")


def schema_version(db: sqlite3.Connection) -> int:
    """0: an empty file; 1: the first schema (it wrote no version); else what `meta` says."""
    tables = {name for (name,) in db.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}
    if "labels" not in tables:
        return 0
    row = db.execute("SELECT value FROM meta WHERE key = 'schema_version'").fetchone() if "meta" in tables else None
    if row is None:
        return 1
    if not re.fullmatch(r"[0-9]{1,9}", str(row[0])):
        raise StoreRefused(f"its schema version {str(row[0])[:20]!r} is not a number")
    return int(row[0])


def label_folder(run_dir: Path, create: bool = False) -> Folder:
    """A run's `labels` folder, held open (foundations/folder.py): made if `create`, refused where it is a link."""
    return Folder.open(Path(run_dir), what="run directory").sub(LABELS, create=create, what="label folder")


class LabelDB:
    """One connection per call: the trainer and the service's threads never share one. The store lives in a
    `labels` Folder; SQLite opens it by path, so it and its journal files are checked for links at each
    connection (Folder.check_path), and it is made owner-only (who labelled what, and when)."""

    def __init__(self, labels: Folder, name: str = STORE):
        self.folder, self.name = labels, name
        labels.make(name, 0o600)
        with self._connect() as db:
            db.execute("PRAGMA journal_mode=WAL")
        self._open_schema()

    @classmethod
    def at(cls, path: Path | str) -> "LabelDB":
        """The store at `path` (its folder made if missing), for a script or a notebook that names the file."""
        path = Path(path)
        return cls(Folder.open(path.parent, create=True, what="label folder"), path.name)

    def _open_schema(self) -> None:
        """Create the schema, or bring an older one up to date: all of it or none (a second process opening
        the store at the same moment waits, then finds it done). A file holding anything else is refused first
        (check_shape), before anything of it is read or written."""
        with self._write() as db:
            try:
                check_shape(db)
                version = schema_version(db)
            except StoreRefused as refused:
                raise StoreRefused(f"{self.path} is not a label store this version opens: {refused}") from None
            if version > SCHEMA_VERSION:
                raise DrqPrefError(f"{self.path} has label schema {version}, newer than this version's "
                                   f"{SCHEMA_VERSION}: open it with the drq_pref that wrote it")
            if version == 1:
                for statement in MIGRATE_1:
                    db.execute(statement)
            if version < SCHEMA_VERSION:
                for statement in SCHEMA:
                    db.execute(statement)
                db.execute("INSERT OR REPLACE INTO meta VALUES ('schema_version', ?)", (str(SCHEMA_VERSION),))

    @contextmanager
    def _connect(self) -> Iterator[sqlite3.Connection]:
        path = self.folder.check_path(self.name, BESIDE)  # each time: SQLite opens it, and its journal, by path
        with closing(sqlite3.connect(path, timeout=30, isolation_level=None)) as db:
            _bound(db)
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
                db.set_progress_handler(None, 0)  # the rollback of an interrupted query must not be interrupted
                if db.in_transaction:  # an interrupted write may have rolled back already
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

    def publish(self, session: int, frame: int, pairs: list[tuple[int, int, str, str]], labels_per_pair: int = 1,
                oracle: list[str] | None = None) -> list[Pair]:
        """Open a session with its pairs (start_1, start_2, clip_1, clip_2), each to be answered by
        `labels_per_pair` annotators, with the oracle's choices where the task has a true reward; a session
        published before (a resumed run) keeps its own pairs, k and answers, and those are returned instead."""
        oracle = oracle if oracle is not None else [None] * len(pairs)
        with self._write() as db:
            if db.execute("SELECT 1 FROM sessions WHERE session = ?", (session,)).fetchone() is None:
                db.execute("INSERT INTO sessions VALUES (?, ?, ?, NULL, ?)",
                           (session, frame, time.time(), int(labels_per_pair)))
                db.executemany("INSERT INTO pairs (session, idx, start_1, start_2, clip_1, clip_2, oracle) "
                               "VALUES (?, ?, ?, ?, ?, ?, ?)",
                               [(session, i, int(a), int(b), c1, c2, o)
                                for i, ((a, b, c1, c2), o) in enumerate(zip(pairs, oracle, strict=True))])
                db.execute("INSERT OR REPLACE INTO meta VALUES ('labels_per_pair', ?)", (str(int(labels_per_pair)),))
        return self.pairs(session)

    def pairs(self, session: int) -> list[Pair]:
        with self._connect() as db:
            rows = db.execute("SELECT id, session, idx, start_1, start_2, clip_1, clip_2 FROM pairs "
                              "WHERE session = ? ORDER BY idx", (session,)).fetchall()
        return [Pair(*row) for row in rows]

    def labels_per_pair(self, session: int) -> int:
        """k of a published session (1 for one published before k existed)."""
        with self._connect() as db:
            row = db.execute("SELECT labels_per_pair FROM sessions WHERE session = ?", (session,)).fetchone()
        return int(row[0]) if row else 1

    def set_oracle(self, session: int, choices: dict[int, str]) -> None:
        """The oracle's choices for a session published without them (by a store of version 1)."""
        with self._write() as db:
            db.executemany("UPDATE pairs SET oracle = ? WHERE session = ? AND idx = ? AND oracle IS NULL",
                           [(c, session, i) for i, c in choices.items()])

    def oracle(self, session: int | None = None) -> dict[int, dict[int, str]]:
        """session -> pair idx -> the oracle's choice, for the pairs that have one (all sessions, or one)."""
        out: dict[int, dict[int, str]] = {}
        with self._connect() as db:
            rows = db.execute("SELECT session, idx, oracle FROM pairs WHERE oracle IS NOT NULL AND "
                              "(? IS NULL OR session = ?)", (session, session)).fetchall()
        for s, i, choice in rows:
            out.setdefault(s, {})[i] = choice
        return out

    def labels(self, session: int | None = None) -> dict[int, dict[int, list[Answer]]]:
        """session -> pair idx -> every answer (annotator, choice, time), oldest first (all sessions, or one)."""
        out: dict[int, dict[int, list[Answer]]] = {}
        with self._connect() as db:
            answers = _answers(db, session)
        for (s, i), given in answers.items():
            out.setdefault(s, {})[i] = given
        return out

    def answers(self, session: int) -> dict[int, str]:
        """idx -> aggregate choice (agreement.aggregate: `skip` when every answer skipped) of the pairs of
        `session` that have their k answers so far."""
        k = self.labels_per_pair(session)
        return {i: aggregate(a.choice for a in answers)
                for i, answers in self.labels(session).get(session, {}).items() if len(answers) >= k}

    def close_session(self, session: int) -> None:
        with self._write() as db:
            db.execute("UPDATE sessions SET closed = ? WHERE session = ? AND closed IS NULL", (time.time(), session))

    # ------------------------------------------------------------------ the annotators' side
    def submit(self, pair_id: Any, choice: Any, annotator: Any, leased: bool | None = None) -> None:
        """One answer, or Rejected with why (nothing written). `leased`: whether the annotator's page holds the
        pair (None: not asked, as with one shared token); checked after the pair's own state, so that a late or
        duplicate answer is told so rather than that its hold has gone."""
        if not isinstance(pair_id, int) or isinstance(pair_id, bool) or not 0 < pair_id < 2**63:
            raise Rejected(400, "pair_id must be a positive integer")
        if choice not in CHOICES:
            raise Rejected(400, f"choice must be one of {', '.join(CHOICES)}")
        who = typed_name(annotator)
        with self._write() as db:
            row = db.execute("SELECT s.closed, s.labels_per_pair FROM pairs p JOIN sessions s "
                             "ON s.session = p.session WHERE p.id = ?", (pair_id,)).fetchone()
            if row is None:
                raise Rejected(404, f"no pair {pair_id}")
            if row[0] is not None:
                raise Rejected(409, f"pair {pair_id} belongs to a session that has closed")
            if db.execute("SELECT 1 FROM labels WHERE pair_id = ? AND annotator = ?", (pair_id, who)).fetchone():
                raise Rejected(409, f"pair {pair_id} is already labelled by {who}")
            if db.execute("SELECT COUNT(*) FROM labels WHERE pair_id = ?", (pair_id,)).fetchone()[0] >= row[1]:
                raise Rejected(409, f"pair {pair_id} is already labelled")
            if leased is False:
                raise Rejected(409, f"pair {pair_id} is not held for {who}: label the pair your page shows (a "
                                    f"page holds its pair for two minutes; it is shown again while it needs you)")
            db.execute("INSERT INTO labels (pair_id, annotator, choice, submitted) VALUES (?, ?, ?, ?)",
                       (pair_id, who, choice, time.time()))

    def open_pairs(self, annotator: str | None = None) -> list[tuple[Pair, int]]:
        """Pairs of open sessions that still wait for answers, oldest session first, each with how many it
        still needs; with `annotator`, only the pairs that annotator has not answered."""
        with self._connect() as db:
            rows = db.execute(
                "SELECT p.id, p.session, p.idx, p.start_1, p.start_2, p.clip_1, p.clip_2, "
                "s.labels_per_pair - COUNT(l.pair_id) FROM pairs p JOIN sessions s ON s.session = p.session "
                "LEFT JOIN labels l ON l.pair_id = p.id WHERE s.closed IS NULL AND (? IS NULL OR NOT EXISTS "
                "(SELECT 1 FROM labels m WHERE m.pair_id = p.id AND m.annotator = ?)) GROUP BY p.id "
                "HAVING COUNT(l.pair_id) < s.labels_per_pair ORDER BY p.session, p.idx",
                (annotator, annotator)).fetchall()
        return [(Pair(*row[:-1]), int(row[-1])) for row in rows]

    # ------------------------------------------------------------------ who holds a link
    def add_annotator(self, name: str, rotate: bool = False) -> str:
        """Issue `name` a key of their own and return it (it is never stored, only its hash). A name that has
        one already is refused unless `rotate`: then the old key stops working at once."""
        if not isinstance(name, str) or not ANNOTATOR_NAME.fullmatch(name):
            raise DrqPrefError(f"an annotator's name is 1 to 64 letters, digits or _.@- (starting with a letter or "
                               f"digit), got {name!r}")
        key = secrets.token_urlsafe(24)
        with self._write() as db:
            exists = db.execute("SELECT 1 FROM annotators WHERE name = ?", (name,)).fetchone() is not None
            if exists and not rotate:
                raise DrqPrefError(f"{name} has a link already; --rotate issues a new one (the old one stops "
                                   f"working), --remove-annotator takes it away")
            if not exists and rotate:
                raise DrqPrefError(f"{name} has no link to rotate; without --rotate one is issued")
            db.execute("INSERT OR REPLACE INTO annotators VALUES (?, ?, ?)", (name, _digest(key), time.time()))
        return key

    def remove_annotator(self, name: str) -> None:
        """Take `name`'s link away (their labels stay, under their name)."""
        with self._write() as db:
            if db.execute("DELETE FROM annotators WHERE name = ?", (name,)).rowcount == 0:
                raise DrqPrefError(f"no annotator {name!r} has a link here")

    def annotators(self) -> list[tuple[str, float]]:
        """Who holds a link, and since when, by name."""
        with self._connect() as db:
            return [(name, added) for name, added in db.execute("SELECT name, added FROM annotators ORDER BY name")]

    def annotator_of(self, key: str) -> str | None:
        """The name `key` was issued for, None for no one's; read per request, so that links added or removed
        while the service runs count at once. Every stored hash is compared in constant time."""
        given = _digest(key)
        with self._connect() as db:
            rows = db.execute("SELECT name, key_sha256 FROM annotators").fetchall()
        found = [name for name, stored in rows if hmac.compare_digest(stored, given)]
        return found[0] if found else None

    def needs_links(self) -> bool:
        """Whether an answer needs an annotator's own link: once any is issued, or while the run asks more than
        one person per pair (a name typed on a page proves nothing, and k votes must be k people)."""
        with self._connect() as db:
            if db.execute("SELECT 1 FROM annotators LIMIT 1").fetchone():
                return True
            meta = db.execute("SELECT value FROM meta WHERE key = 'labels_per_pair'").fetchone()
            if meta and re.fullmatch(r"[0-9]{1,9}", str(meta[0])) and int(meta[0]) > 1:
                return True
            return db.execute("SELECT 1 FROM sessions WHERE closed IS NULL AND labels_per_pair > 1 "
                              "LIMIT 1").fetchone() is not None

    def progress(self) -> dict[str, Any]:
        """Per session its pairs, those `answered` (k answers), every `labels` given and who gave them."""
        with self._connect() as db:
            sessions = db.execute(
                "SELECT s.session, s.frame, s.closed IS NOT NULL, s.labels_per_pair, COUNT(p.id), "
                "COALESCE(SUM(n.answers >= s.labels_per_pair), 0), COALESCE(SUM(n.answers), 0) FROM sessions s "
                "LEFT JOIN pairs p ON p.session = s.session LEFT JOIN "
                "(SELECT pair_id, COUNT(*) AS answers FROM labels GROUP BY pair_id) n ON n.pair_id = p.id "
                "GROUP BY s.session ORDER BY s.session").fetchall()
            people = dict(db.execute("SELECT p.session, COUNT(DISTINCT l.annotator) FROM labels l "
                                     "JOIN pairs p ON p.id = l.pair_id GROUP BY p.session"))
        return {"sessions": [{"session": s, "frame": f, "closed": bool(c), "labels_per_pair": k, "pairs": n,
                              "answered": a, "labels": total, "annotators": people.get(s, 0)}
                             for s, f, c, k, n, a, total in sessions],
                "answered": sum(row[5] for row in sessions), "published": sum(row[4] for row in sessions),
                "labels": sum(row[6] for row in sessions)}

    @property
    def path(self) -> Path:
        """The store's path, for SQLite, once it and its journal files are seen to be no links."""
        return self.folder.check_path(self.name, BESIDE)

    def export_csv(self, folder: Folder, name: str) -> int:
        """Every answer with its pair, who gave it and when, as the new file `name` of `folder` (never over one,
        never through a link); returns the number of rows."""
        text = self.export_csv_text()
        folder.write_new(name, "", text.encode("utf-8"), numbered=False)
        return text.count("\n") - 1

    def export_csv_text(self) -> str:
        with self._connect() as db:
            rows = db.execute(
                "SELECT p.session, s.frame, p.idx, p.start_1, p.start_2, l.choice, l.annotator, l.submitted "
                "FROM labels l JOIN pairs p ON p.id = l.pair_id JOIN sessions s ON s.session = p.session "
                "ORDER BY p.session, p.idx, l.submitted").fetchall()
        buffer = io.StringIO(newline="")
        # RFC 4180's rows (CRLF): a cell holding a CR is quoted; with "\n" rows a bare CR went unquoted and began a
        # row of its own, whose first cell a spreadsheet read as a formula
        writer = csv.writer(buffer)
        writer.writerow(["session", "frame", "pair", "start_1", "start_2", "choice", "annotator", "submitted"])
        # a cell a spreadsheet would read as a formula (an annotator named "=HYPERLINK(...)") is quoted as text
        writer.writerows([[for_csv(c) for c in row] for row in rows])
        return buffer.getvalue()


def typed_name(name: Any) -> str:
    """A name typed on a page (the shared-token way), as it is stored and leased under: stripped, printable
    (foundations/text.check_name), or Rejected with 400: a name is shown on terminals and in reports."""
    try:
        return check_name(name)
    except ValueError as bad:
        raise Rejected(400, f"annotator must be {bad}") from None


def _digest(key: str) -> str:
    return hashlib.sha256(key.encode("utf-8", "surrogatepass")).hexdigest()


class Published(NamedTuple):
    """A published pair: its session, its place in it, the session's frame and the two segments' starts."""
    session: int
    idx: int
    frame: int
    start_1: int
    start_2: int


class StoreView(NamedTuple):
    """A label store as read, never written: every answer and the oracle's choices, keyed by (session, pair
    idx), and the published pairs in publishing order."""
    labels: dict[tuple[int, int], list[Answer]]
    oracle: dict[tuple[int, int], str]
    pairs: list[Published]


def _answers(db: sqlite3.Connection, session: int | None = None) -> dict[tuple[int, int], list[Answer]]:
    """(session, pair idx) -> every answer to that pair, oldest first (all sessions, or one): the one query for
    the live store and a read-only view alike."""
    out: dict[tuple[int, int], list[Answer]] = {}
    for s, i, *answer in db.execute("SELECT p.session, p.idx, l.annotator, l.choice, l.submitted FROM labels l "
                                    "JOIN pairs p ON p.id = l.pair_id WHERE ? IS NULL OR p.session = ? "
                                    "ORDER BY p.session, p.idx, l.submitted", (session, session)):
        out.setdefault((s, i), []).append(Answer(*answer))
    return out


@contextmanager
def _reader(labels: Folder, name: str = STORE) -> Iterator[sqlite3.Connection]:
    """A read-only connection to the store in `labels` from anywhere, bounded (_bound), refused unless it is of
    our shape; the store or a journal beside it as a link is refused before SQLite opens anything."""
    if labels.kind(name) != "file":
        raise StoreRefused(f"it is a {labels.kind(name) or 'missing file'}, not a regular file")
    try:
        path = labels.check_path(name, BESIDE)
    except DrqPrefError:
        raise StoreRefused("it, or a journal SQLite keeps beside it, is a link or has a second name: read through "
                           "nothing") from None
    uri = f"{path.absolute().as_uri()}?mode=ro"
    with closing(sqlite3.connect(uri, uri=True, timeout=30)) as db:
        _bound(db)
        db.execute("PRAGMA query_only=ON")
        check_shape(db)
        yield db


def read_store(labels: Folder, name: str = STORE) -> StoreView:
    """The label store of a `labels` folder read, never written (a report's or an export's view of a run; any
    schema, unmigrated). A file that is no label store raises sqlite3.Error: StoreRefused (its message says why,
    without the path, which the callers add) for one that holds anything no drq_pref writes, or a link."""
    with _reader(labels, name) as db:
        labels = _answers(db)
        columns = {row[1] for row in db.execute("PRAGMA table_info(pairs)")}
        oracle = ({(s, i): c for s, i, c in db.execute("SELECT session, idx, oracle FROM pairs "
                                                       "WHERE oracle IS NOT NULL")} if "oracle" in columns else {})
        pairs = [Published(*row) for row in db.execute(
            "SELECT p.session, p.idx, s.frame, p.start_1, p.start_2 FROM pairs p JOIN sessions s "
            "ON s.session = p.session ORDER BY p.session, p.idx")]
    return StoreView(labels, oracle, pairs)
