"""The label service's API, against the real service on a real socket, with clips rendered from a real task."""
import json
import sqlite3

import cv2
import numpy as np
import pytest

from drq_pref.foundations.errors import DrqPrefError
from drq_pref.foundations.folder import Folder
from drq_pref.human.clips import render_clip, write_filmstrip
from drq_pref.human.label_db import LabelDB
from drq_pref.human.service import LabelService
from label_helpers import SEGMENT, published, request

def next_pair(svc, who="ana"):
    status, body = request(svc.url + f"api/next?annotator={who}", body={})  # a lease is a POST
    assert status == 200
    return json.loads(body)


@pytest.fixture
def service(tmp_path, episode):
    svc, db = published(tmp_path, episode, json.dumps(["upright"]), SEGMENT, 48)
    yield svc, db, tmp_path
    svc.stop()


def test_a_clip_is_a_filmstrip_of_the_segment_at_human_size(service):
    svc, _, _ = service
    pair = next_pair(svc)["pair"]
    status, data = request(svc.url.rstrip("/") + pair["clip_1"])
    assert status == 200
    image = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
    assert image.shape == (48, 48 * SEGMENT, 3) and image.std() > 5  # SEGMENT real frames, not a blank


def test_labels_are_stored_with_who_and_when_and_progress_counts_them(service):
    svc, db, _ = service
    body = next_pair(svc)
    assert body["meta"]["task"] == "cartpole_balance" and json.loads(body["meta"]["criteria"]) == ["upright"]
    assert body["progress"]["published"] == 2 and body["progress"]["answered"] == 0
    first = body["pair"]
    assert request(svc.url + "api/label", {"pair_id": first["id"], "choice": "right", "annotator": "ana"})[0] == 200
    second = next_pair(svc, "ben")["pair"]
    assert second["id"] != first["id"]
    assert request(svc.url + "api/label", {"pair_id": second["id"], "choice": "skip", "annotator": "ben"})[0] == 200
    assert db.answers(1) == {0: "right", 1: "skip"}
    with sqlite3.connect(db.path) as con:
        rows = con.execute("SELECT annotator, submitted FROM labels ORDER BY pair_id").fetchall()
    assert [r[0] for r in rows] == ["ana", "ben"] and all(r[1] > 1e9 for r in rows)
    assert next_pair(svc)["pair"] is None
    status, csv_text = request(svc.url + "api/export.csv")
    assert status == 200 and csv_text.decode().splitlines()[1].startswith("1,1000,0,0,10,right,ana,")


def test_two_annotators_get_different_pairs(service):
    svc, _, _ = service
    first = next_pair(svc, "ana")["pair"]["id"]
    assert first != next_pair(svc, "ben")["pair"]["id"]
    # both open pairs are held: without links a hold is a courtesy, and cy takes the one held longest
    assert next_pair(svc, "cy")["pair"]["id"] == first


@pytest.mark.parametrize("body, status, reason", [
    ({"pair_id": 1, "choice": "maybe", "annotator": "ana"}, 400, "choice must be one of"),
    ({"pair_id": "1", "choice": "left", "annotator": "ana"}, 400, "pair_id must be a positive integer"),
    ({"pair_id": 99, "choice": "left", "annotator": "ana"}, 404, "no pair 99"),
    ({"pair_id": 1, "choice": "left", "annotator": ""}, 400, "annotator must be"),
    ({"pair_id": 1, "choice": "left", "annotator": "ana", "extra": 1}, 400, "JSON object"),
    ([1, 2], 400, "JSON object"),
])
def test_bad_submissions_are_4xx_and_change_nothing(service, body, status, reason):
    svc, db, _ = service
    got, text = request(svc.url + "api/label", body)
    assert got == status and reason in json.loads(text)["error"]
    assert db.answers(1) == {}


