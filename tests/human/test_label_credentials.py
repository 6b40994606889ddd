"""Per-annotator links: the label service knows who answers (issue 32, item 4).

Each attack found on the shared-token service, tried again on the real service over a real socket with a real
SQLite store, on loopback and on another address with the token: each is refused with its status and reason, and
the store and the leases are as they were. Then the command that issues links, the store's migration, and a real
browser in which two people with their own links label with k = 2 while a third client is refused.
"""
import json
import re
import sqlite3

import pytest
from label_helpers import label_cli, published, request

from drq_pref.foundations.folder import Folder
from drq_pref.human import label_db
from drq_pref.human.label_db import LabelDB
from drq_pref.human.service import LEASED_PAGES, NEEDS_LINK, LabelService

PAIRS = 4


class Site:
    """The API as a client sees it: the page's address (on 0.0.0.0 reached at 127.0.0.1), the token where the
    service has one (every request carries it: the attacker knows the shared token), and a key or none."""

    def __init__(self, svc: LabelService):
        self.svc = svc
        self.base = svc.url.split("?")[0].replace("0.0.0.0", "127.0.0.1")

    def _url(self, path, key, **query):
        query = {**({"token": self.svc.token} if self.svc.token else {}), **({"key": key} if key else {}), **query}
        return self.base + path + ("?" + "&".join(f"{k}={v}" for k, v in query.items()) if query else "")

    def next(self, key=None, **query):
        """POST /api/next: (status, JSON body)."""
        status, body = request(self._url("api/next", key, **query), body={})
        return status, json.loads(body)

    def label(self, pair_id, choice="left", key=None, **fields):
        """POST /api/label: (status, the error or None)."""
        status, body = request(self._url("api/label", key), {"pair_id": pair_id, "choice": choice, **fields})
        return status, json.loads(body).get("error")


def store(path, k, pairs=PAIRS):
    """A label store with one open session of `pairs` pairs to be answered `k` times each (clip files are not
    needed by the API's leases and labels)."""
    (path / "labels").mkdir()
    db = LabelDB.at(path / "labels" / "labels.sqlite")
    db.set_meta(task="cartpole_balance", method="pebble", fps=20, segment=5, criteria="[]", labels_per_pair=k)
    db.publish(1, 1000, [(i, 10 + i, f"c{i}_1.jpg", f"c{i}_2.jpg") for i in range(pairs)], labels_per_pair=k)
    return db


@pytest.fixture(params=["127.0.0.1", "0.0.0.0"], ids=["loopback", "another-address-with-token"])
def host(request):
    return request.param


def serve(tmp_path, host, k, names=("ana", "ben", "cy", "mallory")):
    """The store, links for `names` (name -> key), and the service on `host`."""
    db = store(tmp_path, k)
    keys = {name: db.add_annotator(name) for name in names}
    return db, keys, LabelService(tmp_path, host=host, port=0).start()


def nothing_changed(db, svc, leases=None):
    """No label in the store, and the leases as given (none by default)."""
    assert db.labels() == {} and svc._leases == (leases or {})


def test_one_client_cannot_vote_on_a_pair_it_was_not_served_under_several_names(tmp_path, host):
    """The attack: k = 3, one client posts three labels for a pair it never leased, under three names, and got
    200 three times. Now: without a link 401, with its own link under other names 403, under its own name 409."""
    db, keys, svc = serve(tmp_path, host, k=3)
    site = Site(svc)
    try:
        pair = db.pairs(1)[0].id
        for name in ("x1", "x2", "x3"):
            status, error = site.label(pair, annotator=name)
            assert (status, error) == (401, NEEDS_LINK)
            status, error = site.label(pair, key=keys["mallory"], annotator=name)
            assert status == 403 and error == "this link labels as mallory only"
        status, error = site.label(pair, key=keys["mallory"])
        assert status == 409 and f"pair {pair} is not held for mallory" in error
        nothing_changed(db, svc)
    finally:
        svc.stop()


