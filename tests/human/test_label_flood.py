"""A k = 1 label service without links (no credential anywhere) under attack from any local process: slow
bodies, invented page ids, one peer's many sockets. An honest page beside each attack still gets its pairs and
its answers through."""
import itertools
import json
import select
import socket
import threading
import time

import pytest

from drq_pref.human.label_db import LabelDB
from drq_pref.human.service import MAX_BODY, PER_PEER, LabelService, _peer
from label_helpers import request

PAIRS = 6


def open_store(tmp_path, pairs=PAIRS):
    """A label store with one open session of `pairs` pairs, k = 1, no links (no clips needed)."""
    (tmp_path / "labels").mkdir()
    db = LabelDB.at(tmp_path / "labels" / "labels.sqlite")
    db.set_meta(task="cartpole_balance", method="pebble", fps=20, segment=5, criteria="[]")
    db.publish(1, 1000, [(i, 10 + i, f"c{i}_1.jpg", f"c{i}_2.jpg") for i in range(pairs)])
    return db


def lease(svc, client, annotator):
    status, body = request(svc.url + f"api/next?client={client}&annotator={annotator}", body={})
    assert status == 200, body
    return json.loads(body)["pair"]


class SlowBodies:
    """`count` sockets, each sending a label's headers with a body of MAX_BODY bytes promised and then one byte a
    second; a socket the service cuts is opened again within a quarter of a second, as a hostile client's is."""

    HEAD = (f"POST /api/label HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: application/json\r\n"
            f"Content-Length: {MAX_BODY}\r\n\r\n").encode()

    def __init__(self, port, count):
        self.port, self.count, self.cuts = port, count, 0
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)

    def _run(self):
        open_ = []
        for tick in itertools.count():
            if self.stop.is_set():
                break
            while len(open_) < self.count:
                try:
                    sock = socket.create_connection(("127.0.0.1", self.port), timeout=1)
                    sock.sendall(self.HEAD)
                    open_.append(sock)
                except OSError:
                    break
            cut = set(select.select(open_, [], [], 0)[0])  # readable: the service has closed it
            for sock in open_:
                if sock not in cut and tick % 4 == 0:
                    try:
                        sock.sendall(b" ")
                    except OSError:
                        cut.add(sock)
            for sock in cut:
                sock.close()
            self.cuts += len(cut)
            open_ = [sock for sock in open_ if sock not in cut]
            self.stop.wait(0.25)
        for sock in open_:
            sock.close()

    def __enter__(self):
        self.thread.start()
        return self

    def __exit__(self, *exc):
        self.stop.set()
        self.thread.join(timeout=5)


def label_every_pair(svc, who="ana"):
    """An honest page: lease a pair, label it, until none is left; (answers got, requests that failed)."""
    answers, failures = 0, 0
    for _ in range(PAIRS):
        try:
            pair = lease(svc, "honest-page", who)
            status, _ = request(svc.url + "api/label", {"pair_id": pair["id"], "choice": "left", "annotator": who})
            answers += status == 200
            failures += status != 200
        except (OSError, AssertionError, TypeError):
            failures += 1
    return answers, failures


def test_slow_bodies_from_64_sockets_cannot_keep_an_honest_page_from_labelling(tmp_path):
    """The attack: 64 sockets sent a label's headers promising 4096 bytes of body, then a byte a second; each
    kept its place (and a thread) for 30 s, every place was taken, and the honest page got none of its answers.
    Now a request is read by the service's loop, not a thread, until it is whole, and a new connection takes the
    place of the oldest request not yet whole: with every place loopback may take held by the flood, the honest
    page labels every pair at the first try, within seconds."""
    db = open_store(tmp_path)
    svc = LabelService(tmp_path, port=0).start()
    try:
        with SlowBodies(svc.server.server_address[1], 64) as flood:
            deadline = time.time() + 10
            while flood.cuts < 64 - PER_PEER and time.time() < deadline:  # it has displaced itself, and goes on
                time.sleep(0.05)
            assert svc.server.phases() == {"reading": PER_PEER}  # every place the flood may take, it holds
            started = time.time()
            answers, failures = label_every_pair(svc)
            took = time.time() - started
        assert (answers, failures) == (PAIRS, 0) and took < 10.0
        assert db.progress()["answered"] == PAIRS
    finally:
        svc.stop()