def test_duplicate_late_and_garbled_submissions(service):
    svc, db, _ = service
    label = {"pair_id": 1, "choice": "left", "annotator": "ana"}
    assert request(svc.url + "api/label", label)[0] == 200
    status, text = request(svc.url + "api/label", {**label, "choice": "right"})
    assert status == 409 and "already labelled" in json.loads(text)["error"]
    db.close_session(1)
    status, text = request(svc.url + "api/label", {"pair_id": 2, "choice": "left", "annotator": "ana"})
    assert status == 409 and "closed" in json.loads(text)["error"]
    assert request(svc.url + "api/label", raw=b"{not json")[0] == 400
    assert request(svc.url + "api/label", raw=b"x" * 5000)[0] == 413
    assert db.answers(1) == {0: "left"}


@pytest.mark.parametrize("path", ["clips/../labels.sqlite", "clips/%2e%2e/labels.sqlite", "clips/s0001_000_1.jpg/..",
                                  "clips/nothing.jpg", "labels/labels.sqlite", "api/nothing"])
def test_nothing_outside_the_clips_is_served(service, path):
    svc, _, _ = service
    assert request(svc.url + path)[0] == 404


def test_any_other_address_needs_the_token(tmp_path):
    svc = LabelService(tmp_path, host="0.0.0.0", port=0).start()
    try:
        assert svc.token and f"?token={svc.token}" in svc.url
        base = svc.url.split("?")[0].replace("0.0.0.0", "127.0.0.1")
        assert request(base + "api/progress")[0] == 401
        assert request(base + "api/progress?token=wrong")[0] == 401
        assert request(base + "api/progress", headers={"X-Label-Token": svc.token})[0] == 200
        assert request(base + f"?token={svc.token}")[0] == 200
    finally:
        svc.stop()


def test_a_taken_port_is_one_clear_error(tmp_path):
    svc = LabelService(tmp_path, port=0).start()
    try:
        with pytest.raises(DrqPrefError, match="cannot listen on 127.0.0.1"):
            LabelService(tmp_path, port=svc.server.server_address[1])
    finally:
        svc.stop()


def raw(svc, method, path, body=b"", headers=()):
    """One request with exactly these headers (http.client adds no Content-Type or Host of its own)."""
    import http.client

    host, port = svc.server.server_address[:2]
    con = http.client.HTTPConnection(host, port, timeout=10)
    con.putrequest(method, path, skip_host=True, skip_accept_encoding=True)
    for name, value in headers:
        con.putheader(name, value)
    con.endheaders(body)
    res = con.getresponse()
    return res.status, res.read()


LOCAL = ("Host", "127.0.0.1")
JSON = ("Content-Type", "application/json")


@pytest.mark.parametrize("method, path, body, headers, status", [
    ("POST", "/api/label", b'{"pair_id": 1, "choice": "left", "annotator": "a"}', [LOCAL, ("Content-Type", "text/plain"),
                                                                                  ("Content-Length", "50")], 415),
    ("POST", "/api/label", b"[" * 3000, [LOCAL, JSON, ("Content-Length", "3000")], 400),  # nested past recursion
    ("POST", "/api/label", b"{}", [LOCAL, JSON, ("Content-Length", "\u00b2")], 411),
    ("POST", "/api/label", b"{}", [LOCAL, JSON, ("Content-Length", "9" * 5000)], 413),  # past int()'s 4300 digits
    ("POST", "/api/label", json.dumps({"pair_id": 2**70, "choice": "left", "annotator": "a"}).encode(),
     [LOCAL, JSON], 400),
    ("GET", "/clips/a%00.jpg", b"", [LOCAL], 404),
    ("GET", "/api/progress", b"", [("Host", "evil.example:80")], 403),  # DNS rebinding
])
def test_odd_requests_get_an_answer_not_a_crash(service, method, path, body, headers, status):
    svc, db, _ = service
    if method == "POST" and not any(k == "Content-Length" for k, _ in headers):
        headers = [*headers, ("Content-Length", str(len(body)))]
    got, text = raw(svc, method, path, body, headers)
    assert got == status and "error" in json.loads(text)
    assert db.answers(1) == {}
    assert raw(svc, "GET", "/api/progress", headers=[LOCAL])[0] == 200  # and it still serves