def test_a_name_cannot_be_squatted_and_its_owner_still_votes(tmp_path, host):
    """The attack: someone labels under a real annotator's name first, and that person's own vote is 409. Now the
    squatter is refused (no link: 401; another's link name on its own link: 403), leasing as her too, and
    ana's own vote, on the pair her page holds, is accepted as hers."""
    db, keys, svc = serve(tmp_path, host, k=3)
    site = Site(svc)
    try:
        pair = db.pairs(1)[0].id
        assert site.next(annotator="ana", client="squat")[0] == 401
        assert site.next(key=keys["mallory"], annotator="ana", client="squat")[0] == 403
        assert site.label(pair, annotator="ana")[0] == 401
        assert site.label(pair, key=keys["mallory"], annotator="ana")[0] == 403
        nothing_changed(db, svc)
        status, body = site.next(key=keys["ana"], client="ana-page")
        assert status == 200 and body["pair"]["id"] == pair and body["you"] == "ana"
        assert site.label(pair, "right", key=keys["ana"], annotator="ana") == (200, None)
        assert [a.annotator for a in db.labels(1)[1][0]] == ["ana"]
        # nor can a link read ana's answer before giving its own: the export is the operator's
        assert request(site._url("api/export.csv", keys["mallory"]))[0] == 403
    finally:
        svc.stop()


def test_invented_names_cannot_skip_pairs_out_of_training(tmp_path, host):
    """The attack: k = 3, invented names answer `skip` on every open pair, so every pair had its three answers and
    was dropped from training. Now invented names are 401, and one link's skip is one answer of three."""
    db, keys, svc = serve(tmp_path, host, k=3)
    site = Site(svc)
    try:
        for pair in db.pairs(1):
            for name in ("skip1", "skip2", "skip3"):
                assert site.label(pair.id, "skip", annotator=name)[0] == 401
        nothing_changed(db, svc)
        mine = site.next(key=keys["mallory"], client="m")[1]["pair"]["id"]
        assert site.label(mine, "skip", key=keys["mallory"]) == (200, None)
        assert site.label(mine, "skip", key=keys["mallory"])[0] == 409  # her one answer is in
        assert db.answers(1) == {} and [n for _, n in db.open_pairs()] == [2, 3, 3, 3]  # still open, not dropped
    finally:
        svc.stop()


def test_a_flood_of_page_ids_holds_a_bounded_number_of_pairs(tmp_path, host):
    """The attack: 18 invented page ids leased every pair, and an honest page got none for the lease's 120 s.
    Now without a link the flood leases nothing (401); with a link of its own, each new page id takes over that
    link's oldest lease: it holds LEASED_PAGES pairs at most, and ana's page gets a pair at once."""
    db, keys, svc = serve(tmp_path, host, k=1)
    site = Site(svc)
    try:
        for i in range(18):
            assert site.next(client=f"flood-{i}", annotator=f"flood-{i}")[0] == 401
        nothing_changed(db, svc)
        for i in range(18):
            assert site.next(key=keys["mallory"], client=f"flood-{i}")[0] == 200
        held = {pair for pair, pages in svc._leases.items() for who, _ in pages.values() if who == "mallory"}
        assert len(held) == LEASED_PAGES == 2
        status, body = site.next(key=keys["ana"], client="ana-page")
        assert status == 200 and body["pair"]["id"] not in held
        # a page taken over that asks again takes over the oldest in turn: still two, and it labels what it holds
        again = site.next(key=keys["mallory"], client="flood-0")[1]["pair"]
        assert len({p for p, pages in svc._leases.items() for w, _ in pages.values() if w == "mallory"}) == 2
        assert site.label(again["id"], key=keys["mallory"]) == (200, None)
        assert db.answers(1) == {again["idx"]: "left"}
    finally:
        svc.stop()


def test_a_key_labels_only_the_pair_its_page_holds_and_a_void_key_nothing(tmp_path, host, monkeypatch):
    """A key replayed on another pair (one held by ben, one held by nobody) is 409; a pair whose hold ran out is
    409; a wrong, removed or rotated-away key is 401; nothing is written."""
    from drq_pref.human import service as service_module

    db, keys, svc = serve(tmp_path, host, k=1)
    site = Site(svc)
    try:
        mine = site.next(key=keys["ana"], client="a")[1]["pair"]["id"]
        bens = site.next(key=keys["ben"], client="b")[1]["pair"]["id"]
        free = next(p.id for p in db.pairs(1) if p.id not in (mine, bens))
        for pair in (bens, free):
            status, error = site.label(pair, key=keys["ana"])
            assert status == 409 and "not held for ana" in error
        leases = {pair: dict(pages) for pair, pages in svc._leases.items()}
        for key in ("not-a-key", keys["ana"][:-1], "k" * 5000):
            assert site.label(mine, key=key)[0] == 401
        db.remove_annotator("cy")
        assert site.next(key=keys["cy"], client="c")[0] == 401
        db.add_annotator("ben", rotate=True)
        status, error = site.label(bens, key=keys["ben"])
        assert status == 401 and "not valid" in error
        nothing_changed(db, svc, leases)
        monkeypatch.setattr(service_module, "LEASE_SECONDS", -1.0)  # ana's hold has run out
        status, error = site.label(mine, key=keys["ana"])
        assert status == 409 and "not held for ana" in error
        nothing_changed(db, svc, leases)
    finally:
        svc.stop()