def test_invented_page_ids_cannot_hold_every_pair(tmp_path):
    """The attack: six invented page ids held every pair of the session for two minutes, renewed at will, and
    an honest page was shown none. Without links a hold is a courtesy: a page that finds every open pair held
    takes the one held longest. So while the invented ids renew their holds after each of its steps, the honest
    page still labels every pair (its label needs no hold at k = 1)."""
    db = open_store(tmp_path)
    svc = LabelService(tmp_path, port=0).start()
    invented = [f"evil-{i}" for i in range(PAIRS)]
    try:
        held = {lease(svc, c, c)["id"] for c in invented}
        assert held == {p.id for p in db.pairs(1)}  # every pair held by an invented id
        for _ in range(PAIRS):
            pair = lease(svc, "honest-page", "ana")
            assert pair is not None
            for c in invented:  # renewed: each takes back a pair (the honest page's, once it is held longest)
                lease(svc, c, c)
            status, _ = request(svc.url + "api/label", {"pair_id": pair["id"], "choice": "left", "annotator": "ana"})
            assert status == 200
        assert db.progress()["answered"] == PAIRS
        assert {a.annotator for answers in db.labels(1)[1].values() for a in answers} == {"ana"}
        assert lease(svc, "honest-page", "ana") is None  # nothing left to hold
    finally:
        svc.stop()


def lan_address():
    """This machine's own address on a network (not loopback), or None."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        try:
            probe.connect(("10.254.254.254", 1))  # no packet is sent: only a route is chosen
            address = probe.getsockname()[0]
        except OSError:
            return None
    return None if address.startswith("127.") else address


def test_one_peer_takes_at_most_its_share_and_displaces_only_itself(tmp_path):
    """Two peers (loopback and this machine's network address), each allowed two of four places: a third
    connection from a peer that holds two takes that peer's own oldest place, never the other peer's."""
    lan = lan_address()
    if lan is None:
        pytest.skip("this machine has no network address besides loopback")
    svc = LabelService(tmp_path, host="0.0.0.0", port=0, connections=4, per_peer=2, request_seconds=30,
                       header_seconds=30).start()  # idle sockets that stay while the test looks
    port = svc.server.server_address[1]

    def alive(sock):
        return not select.select([sock], [], [], 0.1)[0]  # nothing readable: not closed

    try:
        local = [socket.create_connection(("127.0.0.1", port), timeout=5) for _ in range(2)]
        remote = []
        for _ in range(3):
            remote.append(socket.create_connection((lan, port), timeout=5))
            time.sleep(0.1)  # in order of age
        assert [alive(s) for s in local + remote] == [True, True, False, True, True]
        local.append(socket.create_connection(("127.0.0.1", port), timeout=5))
        assert [alive(s) for s in local + remote[1:]] == [False, True, True, True, True]
        assert svc.server.phases() == {"waiting": 4}
        for sock in local + remote:
            sock.close()
    finally:
        svc.stop()


@pytest.mark.parametrize("address, peer", [
    (("127.0.0.1", 1), "loopback"), (("127.8.9.10", 1), "loopback"), (("::1", 1, 0, 0), "loopback"),
    (("::ffff:127.0.0.2", 1, 0, 0), "loopback"), (("::ffff:10.1.2.3", 1, 0, 0), "10.1.2.3"),
    (("10.1.2.3", 1), "10.1.2.3"), (("2001:db8:1:2::5", 1, 0, 0), "2001:db8:1:2::/64"),
    (("2001:db8:1:2:ffff::9", 1, 0, 0), "2001:db8:1:2::/64"), (("fe80::1%eth0", 1, 0, 2), "fe80::/64"),
])
def test_a_peer_is_an_address_a_64_or_loopback(address, peer):
    """Any 127.x (a local process picks its source address) and ::1 are one peer, as an IPv6 /64 is."""
    assert _peer(address) == peer