def test_trickling_clients_cannot_tie_the_service_up(tmp_path, episode):
    """40 clients each sending a request a byte at a time, more than the service takes at once: each new one takes
    the place of the oldest without its headers, the others are cut at the headers' deadline, descriptors stay
    bounded, and an annotator who keeps trying labels every pair."""
    import os
    import socket
    import threading
    import time

    env, buffer = episode
    (tmp_path / "labels" / "clips").mkdir(parents=True)
    db = LabelDB.at(tmp_path / "labels" / "labels.sqlite")
    db.set_meta(task="cartpole_balance", method="pebble", fps=20, segment=SEGMENT, criteria="[]")
    names = ["s0001_000_1.jpg", "s0001_000_2.jpg"]
    for name, start in zip(names, (0, 10)):
        write_filmstrip(render_clip(env, buffer, start, SEGMENT, 48),
                        Folder.open(tmp_path / "labels" / "clips", create=True), name)
    db.publish(1, 1000, [(0, 10, *names)])
    svc = LabelService(tmp_path, port=0, connections=8, request_seconds=2.0).start()
    port = svc.server.server_address[1]
    fds_before = len(os.listdir("/proc/self/fd"))
    stop = threading.Event()

    def trickle():
        while not stop.is_set():
            try:
                with socket.create_connection(("127.0.0.1", port), timeout=5) as s:
                    for byte in b"GET /api/progress HTTP/1.1\r\nHost: 127.0.0.1\r\n":
                        if stop.is_set():
                            return
                        s.sendall(bytes([byte]))
                        time.sleep(0.3)
            except OSError:
                time.sleep(0.05)  # cut or refused: try again, as a hostile client would

    clients = [threading.Thread(target=trickle, daemon=True) for _ in range(40)]
    for c in clients:
        c.start()
    time.sleep(1.0)
    assert len(os.listdir("/proc/self/fd")) - fds_before < 8 + 40 + 10  # the clients' own sockets and the service's
    labelled, deadline = False, time.time() + 60
    while not labelled and time.time() < deadline:  # the page retries, as this does
        try:
            pair = next_pair(svc)["pair"]
            status, _ = request(svc.url + "api/label", {"pair_id": pair["id"], "choice": "left", "annotator": "ana"})
            labelled = status == 200
        except (AssertionError, OSError):
            time.sleep(0.2)
    stop.set()
    svc.stop()
    assert labelled and db.progress()["answered"] == 1


def linked(tmp_path, pairs=2):
    """A label store with one open session of `pairs` pairs (k = 1, no clips needed) and a link for ana: its key."""
    (tmp_path / "labels").mkdir()
    db = LabelDB.at(tmp_path / "labels" / "labels.sqlite")
    db.set_meta(task="cartpole_balance", method="pebble", fps=20, segment=SEGMENT, criteria="[]")
    db.publish(1, 1000, [(i, 10 + i, f"c{i}_1.jpg", f"c{i}_2.jpg") for i in range(pairs)])
    return db, db.add_annotator("ana")


def test_idle_sockets_cannot_keep_an_annotator_with_a_link_out(tmp_path):
    """The attack: 40 sockets to the service that never send a byte, each reopened as soon as it is cut, took all
    the places before any request was read, and a page with a valid link got an empty reply. Now a new
    connection takes the place of the oldest that has sent nothing: with the flood going on, ana's page gets
    each pair and labels it within seconds, at the first try."""
    import socket
    import threading
    import time

    from drq_pref.human.service import PER_PEER

    db, key = linked(tmp_path)
    svc = LabelService(tmp_path, port=0).start()
    port = svc.server.server_address[1]
    stop, cuts = threading.Event(), []

    def idle():
        while not stop.is_set():
            try:
                with socket.create_connection(("127.0.0.1", port), timeout=10) as s:
                    s.recv(1)  # sends nothing; returns when the service cuts it
                    cuts.append(1)
            except OSError:
                time.sleep(0.01)

    flood = [threading.Thread(target=idle, daemon=True) for _ in range(PER_PEER + 8)]
    try:
        for thread in flood:
            thread.start()
        deadline = time.time() + 10
        while sum(svc.server.phases().values()) < PER_PEER and time.time() < deadline:
            time.sleep(0.05)
        assert sum(svc.server.phases().values()) == PER_PEER  # every place loopback may take is the flood's
        started = time.time()
        for _ in range(2):
            status, body = request(svc.url + f"api/next?client=page&key={key}", body={})
            assert status == 200 and json.loads(body)["you"] == "ana"
            pair = json.loads(body)["pair"]
            status, _ = request(svc.url + f"api/label?key={key}", {"pair_id": pair["id"], "choice": "left"})
            assert status == 200
        assert time.time() - started < 5.0
        assert db.progress()["answered"] == 2 and cuts  # labelled while the flood went on and was displaced
    finally:
        stop.set()
        svc.stop()