def test_more_than_one_label_a_pair_needs_links_and_links_work_as_they_are_added(tmp_path):
    """k = 2 and no link issued: every lease and label is 401 with why, whatever name is given; a link added while
    the service runs works at the next request; with k = 1 and no link a typed name still labels (as before)."""
    db = store(tmp_path, k=2)
    svc = LabelService(tmp_path, port=0).start()
    site = Site(svc)
    try:
        assert site.next(annotator="ana") == (401, {"error": NEEDS_LINK})
        assert site.label(db.pairs(1)[0].id, annotator="ana") == (401, NEEDS_LINK)
        assert request(site.base + "api/progress")[0] == 401
        assert request(site.base)[0] == 200  # the page itself: it says why (the browser test reads it)
        nothing_changed(db, svc)
        key = db.add_annotator("ana")
        status, body = site.next(key=key, client="p")
        assert status == 200 and body["you"] == "ana"
        assert site.label(body["pair"]["id"], key=key) == (200, None)
    finally:
        svc.stop()
    one = tmp_path / "k1"
    one.mkdir()
    db = store(one, k=1)
    svc = LabelService(one, port=0).start()
    try:
        status, body = Site(svc).next(annotator="ana")
        assert status == 200 and body["you"] is None
        assert Site(svc).label(body["pair"]["id"], annotator="ana") == (200, None)
    finally:
        svc.stop()


# ---------------------------------------------------------------------------------------------- the command


def one_line(capsys, code, pattern):
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and err[0].startswith("drq-pref-label: error: "), err
    assert re.search(pattern, err[0]), err[0]


def test_the_command_issues_lists_rotates_and_removes_links(tmp_path, capsys):
    """--add-annotator prints the link (at the address its --host and --port give, never one read from the run)
    and keeps only the key's hash; --list-annotators, --rotate and --remove-annotator."""
    run = tmp_path / "run"
    run.mkdir()
    code, out = label_cli(run, "--add-annotator", "ana")
    assert code == 0
    link = re.search(r"ana's link: (http://127\.0\.0\.1:8765/\?key=(\S+))", out)
    assert link
    key = link.group(2)
    with sqlite3.connect(run / "labels" / "labels.sqlite") as con:
        (stored,) = con.execute("SELECT key_sha256 FROM annotators WHERE name = 'ana'").fetchone()
        assert key not in json.dumps(con.execute("SELECT * FROM annotators").fetchall()) and len(stored) == 64
    svc = LabelService(run, port=0).start()
    try:
        code, out = label_cli(run, "--add-annotator", "ben.b@lab", "--port", svc.server.server_address[1])
        base = svc.url
        link = re.search(r"ben\.b@lab's link: (\S+)", out).group(1)
        assert code == 0 and link.startswith(base + "?key=")
        status, body = request(link.replace("/?", "/api/next?client=p&"), body={})
        assert status == 200 and json.loads(body)["you"] == "ben.b@lab"
        code, out = label_cli(run, "--add-annotator", "ana", "--rotate")
        assert code == 0 and LabelDB.at(svc.db.path).annotator_of(key) is None
        code, out = label_cli(run, "--list-annotators")
        assert code == 0 and [line.split("\t")[0] for line in out.splitlines()] == ["ana", "ben.b@lab"]
        code, out = label_cli(run, "--remove-annotator", "ben.b@lab")
        assert code == 0 and request(link.replace("/?", "/api/progress?"))[0] == 401
    finally:
        svc.stop()


