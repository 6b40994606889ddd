"""What the human part's tests share: HTTP requests to the label service, a published label store, a person's
steps on the page (open a pair, post a label) and a label store of the first schema."""
import json
import sqlite3
import time
import urllib.error
import urllib.request

from drq_pref.foundations.folder import Folder
from drq_pref.human.clips import render_clip, write_filmstrip
from drq_pref.human.label_db import LabelDB
from drq_pref.human.service import LabelService

SEGMENT = 5


def request(url, body=None, raw=None, headers=None):
    data = raw if raw is not None else (json.dumps(body).encode() if body is not None else None)
    req = urllib.request.Request(url, data=data, headers={"Content-Type": "application/json", **(headers or {})})
    try:
        with urllib.request.urlopen(req, timeout=10) as res:
            return res.status, res.read()
    except urllib.error.HTTPError as err:
        return err.code, err.read()


def published(tmp_path, episode, criteria, steps, size, **session):
    """A label store with one session of two pairs (starts 0/10 and 5/20), its clips `steps` frames of `size`
    pixels, and a label service serving it."""
    env, buffer = episode
    clips = Folder.open(tmp_path / "labels" / "clips", create=True)
    db = LabelDB.at(tmp_path / "labels" / "labels.sqlite")
    db.set_meta(task="cartpole_balance", method="pebble", fps=20, segment=SEGMENT, criteria=criteria)
    pairs = []
    for i, (a, b) in enumerate([(0, 10), (5, 20)]):
        names = [f"s0001_{i:03d}_{side}.jpg" for side in (1, 2)]
        for name, start in zip(names, (a, b)):
            write_filmstrip(render_clip(env, buffer, start, steps, size), clips, name)
        pairs.append((a, b, *names))
    db.publish(1, 1000, pairs, **session)
    return LabelService(tmp_path, port=0).start(), db


def wait_for(predicate, proc, timeout=240, what="the run"):
    deadline = time.time() + timeout
    while not predicate():
        if proc is not None and proc.poll() is not None:
            raise AssertionError(f"{what} ended early ({proc.returncode}): {proc.stderr.read()[-3000:]}")
        assert time.time() < deadline, f"timed out waiting for {what}"
        time.sleep(0.2)


def post_label(url, pair_id, choice, who="bot"):
    req = urllib.request.Request(url + "api/label", headers={"Content-Type": "application/json"},
                                 data=json.dumps({"pair_id": pair_id, "choice": choice, "annotator": who}).encode())
    return urllib.request.urlopen(req, timeout=10).status


def open_pair(url, who="bot"):
    leased = urllib.request.Request(url + f"api/next?annotator={who}", data=b"{}", method="POST",
                                    headers={"Content-Type": "application/json"})
    return json.load(urllib.request.urlopen(leased, timeout=10))["pair"]


OLD_SCHEMA = """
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


def old_store(path):
    """A store written by the first schema: two sessions, three answered pairs (one skipped), one open."""
    with sqlite3.connect(path) as db:
        db.executescript(OLD_SCHEMA)
        db.executemany("INSERT INTO meta VALUES (?, ?)", [("task", "cartpole_balance"), ("segment", "5")])
        db.executemany("INSERT INTO sessions VALUES (?, ?, ?, ?)", [(1, 1000, 10.0, 20.0), (2, 2000, 30.0, None)])
        db.executemany("INSERT INTO pairs VALUES (?, ?, ?, ?, ?, ?, ?)",
                       [(1, 1, 0, 0, 10, "a1", "a2"), (2, 1, 1, 5, 20, "b1", "b2"), (3, 2, 0, 7, 30, "c1", "c2"),
                        (4, 2, 1, 8, 31, "d1", "d2")])
        db.executemany("INSERT INTO labels VALUES (?, ?, ?, ?)",
                       [(1, "left", "ana", 11.5), (2, "skip", "ben", 12.25), (3, "equal", "ana", 31.0)])


def label_cli(*args):
    """drq-pref-label in this process: (exit status, stdout)."""
    from contextlib import redirect_stdout
    from io import StringIO

    from drq_pref.cli.label import main as label_main

    out = StringIO()
    with redirect_stdout(out):
        try:
            label_main([str(a) for a in args])
            code = 0
        except SystemExit as exit_:
            code = exit_.code
    return code, out.getvalue()