def test_headers_have_seconds_a_request_its_whole_and_only_requests_being_answered_keep_their_place(tmp_path):
    """A socket that sends nothing is cut at the headers' deadline though places are free; one whose headers are
    in is cut at the whole request's deadline, counted from when it connected, however its body trickles; a new
    connection takes the place of the oldest request not yet whole; and with every place holding a request being
    answered (the store locked by a writer), a new connection is closed at once and takes no one's place."""
    import socket
    import sqlite3
    import time

    db, key = linked(tmp_path)
    svc = LabelService(tmp_path, port=0, connections=2, request_seconds=2.5, header_seconds=1.0).start()
    port = svc.server.server_address[1]

    def connect():
        s = socket.create_connection(("127.0.0.1", port), timeout=10)
        return s, time.monotonic()

    def until_cut(s, since, trickle=False):
        """Seconds from `since` until the service closes `s` (sending a byte each 0.1 s while `trickle`)."""
        s.settimeout(0.1)
        while True:
            try:
                if not s.recv(1024):
                    return time.monotonic() - since
            except TimeoutError:
                if trickle:
                    try:
                        s.sendall(b" ")
                    except OSError:
                        return time.monotonic() - since
            except OSError:
                return time.monotonic() - since

    def label_request(pair_id):
        body = json.dumps({"pair_id": pair_id, "choice": "left"}).encode()
        return (f"POST /api/label?key={key} HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: application/json\r\n"
                f"Content-Length: {len(body)}\r\n\r\n").encode() + body

    try:
        s, since = connect()
        with s:
            assert 0.9 < until_cut(s, since) < 2.0
        headers = (f"POST /api/label?key={key} HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: application/json\r\n"
                   f"Content-Length: 4000\r\n\r\n").encode()  # a body promised, then trickled
        a, a_since = connect()
        with a:
            a.sendall(headers)
            assert 2.3 < until_cut(a, a_since, trickle=True) < 4.0  # the whole request's deadline, not per byte
        b, _ = connect()
        c, _ = connect()
        with b, c:
            b.sendall(headers)
            c.sendall(headers)
            time.sleep(0.3)
            late, late_since = connect()  # both places hold requests still coming: the oldest, b's, is cut
            with late:
                assert until_cut(b, time.monotonic()) < 1.0
                settled = time.monotonic() + 0.5  # b is closed a moment before late takes its place
                while svc.server.phases() != {"reading": 1, "waiting": 1} and time.monotonic() < settled:
                    time.sleep(0.01)
                assert svc.server.phases() == {"reading": 1, "waiting": 1}
        time.sleep(1.1)  # the late socket, which sent nothing, is gone at the headers' deadline
        pairs = [p.id for p in db.pairs(1)]
        for pair_id in pairs:
            status, _ = request(svc.url + f"api/next?client=p{pair_id}&key={key}", body={})
            assert status == 200
        lock = sqlite3.connect(db.path, isolation_level=None)
        lock.execute("BEGIN IMMEDIATE")  # a writer holds the store: both labels wait in their handlers
        answered = [socket.create_connection(("127.0.0.1", port), timeout=10) for _ in pairs]
        for sock, pair_id in zip(answered, pairs):
            sock.sendall(label_request(pair_id))
        time.sleep(0.3)
        assert svc.server.phases() == {"answering": 2}
        late, late_since = connect()
        with late:
            assert until_cut(late, late_since) < 0.4  # no place: closed at once, no one's place taken
        lock.execute("ROLLBACK")
        lock.close()
        for sock in answered:
            with sock:
                sock.settimeout(10)
                assert sock.recv(1024).startswith(b"HTTP/1.0 200")  # answered once the store was free
        assert db.progress()["answered"] == 2
    finally:
        svc.stop()