@pytest.mark.parametrize("args, pattern", [
    (["--add-annotator", "ana"], r"ana has a link already; --rotate issues a new one"),
    (["--add-annotator", "bo b"], r"an annotator's name is 1 to 64 letters.*'bo b'"),
    (["--add-annotator", ""], r"an annotator's name is"),
    (["--add-annotator", "=HYPERLINK(1)"], r"an annotator's name is"),
    (["--add-annotator", "x" * 65], r"an annotator's name is"),
    (["--add-annotator", "cy", "--rotate"], r"cy has no link to rotate"),
    (["--rotate"], r"--rotate goes with --add-annotator"),
    (["--remove-annotator", "nobody"], r"no annotator 'nobody' has a link here"),
])
def test_bad_annotator_commands_are_one_line_and_exit_2(tmp_path, capsys, args, pattern):
    run = tmp_path / "run"
    run.mkdir()
    assert label_cli(run, "--add-annotator", "ana")[0] == 0
    capsys.readouterr()
    before = LabelDB.at(run / "labels" / "labels.sqlite").annotators()
    code, _ = label_cli(run, *args)
    one_line(capsys, code, pattern)
    assert LabelDB.at(run / "labels" / "labels.sqlite").annotators() == before


def test_not_a_run_directory_is_one_line(tmp_path, capsys):
    code, _ = label_cli(tmp_path / "nowhere", "--add-annotator", "ana")
    one_line(capsys, code, r"is not a run directory")
    assert not (tmp_path / "nowhere").exists()


# ---------------------------------------------------------------------------------------------- the store
def version_2(path):
    """A store as version 2 wrote it: today's schema less the annotators table, a session and an answer."""
    db = store(path, k=2)
    db.submit(db.pairs(1)[0].id, "left", "ana")
    with sqlite3.connect(db.path) as con:
        con.execute("DROP TABLE annotators")
        con.execute("UPDATE meta SET value = '2' WHERE key = 'schema_version'")
    return db.path


def tables(path):
    with sqlite3.connect(path) as con:
        return sorted(sql for (sql,) in con.execute("SELECT sql FROM sqlite_master WHERE type = 'table'"))


def test_an_older_store_gains_the_annotators_table_in_place(tmp_path, monkeypatch):
    """A version 2 store opens as version 3 with an empty annotators table and every row kept; a migration that
    fails half way leaves it version 2, whole; a version 1 store goes straight to 3."""
    from label_helpers import old_store

    path = version_2(tmp_path)
    before = tables(path)
    monkeypatch.setattr(label_db, "SCHEMA", (*label_db.SCHEMA, "SELECT no_such_column FROM annotators"))
    with pytest.raises(sqlite3.OperationalError):
        LabelDB.at(path)
    assert tables(path) == before  # no table added, the version unchanged
    monkeypatch.undo()
    db = LabelDB.at(path)
    assert db.meta()["schema_version"] == "3" and db.annotators() == [] and len(tables(path)) == len(before) + 1
    assert [a.annotator for a in db.labels(1)[1][0]] == ["ana"]
    assert db.needs_links()  # k = 2: a link is needed, though none is issued yet
    db.add_annotator("ana")
    assert LabelDB.at(path).meta()["schema_version"] == "3" and [n for n, _ in LabelDB.at(path).annotators()] == ["ana"]
    old = tmp_path / "v1.sqlite"
    old_store(old)
    assert LabelDB.at(old).meta()["schema_version"] == "3" and LabelDB.at(old).annotators() == []


# a view of 5M rows made drq-pref-report run past 120 s and 2.8 GB, the export 1.8 GB / 32 s; each of these crafted
# stores is refused before a row of it is read, in one line
CRAFTED = {
    "labels-is-a-view": ["DROP TABLE labels",
                         "CREATE VIEW labels AS WITH RECURSIVE n(i) AS (SELECT 1 UNION ALL SELECT i + 1 FROM n "
                         "LIMIT 5000000) SELECT 1 AS pair_id, 'x' || i AS annotator, 'left' AS choice, "
                         "1.0 * i AS submitted FROM n"],
    "a-trigger": ["CREATE TRIGGER grow AFTER INSERT ON labels BEGIN INSERT INTO meta "
                  "SELECT hex(randomblob(8)), 'x' FROM pairs; END"],
    "another-table": ["CREATE TABLE extra (x)"],
    "another-index": ["CREATE INDEX by_choice ON labels (choice)"],
    "a-generated-column": ["DROP TABLE labels",
                           "CREATE TABLE labels (pair_id INTEGER NOT NULL, annotator TEXT NOT NULL, choice TEXT NOT "
                           "NULL, submitted REAL NOT NULL, pad BLOB AS (zeroblob(100000000)), "
                           "PRIMARY KEY (pair_id, annotator))"],
    "a-name-over-lines": ['CREATE VIEW "v\nline two" AS SELECT 1'],
}