def test_a_skip_that_is_no_number_is_ignored(tmp_path):
    """`skip=²` was a 500 (str.isdigit() takes '²', int() does not), as was an entry of 5000 digits: an entry
    that is not a number of ASCII digits is ignored, the others still count."""
    db, key = linked(tmp_path)
    svc = LabelService(tmp_path, port=0).start()
    try:
        first, second = (p.id for p in db.pairs(1))
        for skip, pair in [("%C2%B2", first), (f"{first},%C2%B2", second), ("9" * 5000, first),
                           (f"%EF%BC%91,{first}", second)]:  # a fullwidth 1 too
            status, body = request(svc.url + f"api/next?client=p&key={key}&skip={skip}", body={})
            assert status == 200 and json.loads(body)["pair"]["id"] == pair, skip
    finally:
        svc.stop()


def test_the_api_answers_its_own_page_only(service):
    """A lease is a POST (an <img> on another site cannot take one); a request a browser marks as cross-site,
    or from another Origin, is refused; the export quotes formula-like cells; the store and the token file are
    the owner's only."""
    import stat

    svc, db, tmp_path = service
    assert request(svc.url + "api/next?annotator=ana")[0] == 404  # a GET takes nothing
    for headers in ({"Sec-Fetch-Site": "cross-site"}, {"Origin": "http://evil.example"}):
        status, body = request(svc.url + "api/next?annotator=ana", body={}, headers=headers)
        assert status == 403 and b"own origin" in body
    assert request(svc.url + "api/next?annotator=ana", body={}, headers={"Sec-Fetch-Site": "same-origin"})[0] == 200
    pair = next_pair(svc)["pair"]
    formula = "=cmd|' /C calc'!A0"
    assert request(svc.url + "api/label", {"pair_id": pair["id"], "choice": "left", "annotator": formula})[0] == 200
    status, csv_text = request(svc.url + "api/export.csv")
    assert status == 200 and b"'=cmd" in csv_text
    for name in ("labels.sqlite", "service.json"):
        assert stat.S_IMODE((tmp_path / "labels" / name).stat().st_mode) == 0o600, name


def test_a_page_passes_over_a_pair_it_could_not_show(service):
    """The page sends the pairs whose clips would not load as `skip`: it gets the next pair, and the skipped one
    stays open for another page."""
    svc, _, _ = service
    first = next_pair(svc)["pair"]
    status, body = request(svc.url + f"api/next?annotator=ana&skip={first['id']}", body={})
    assert status == 200 and json.loads(body)["pair"]["id"] != first["id"]
    assert svc.db.progress()["answered"] == 0


def test_a_failing_label_store_reaches_the_trainer_as_one_line(tmp_path):
    """A database error while the trainer waits for labels is retried, then one DrqPrefError (no traceback)."""
    from drq_pref.human.teacher import HumanTeacher

    teacher = HumanTeacher.__new__(HumanTeacher)  # only its store: the rest needs a run
    teacher.db = LabelDB.at(tmp_path / "labels.sqlite")
    calls = []

    def failing(*_):
        calls.append(1)
        raise sqlite3.OperationalError("unable to open database file")

    with pytest.raises(DrqPrefError, match=r"label store .* failed \(OperationalError: unable to open.*resume=true"):
        teacher._store(failing)
    assert len(calls) == 5
    flaky = iter([sqlite3.OperationalError("database is locked"), None])

    def once_locked():
        error = next(flaky)
        if error:
            raise error
        return "answers"

    assert teacher._store(once_locked) == "answers"


HOSTILE_PAGE = """<!doctype html><body>
<img src="{api}next?annotator=evil"><img src="{api}next?annotator=evil2"><img src="{api}next?client=evil3">
<form id="f" method="POST" action="{api}next?annotator=evil4" target="sink"><input name="x" value="1"></form>
<iframe name="sink"></iframe>
<script>
  const api = "{api}";
  const tries = [
    fetch(api + "next?annotator=evil5", {{method: "POST", mode: "no-cors", body: "{{}}"}}),
    fetch(api + "next?annotator=evil6", {{method: "POST", headers: {{"Content-Type": "application/json"}}, body: "{{}}"}}),
    fetch(api + "label", {{method: "POST", mode: "no-cors", headers: {{"Content-Type": "text/plain"}},
      body: JSON.stringify({{pair_id: 1, choice: "left", annotator: "evil"}})}}),
  ].map(p => p.then(() => "sent", () => "blocked"));
  document.getElementById("f").submit();
  Promise.all(tries).then(r => {{ document.title = "done " + r.join(","); }});
</script></body>"""


def test_a_page_on_another_origin_takes_no_lease_in_a_real_browser(service):
    """Headless Chromium opens a hostile page served from another port of 127.0.0.1 (same site, another origin):
    its <img> GETs, a form POST and fetch() POSTs reach the service but take no lease and store no label; the
    labelling page itself, in the same browser, then gets the first pair."""
    import http.server
    import threading

    from playwright import sync_api

    from drq_pref.human.browser import launch

    svc, db, _ = service
    page_html = HOSTILE_PAGE.format(api=svc.url + "api/").encode()

    class Hostile(http.server.BaseHTTPRequestHandler):
        def do_GET(self):
            self.send_response(200)
            self.send_header("Content-Type", "text/html")
            self.end_headers()
            self.wfile.write(page_html)

        def log_message(self, *_):
            pass

    hostile = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Hostile)
    threading.Thread(target=hostile.serve_forever, daemon=True).start()
    seen = []
    try:
        with sync_api.sync_playwright() as pw:
            browser = launch(pw)
            page = browser.new_page()
            page.on("request", lambda r: seen.append((r.method, r.url)) if "/api/" in r.url else None)
            page.goto(f"http://127.0.0.1:{hostile.server_address[1]}/")
            page.wait_for_function("() => document.title.startsWith('done')", timeout=30_000)
            page.wait_for_timeout(500)  # the form's POST lands in the iframe
            assert sum(method == "POST" for method, _ in seen) >= 3 and len(seen) >= 6, seen  # they were sent
            assert svc._leases == {} and db.progress()["answered"] == 0
            own = browser.new_page()
            own.goto(svc.url)
            own.fill("#annotator", "ana")
            own.press("#annotator", "Tab")
            own.wait_for_selector("#status:has-text('pair 1 of session 1')", timeout=30_000)
            assert len(svc._leases) == 1  # the check above could have failed: the real page does lease
            browser.close()
    finally:
        hostile.shutdown()


@pytest.fixture
def service_k2(tmp_path, episode):
    """One session of two pairs, each to be answered by two annotators (k = 2), the oracle's choices beside; k > 1
    needs links, so ana, ben, cy and dan each have one (svc.keys: name -> key)."""
    svc, db = published(tmp_path, episode, "[]", 4, 16, labels_per_pair=2, oracle=["left", "left"])
    svc.keys = {name: db.add_annotator(name) for name in ("ana", "ben", "cy", "dan")}
    yield svc, db
    svc.stop()


def lease(svc, client, annotator=None):
    """POST /api/next from page `client` with the link of `annotator` (the client's name when not given)."""
    status, body = request(svc.url + f"api/next?client={client}&key={svc.keys[annotator or client]}", body={})
    assert status == 200
    return json.loads(body)


def label(svc, who, pair_id, choice):
    """POST /api/label with `who`'s link and `who` as the annotator: (status, error or None)."""
    status, text = request(svc.url + f"api/label?key={svc.keys[who]}",
                           {"pair_id": pair_id, "choice": choice, "annotator": who})
    return status, json.loads(text).get("error")