def schema_of(path):
    with sqlite3.connect(path) as con:
        return con.execute("SELECT type, name, sql FROM sqlite_master ORDER BY name").fetchall()


@pytest.mark.parametrize("craft", CRAFTED.values(), ids=CRAFTED.keys())
def test_a_crafted_store_is_refused_in_one_line_at_once(tmp_path, capsys, craft):
    """read_store (the report, --export-dataset) and LabelDB (the service, --export, the trainer) refuse a store
    holding a view, a trigger or a table or index no drq_pref writes: one line, well under a second, the file
    untouched; the report leaves the run's annotators out, the commands exit 2 with the line."""
    import time
    from types import SimpleNamespace

    from drq_pref.cli.label import human_labels
    from drq_pref.foundations.errors import DrqPrefError
    from drq_pref.report.agreement import annotators

    db = store(tmp_path, k=1)
    db.submit(db.pairs(1)[0].id, "left", "ana")
    with sqlite3.connect(db.path) as con:
        for statement in craft:
            con.execute(statement)
    before = schema_of(db.path)
    for open_ in (lambda path: label_db.read_store(Folder.open(path.parent), path.name), LabelDB.at):
        started = time.monotonic()
        with pytest.raises(sqlite3.Error) as refused:
            open_(db.path)
        assert time.monotonic() - started < 0.5, open_
        assert isinstance(refused.value, DrqPrefError) and "\n" not in str(refused.value)
        assert "no drq_pref writes" in str(refused.value) or "not as any drq_pref writes it" in str(refused.value)
    assert schema_of(db.path) == before
    started = time.monotonic()
    assert annotators(SimpleNamespace(path=tmp_path)) is None
    with pytest.raises(DrqPrefError, match="is not a label store this version reads"):
        human_labels(tmp_path, None)
    code, _ = label_cli(tmp_path, "--export", tmp_path / "out.csv")
    one_line(capsys, code, r"labels\.sqlite is not a label store this version opens: it")
    assert time.monotonic() - started < 1.0 and not (tmp_path / "out.csv").exists()


def test_every_query_over_a_store_has_a_budget(tmp_path, monkeypatch):
    """Defence in depth behind the shape check: a query that would run for ever on a store's connection, the
    live store's or the read-only reader's, is interrupted at STORE_SECONDS (an error, then one line), and a
    value past MAX_VALUE is refused rather than built; the store still opens and works afterwards."""
    import time

    db = store(tmp_path, k=1)
    monkeypatch.setattr(label_db, "STORE_SECONDS", 0.3)
    endless = "WITH RECURSIVE n(i) AS (SELECT 1 UNION ALL SELECT i + 1 FROM n) SELECT count(*) FROM n"
    for connect in (db._connect, lambda: label_db._reader(db.folder, db.name)):
        started = time.monotonic()
        with connect() as con, pytest.raises(sqlite3.OperationalError, match="interrupted"):
            con.execute(endless).fetchone()
        assert time.monotonic() - started < 2.0
        with connect() as con, pytest.raises(sqlite3.DataError, match="too big"):
            con.execute("SELECT randomblob(?)", (label_db.MAX_VALUE + 1,)).fetchone()
    monkeypatch.undo()
    assert LabelDB.at(db.path).pairs(1) and label_db.read_store(db.folder, db.name).pairs


# ---------------------------------------------------------------------------------------------- in a browser
# what each person answers to each pair, by its place in the session
CHOICES = {"ana": ["left", "right", "left", "equal"], "ben": ["left", "right", "right", "equal"]}
KEYS = {"left": "ArrowLeft", "right": "ArrowRight", "equal": "ArrowUp", "skip": "s"}


def test_two_people_with_their_own_links_label_while_a_third_client_is_refused(tmp_path, episode):  # noqa: F811
    """k = 2 and four pairs. Before any link is issued, the page says to ask for one. Two links are then issued
    while the service runs (the command), and a third to mallory, who attacks over HTTP: no credential (401),
    ana's name (403), a pair her pages do not hold (409), a flood of page ids (she holds LEASED_PAGES pairs, no
    more), and her link is then taken away (her holds with it). Ana and Ben label every pair in their own
    browsers, each page showing whose link it is; the store holds their eight answers only, and each pair's
    aggregate is theirs."""
    from playwright import sync_api

    from drq_pref.human.agreement import aggregate
    from drq_pref.human.browser import launch

    env, buffer = episode
    svc, db = published(tmp_path, episode, "[]", 4, 16, labels_per_pair=2)
    pairs = db.pairs(1)  # `published` makes two pairs: two more, with clips of their own, for the flood to hit
    with sqlite3.connect(db.path) as con:
        con.executemany("INSERT INTO pairs (session, idx, start_1, start_2, clip_1, clip_2) VALUES (1, ?, ?, ?, ?, ?)",
                        [(i, 0, 10, pairs[i - 2].clip_1, pairs[i - 2].clip_2) for i in (2, 3)])
    pairs = db.pairs(1)
    site = Site(svc)
    try:
        with sync_api.sync_playwright() as pw:
            browser = launch(pw)
            anonymous = browser.new_page()
            anonymous.goto(svc.url)
            anonymous.wait_for_selector("#error:has-text('ask the person running this for your own link')",
                                        timeout=30_000)
            links = {}
            for who in (*CHOICES, "mallory"):
                code, out = label_cli(tmp_path, "--add-annotator", who, "--port", svc.server.server_address[1])
                assert code == 0
                links[who] = re.search(r"'s link: (\S+)", out).group(1)
            mallory = links["mallory"].split("key=")[1]
            assert site.next(annotator="mallory")[0] == 401
            assert site.next(key=mallory, annotator="ana")[0] == 403
            for i in range(18):
                assert site.next(key=mallory, client=f"flood-{i}")[0] == 200
            flooded = {p for p, pages in svc._leases.items() for w, _ in pages.values() if w == "mallory"}
            assert len(flooded) == LEASED_PAGES
            not_hers = next(p.id for p in pairs if p.id not in flooded)
            assert site.label(not_hers, key=mallory)[0] == 409
            assert site.label(not_hers, annotator="ana")[0] == 401
            assert site.label(not_hers, key=mallory, annotator="ben")[0] == 403
            assert db.labels() == {}

            pages = {}
            for who in CHOICES:  # a context each: their own storage, as two people's browsers
                page = browser.new_context().new_page()
                page.goto(links[who])
                page.wait_for_selector(f"#who:has-text('labelling as {who}')", timeout=30_000)
                page.wait_for_selector("#status:has-text('of session 1')", timeout=30_000)  # a pair, despite the flood
                assert not page.is_visible("#annotator")
                pages[who] = page
            # her two holds still take one of each pair's two places: the person running this takes her link away
            # (the command, while the service runs), and her holds go with it
            assert label_cli(tmp_path, "--remove-annotator", "mallory")[0] == 0
            assert site.next(key=mallory, client="flood-17")[0] == 401
            done = {who: [] for who in CHOICES}
            while any(len(d) < len(pairs) for d in done.values()):
                for who, page in pages.items():
                    if len(done[who]) == len(pairs):
                        continue
                    page.wait_for_function(
                        "done => { const m = /pair (\\d+) of session 1/.exec(document.getElementById('status')"
                        ".textContent); return m && !done.includes(Number(m[1]) - 1); }", arg=done[who],
                        timeout=30_000)
                    idx = int(re.search(r"pair (\d+) of", page.inner_text("#status")).group(1)) - 1
                    page.keyboard.press(KEYS[CHOICES[who][idx]])
                    page.wait_for_function(f"() => !document.getElementById('status').textContent"
                                           f".includes('pair {idx + 1} of session 1')", timeout=30_000)
                    done[who].append(idx)
            for page in pages.values():
                page.wait_for_selector("#waiting:not([hidden])", timeout=30_000)
            assert not any(w == "mallory" for pages_ in svc._leases.values() for w, _ in pages_.values())
            browser.close()
    finally:
        svc.stop()
    given = db.labels(1)[1]
    assert {(i, a.annotator, a.choice) for i, answers in given.items() for a in answers} == {
        (i, who, choice) for who, choices in CHOICES.items() for i, choice in enumerate(choices)}
    assert db.answers(1) == {i: aggregate([CHOICES["ana"][i], CHOICES["ben"][i]]) for i in range(len(pairs))}
    assert db.answers(1) == {0: "left", 1: "right", 2: "equal", 3: "equal"}