def test_with_k_2_two_annotators_share_a_pair_and_nobody_gets_it_twice(service_k2):
    """Two annotators are shown the same pair; one annotator's second page never gets the pair their first page
    holds, nor one they answered; a pair held as often as it needs answers goes to nobody else; a duplicate answer
    stays 409; the pair counts as labelled with its two answers, and progress carries the session's agreement."""
    svc, db = service_k2
    first = lease(svc, "ana")["pair"]
    second = lease(svc, "page-2", "ana")["pair"]
    assert second["id"] != first["id"]  # ana's other page: not the pair ana holds, though it needs two answers
    assert lease(svc, "ben")["pair"]["id"] == first["id"]  # k = 2: a second annotator is shown it too
    assert lease(svc, "ana")["pair"]["id"] == first["id"]  # a page keeps its pair
    assert lease(svc, "cy")["pair"]["id"] == second["id"]  # the first is held twice: cy gets the other
    assert lease(svc, "dan")["pair"] is None  # a third annotator: both pairs held as often as they need answers
    assert "oracle" not in first  # never served
    assert label(svc, "ana", first["id"], "left")[0] == 200
    status, error = label(svc, "ana", first["id"], "right")
    assert status == 409 and "already labelled by ana" in error
    assert db.answers(1) == {}  # one answer of two
    assert lease(svc, "ana")["pair"] is None  # the one she answered never again; her other page holds the other
    assert lease(svc, "page-2", "ana")["pair"]["id"] == second["id"]
    assert label(svc, "ben", first["id"], "right")[0] == 200
    status, error = label(svc, "dan", first["id"], "left")
    assert status == 409 and "already labelled" in error  # its two answers are in
    assert db.answers(1) == {0: "equal"}  # left against right: a tie, equal
    body = lease(svc, "dan")
    assert body["pair"] is None and body["meta"]["labels_per_pair"] == "2"
    session = body["progress"]["sessions"][0]
    assert (session["labels_per_pair"], session["answered"], session["labels"], session["annotators"]) == (2, 1, 2, 2)
    agreement = session["agreement"]
    # one pair, ana left, ben right: Fleiss P̄ = 0, P_e = 1/2 → −1; Cohen p_o = 0, p_e = 1·0 + 0·1 = 0 → 0
    assert agreement["fleiss_kappa"] == pytest.approx(-1.0) and agreement["cohen_kappa"] == pytest.approx(0.0)
    assert agreement["majority_agreement"] == pytest.approx(0.0)  # neither answered equal
    assert agreement["oracle_agreement"] is None  # the session is open: nothing that could steer the rest
    db.close_session(1)
    closed = json.loads(request(svc.url + f"api/progress?key={svc.keys['dan']}")[1])["sessions"][0]["agreement"]
    assert closed["oracle_agreement"] == pytest.approx(0.0)  # equal against the oracle's left


def test_a_lease_with_k_2_expires_for_the_next_annotator(service_k2, monkeypatch):
    from drq_pref.human import service as service_module

    svc, _ = service_k2
    first = lease(svc, "ana")["pair"]
    assert lease(svc, "ben")["pair"]["id"] == first["id"]
    assert lease(svc, "cy")["pair"]["id"] != first["id"]
    monkeypatch.setattr(service_module, "LEASE_SECONDS", -1.0)  # every lease has run out
    assert lease(svc, "dan")["pair"]["id"] == first["id"]


def test_the_services_address_appears_whole_and_owner_only(service):
    """service.json (it holds the token) is renamed into place whole, readable by its owner alone: a trainer or
    a test waiting for it never reads it empty."""
    import stat

    svc, _, tmp_path = service
    path = tmp_path / "labels" / "service.json"
    assert json.loads(path.read_text())["url"] == svc.url
    assert stat.S_IMODE(path.stat().st_mode) == 0o600 and not (tmp_path / "labels" / "service.json.tmp").exists()
