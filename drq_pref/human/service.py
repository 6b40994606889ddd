"""The label service: the labelling page, its clips and a small JSON API over the run's label store.

Loopback only unless told otherwise; on any other address every request must carry the token (`?token=` or
the `X-Label-Token` header). A submission that is malformed, unknown, a duplicate or late gets a 4xx with its
reason and changes nothing. Clips are served by name from the run's clip folder only.

Abuse is bounded without any credential (_QuietServer): one thread reads every request and writes every answer
without blocking, and a request reaches a handler only once it is whole, so a client that trickles its headers
or body, or never reads its answer, holds a socket and a buffer, never a thread. A connection has HEADER_SECONDS
for its request line and headers and REQUEST_SECONDS for the whole request, body included, counted from when it
connected (not per byte), and ANSWER_SECONDS for its answer to leave. At most MAX_CONNECTIONS connect at once and
PER_PEER from one peer; past either, a new connection takes the place of one that has had longest and is least
done (its request still coming, say), and is refused only while every place holds a request being answered. A
page sends its request whole with its connection and it is read as it is accepted, so trickling or idle sockets
only ever displace each other, never a page's request. `/api/*` answers same-origin requests only (Sec-Fetch-Site
/ Origin), and a pair is leased by POST, which a page on another site cannot send without asking first.

With k labels per pair (`teacher.human.labels_per_pair`) a pair is leased to as many pages at once as it still
needs answers, never to two pages of one annotator, and never again to one who answered it. Progress carries
each session's agreement (drq_pref/human/agreement.py); its oracle agreement only once the session has closed,
so that it cannot steer the answers still to come.

Who answers. With one shared token (or none, on loopback) a page's `annotator` is taken on trust: that is how a
k = 1 run without links works. Its name must be printable text (label_db.typed_name), and its holds are a
courtesy: a page that finds every open pair held takes the one held longest, so invented page ids cannot keep a
page from pairs (they can, like anyone let in, answer pairs themselves: only links say who answers). Once the label store holds an annotator's link (`drq-pref-label RUN
--add-annotator NAME`: a key, `?key=` or the `X-Label-Key` header), and whenever the run asks k > 1 people per
pair, the API and the clips answer a valid key only (else 401, with why), and the key alone says who answers
(an `annotator` that is another name is 403). A label is then accepted only for a pair that one of this
annotator's pages holds on lease (else 409, nothing written), and one annotator's pages hold at most
LEASED_PAGES pairs at once: a page id beyond that takes over the oldest of that annotator's own leases, so
invented page ids cannot take pairs from anyone else. A valid key also stands in for the token. Links are
read from the store per request: added or removed while the service runs, they count at once (a removed
link's holds are let go at the next lease anyone asks for).

    GET  /                    the page
    POST /api/next?client=&annotator=&skip=  the next open pair for this page (held for it a while) that this
                              annotator has not answered, but the pairs it could not show; progress, task text,
                              and `you`: the name of the link the page was opened with (null without one)
    POST /api/label           {"pair_id": 3, "choice": "left|right|equal|skip", "annotator": "ana"}
    GET  /api/progress        sessions, counts and agreement
    GET  /api/export.csv      every answer (not to a link: it would show a pair's other answers first)
    GET  /clips/<name>.jpg    a filmstrip
"""
from __future__ import annotations

import hmac
import http.client
import io
import ipaddress
import json
import math
import queue
import re
import secrets
import selectors
import socket
import threading
import time
from dataclasses import asdict, dataclass, field
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, HTTPServer
from importlib.resources import files
from pathlib import Path
from typing import Any
from urllib.parse import parse_qs, urlsplit

from drq_pref.foundations.errors import DrqPrefError
from drq_pref.human.agreement import finite, session_agreement
from drq_pref.human.clips import CLIP_BYTES
from drq_pref.human.label_db import LabelDB, Pair, Rejected, label_folder, typed_name

LOOPBACK = ("127.0.0.1", "localhost", "::1")
LEASE_SECONDS = 120.0  # a pair shown on one page is not shown on another (past its k) for this long
LEASED_PAGES = 2  # pages of one annotator's link that hold a pair at once: a flood of page ids takes its own over
MAX_KEY = 100  # characters: an issued key is 32
NEEDS_LINK = ("each person labelling this run needs a link of their own: ask the person running this for your own "
              "link (drq-pref-label RUN_DIR --add-annotator NAME prints it)")
MAX_BODY = 4096
MAX_HEAD = 65536  # bytes of request line and headers (a browser's cookies for localhost come along)
MAX_CONNECTIONS = 64  # in all: people labelling one run are a handful of pages, each with one request at a time
PER_PEER = 32  # from one peer (loopback counts as one): one remote host cannot take every place
WORKERS = 4  # requests answered at once: a label store's queries take milliseconds
HEADER_SECONDS = 3.0  # the request line and headers, from the connection: a page sends them at once with it
REQUEST_SECONDS = 5.0  # the whole request, headers and body, from the connection, however slowly it arrives
ANSWER_SECONDS = 30.0  # for an answer (a clip) to leave, over a slow tunnel too
LINGER_SECONDS = 2.0  # after the answer, for the client to close: its unread bytes then do not reset the answer
ACCEPTS_PER_TURN = 8  # connections one turn of the loop accepts, each read as it comes: a burst displaces few
BACKLOG = 128  # connections the kernel queues before they are accepted: a flood's reconnects do not crowd a page out
CLIP_NAME = re.compile(r"[A-Za-z0-9_]+\.jpg")
NUMBER = re.compile(r"[0-9]{1,18}")  # a count or id from a request: ASCII digits ('²' is a digit to str.isdigit)


def number(text: str) -> int | None:
    """`text` as a non-negative int if it is 1 to 18 ASCII digits, else None: str.isdigit() accepts '²', which
    int() refuses, and int() refuses more than 4300 digits; either would be a 500 rather than a 4xx."""
    return int(text) if NUMBER.fullmatch(text) else None


ANNOUNCE = "service.json"


def announced_url(labels: Any) -> str | None:
    """The address a running (or the last) service announced in the `labels` folder, for this machine's own
    trainer to print; None where there is none or it is not one (a link, a FIFO, a stranger's text are never
    read as an address)."""
    from drq_pref.foundations.errors import DrqPrefError

    try:
        if labels.kind(ANNOUNCE) != "file":
            return None
        url = json.loads(labels.read_bytes(ANNOUNCE, 4096).decode("utf-8")).get("url")
    except (DrqPrefError, OSError, ValueError, AttributeError):
        return None
    return url if isinstance(url, str) and url.startswith("http://") and url.isprintable() else None


class LabelService:
    def __init__(self, run_dir: Path, host: str = "127.0.0.1", port: int = 0, token: str | None = None,
                 connections: int = MAX_CONNECTIONS, request_seconds: float = REQUEST_SECONDS,
                 header_seconds: float = HEADER_SECONDS, per_peer: int = PER_PEER):
        self.labels = label_folder(run_dir, create=True)
        self.clips = self.labels.sub("clips", create=True)
        self.dir = self.labels.path
        self.db = LabelDB(self.labels)
        self.host = host
        self.token = token or (None if host in LOOPBACK else secrets.token_urlsafe(18))
        # pair -> page -> (annotator, since); a page is (the link's name or None, the page's own id)
        self._leases: dict[int, dict[tuple[str | None, str], tuple[str, float]]] = {}
        self._lock = threading.Lock()
        self._page = files("drq_pref.human").joinpath("page.html").read_bytes()
        try:
            self.server = _QuietServer((host, port), _handler(self), connections=connections, per_peer=per_peer,
                                       seconds=request_seconds, header_seconds=header_seconds)
        except OSError as exc:
            raise DrqPrefError(f"label service cannot listen on {host}:{port}: {exc.strerror or exc}") from None
        shown = f"[{host}]" if ":" in host else host
        self.url = f"http://{shown}:{self.server.server_address[1]}/" + (f"?token={self.token}" if self.token else "")
        self._thread: threading.Thread | None = None

    def start(self) -> "LabelService":
        """Serve from a background thread (the trainer's in-process service)."""
        self._thread = threading.Thread(target=self.server.serve_forever, name="label-service", daemon=True)
        self._thread.start()
        self._announce()
        return self

    def serve_forever(self) -> None:
        self._announce()
        self.server.serve_forever()

    def _announce(self) -> None:
        """Where people should go, for a trainer started separately to print (it holds the token: owner only),
        renamed into place whole: whoever waits for the file never reads it half-written."""
        self.labels.write(ANNOUNCE, json.dumps({"url": self.url}) + "\n", mode=0o600)

    def stop(self) -> None:
        self.server.shutdown()
        self.server.server_close()
        if self._thread is not None:
            self._thread.join(timeout=5)

    # ------------------------------------------------------------------ what the routes do
    def next_pair(self, client: str, skip: frozenset[int] = frozenset(), annotator: str | None = None,
                  linked: bool = False) -> dict[str, Any] | None:
        """The first open pair this page may have: one it holds already, or one that this annotator has neither
        answered nor holds on another page and whose holders are fewer than the answers it still needs.
        `client` is one browser page (its own random id), `annotator` the name it labels under (the client's
        own when not given), `skip` the pairs whose clips would not load on it; `linked`: the name is a link's,
        so the page is that link's own and the link's pages are bounded (LEASED_PAGES)."""
        annotator = (annotator or client).strip()
        page = (annotator if linked else None, client)
        now = time.time()
        with self._lock:
            issued = {name for name, _ in self.db.annotators()} if linked else None
            for pair_id in list(self._leases):  # a page that went away frees its pairs in time, a removed link at once
                held = {c: lease for c, lease in self._leases[pair_id].items() if now - lease[1] <= LEASE_SECONDS
                        and (issued is None or c[0] is None or c[0] in issued)}
                self._leases[pair_id] = held
                if not held:
                    del self._leases[pair_id]
            if linked:
                self._bound_pages(annotator, page)
            shown = [(pair, needed) for pair, needed in self.db.open_pairs(annotator) if pair.id not in skip]
            for pair, needed in shown:
                held = self._leases.get(pair.id, {})
                mine = page in held
                if not mine and (len(held) >= needed or any(who == annotator for who, _ in held.values())):
                    continue
                return self._lease(page, annotator, pair, now)
            if not linked and (oldest := self._longest_held([pair for pair, _ in shown])) is not None:
                pair, holder = oldest  # without a link a hold is a courtesy: no set of page ids keeps a page out
                del self._leases[pair.id][holder]
                return self._lease(page, annotator, pair, now)
        return None

    def held_elsewhere(self, annotator: str | None, client: str) -> dict[str, Any] | None:
        """When a page gets no pair: how many open pairs this annotator still may answer are shown to others, and
        in how many seconds the first of those holds runs out; None when no open pair waits for them at all (the
        agent is training)."""
        annotator = (annotator or client).strip()
        now = time.time()
        with self._lock:
            waits = [pair for pair, _ in self.db.open_pairs(annotator)]
            if not waits:
                return None
            ends = [since + LEASE_SECONDS - now for pair in waits
                    for _, (_, since) in self._leases.get(pair.id, {}).items()]
        return {"pairs": len(waits), "frees_in": max(0, math.ceil(min(ends))) if ends else 0}

    def _lease(self, page: tuple[str | None, str], annotator: str, pair: Pair, now: float) -> dict[str, Any]:
        """Hold `pair` for `page` (which lets go of the one it held: a page shows one pair), as the route
        answers it. Called with the lock held."""
        self._let_go(page, but=pair.id)
        self._leases[pair.id] = {**self._leases.get(pair.id, {}), page: (annotator, now)}
        out = asdict(pair)
        out["clip_1"], out["clip_2"] = f"/clips/{pair.clip_1}", f"/clips/{pair.clip_2}"
        return out

    def _longest_held(self, pairs: list[Pair]) -> tuple[Pair, tuple[str | None, str]] | None:
        """Of `pairs`, the one whose hold by a page without a link is oldest, and that page: what a page without
        a link takes when every open pair is held, so that invented page ids (anyone can invent them at k = 1)
        cannot hold every pair. Called with the lock held."""
        holds = [(since, pair.id, pair, holder) for pair in pairs
                 for holder, (_, since) in self._leases.get(pair.id, {}).items() if holder[0] is None]
        return min(holds, key=lambda hold: hold[:2])[2:] if holds else None

    def _let_go(self, page: tuple[str | None, str], but: int | None = None) -> None:
        """Free every pair `page` holds (but one). Called with the lock held."""
        for other in [i for i, h in self._leases.items() if i != but and page in h]:
            del self._leases[other][page]
            if not self._leases[other]:
                del self._leases[other]

    def _bound_pages(self, name: str, page: tuple[str | None, str]) -> None:
        """A link's new page, beyond LEASED_PAGES that hold a pair, takes the place of its oldest one: one person
        holds a bounded number of pairs however many page ids they invent. Called with the lock held."""
        since: dict[tuple[str | None, str], float] = {}
        for held in self._leases.values():
            for holder, (_, t) in held.items():
                if holder[0] == name:
                    since[holder] = min(t, since.get(holder, t))
        if page in since:
            return
        for oldest in sorted(since, key=since.get)[:max(len(since) - LEASED_PAGES + 1, 0)]:
            self._let_go(oldest)

    def _holds(self, name: str, pair_id: Any) -> bool:
        """Whether a page of `name`'s link holds `pair_id` on a lease that has not run out. Lock held."""
        now = time.time()
        return isinstance(pair_id, int) and any(
            holder[0] == name and now - t <= LEASE_SECONDS for holder, (_, t) in self._leases.get(pair_id, {}).items())

    def submit(self, body: Any, name: str | None = None) -> None:
        """A label from a page: with `name` (a link's), as that annotator and only on a pair a page of theirs
        holds; without, as the body's `annotator` (the shared-token way)."""
        if not isinstance(body, dict) or set(body) - {"pair_id", "choice", "annotator"}:
            raise Rejected(400, "the body must be a JSON object with pair_id, choice and annotator")
        if name is None:
            self.db.submit(body.get("pair_id"), body.get("choice"), body.get("annotator"))
            who = body["annotator"].strip()
        else:
            claimed = body.get("annotator")
            if claimed is not None and (not isinstance(claimed, str) or claimed.strip() != name):
                raise Rejected(403, f"this link labels as {name} only")
            who = name
        with self._lock:  # the answering annotator's pages let go; other holders keep theirs
            if name is not None:
                self.db.submit(body.get("pair_id"), body.get("choice"), name,
                               leased=self._holds(name, body.get("pair_id")))
            held = {c: lease for c, lease in self._leases.pop(body["pair_id"], {}).items() if lease[0] != who}
            if held:
                self._leases[body["pair_id"]] = held

    def progress(self) -> dict[str, Any]:
        """The store's counts, and each session's agreement (finite numbers or None: this goes out as JSON)."""
        progress = self.db.progress()
        labels, oracle = self.db.labels(), self.db.oracle()
        for session in progress["sessions"]:
            number = session["session"]
            stats = session_agreement(labels.get(number, {}), oracle.get(number) if session["closed"] else None,
                                      session["labels_per_pair"])
            if not session["closed"]:
                for person in stats["per_annotator"].values():
                    person["oracle_agreement"] = None
            session["agreement"] = finite(stats)
        return progress

    def clip(self, name: str) -> bytes:
        if not CLIP_NAME.fullmatch(name):  # a plain file name: no separators, dots or NULs to resolve
            raise Rejected(404, "no such clip")
        if self.clips.kind(name) != "file":  # a link, a folder, a FIFO: nothing read through it
            raise Rejected(404, "no such clip")
        try:
            return self.clips.read_bytes(name, CLIP_BYTES)
        except (DrqPrefError, OSError):
            raise Rejected(404, "no such clip") from None

    @staticmethod
    def same_origin(headers: Any) -> bool:
        """A browser says where a request comes from; one from another site must not lease or label."""
        site = headers.get("Sec-Fetch-Site")
        if site is not None and site not in ("same-origin", "none"):
            return False
        origin, host = headers.get("Origin"), headers.get("Host")
        return origin is None or urlsplit(origin).netloc == host

    def host_allowed(self, host: str | None) -> bool:
        """On loopback, only loopback names: a web page elsewhere cannot reach the service by DNS rebinding."""
        if self.token is not None or self.host not in LOOPBACK:
            return True
        name = (host or "").rsplit(":", 1)[0] if not (host or "").startswith("[") else (host or "").split("]")[0] + "]"
        return name in ("127.0.0.1", "localhost", "[::1]")

    def authorised(self, query: dict[str, list[str]], header: str | None) -> bool:
        if self.token is None:
            return True
        given = header or (query.get("token") or [""])[0]
        return hmac.compare_digest(given.encode(), self.token.encode())

    def identify(self, query: dict[str, list[str]], headers: Any) -> str | None:
        """The name of the link a request carries (its key stands in for the token), None for a request without
        one that the token lets in; anything else is 401."""
        key = headers.get("X-Label-Key") or (query.get("key") or [""])[0]
        if key:
            name = self.db.annotator_of(key) if len(key) <= MAX_KEY else None
            if name is None:
                raise Rejected(HTTPStatus.UNAUTHORIZED, "this link's key is not valid (any more): ask the person "
                                                        "running this for your own link")
            return name
        if not self.authorised(query, headers.get("X-Label-Token")):
            raise Rejected(HTTPStatus.UNAUTHORIZED, "a valid token is required")
        return None

    def require_link(self, name: str | None) -> None:
        """Without a link, the API and the clips answer only while no link is issued and the run asks one person
        per pair (the shared-token way)."""
        if name is None and self.db.needs_links():
            raise Rejected(HTTPStatus.UNAUTHORIZED, NEEDS_LINK)


# a connection's phases: nothing yet, part of its request, its request whole (a worker answers it), its answer
# leaving, its answer sent (what the client still sends is read and dropped, so that closing does not reset the
# answer away before the client reads it)
WAITING, READING, ANSWERING, WRITING, LINGERING = "waiting", "reading", "answering", "writing", "lingering"
HEADERS_END = re.compile(rb"\r?\n\r?\n")  # an empty line ends the headers, as http.server reads them


@dataclass(eq=False)
class _Connection:
    """One accepted connection: its peer, when it came, how far it has come, its request's bytes as they arrive
    (a handler reads them from memory once whole), its answer's as they leave, and when its phase runs out."""

    sock: socket.socket
    address: Any
    peer: str
    since: float  # time.monotonic() when it was accepted
    deadline: float
    phase: str = WAITING
    data: bytearray = field(default_factory=bytearray)
    need: int | None = None  # the whole request's bytes, once its headers say how long its body is
    out: memoryview = field(default_factory=lambda: memoryview(b""))


class _QuietServer(HTTPServer):
    """One thread reads every request and writes every answer, without blocking; a request reaches a handler
    (`workers` threads) only once it is whole, so a client that trickles its headers or its body, or never reads
    its answer, holds a socket and a buffer, never a thread. Each connection has `header_seconds` for its
    headers and `seconds` for the whole request from when it connected, `answer_seconds` for its answer to leave.
    At most `connections` at once and `per_peer` from one peer (an IPv4 address, an IPv6 /64, loopback as one):
    a new connection past either takes the place of the one that has had longest and is least done (an answer
    already sent first, then a request not yet whole, then an answer leaving), and is refused only while every
    place holds a request being answered. A page sends its request whole with its connection and it is read at
    once, so trickling or idle sockets only ever displace each other, never a page."""

    request_queue_size = BACKLOG

    def __init__(self, address: Any, handler: Any, connections: int = MAX_CONNECTIONS, per_peer: int = PER_PEER,
                 seconds: float = REQUEST_SECONDS, header_seconds: float = HEADER_SECONDS,
                 answer_seconds: float = ANSWER_SECONDS, workers: int = WORKERS):
        self.connections, self.per_peer, self.workers = connections, min(per_peer, connections), workers
        self.request_seconds, self.header_seconds = seconds, min(header_seconds, seconds)
        self.answer_seconds = answer_seconds
        self._live: set[_Connection] = set()
        self._requests: queue.SimpleQueue[_Connection | None] = queue.SimpleQueue()
        self._answers: queue.SimpleQueue[tuple[_Connection, bytes]] = queue.SimpleQueue()
        self._stop, self._stopped = threading.Event(), threading.Event()
        self._stopped.set()
        self._wake, self._woken = socket.socketpair()  # a worker's answer, or shutdown, wakes the loop
        self._woken.setblocking(False)
        self._wake.setblocking(False)
        super().__init__(address, handler)  # a port taken: it calls server_close, which closes the pair too

    def serve_forever(self, poll_interval: float = 0.5) -> None:
        """The loop: accept, read, hand whole requests to the workers, write their answers, cut at deadlines."""
        self._stop.clear()
        self._stopped.clear()
        workers = [threading.Thread(target=self._work, name="label-service-answer", daemon=True)
                   for _ in range(self.workers)]
        for worker in workers:
            worker.start()
        self.socket.setblocking(False)
        try:
            with selectors.DefaultSelector() as selector:
                self._selector = selector
                selector.register(self.socket, selectors.EVENT_READ)
                selector.register(self._woken, selectors.EVENT_READ)
                while not self._stop.is_set():
                    self._turn(selector, poll_interval)
                for connection in list(self._live):  # nothing outlives the service
                    self._close(connection)
        finally:
            for _ in workers:
                self._requests.put(None)
            self._stopped.set()

    def _turn(self, selector: selectors.BaseSelector, poll_interval: float) -> None:
        now = time.monotonic()
        due = min((c.deadline for c in self._live), default=now + poll_interval)
        for key, events in selector.select(max(0.0, min(due - now, poll_interval))):
            if key.fileobj is self.socket:
                self._accept()
            elif key.fileobj is self._woken:
                self._answered()
            elif key.data in self._live:  # not cut earlier in this turn
                if events & selectors.EVENT_READ:
                    self._read(key.data)
                elif events & selectors.EVENT_WRITE:
                    self._write(key.data)
        now = time.monotonic()
        for connection in [c for c in self._live if c.deadline <= now]:
            self._close(connection)

    def _accept(self) -> None:
        """Up to ACCEPTS_PER_TURN new connections, each read at once: a page's request is there with it, and is
        whole (so safe from displacement) before the next connection can displace anyone."""
        for _ in range(ACCEPTS_PER_TURN):
            try:
                sock, address = self.socket.accept()
            except OSError:  # none left to accept (or none can be: the next turn tries again)
                return
            sock.setblocking(False)
            now = time.monotonic()
            connection = _Connection(sock, address, _peer(address), now, now + self.header_seconds)
            if not self._make_room(connection.peer):
                sock.close()  # every place is a request being answered: refused at once, no thread queued
                continue
            self._live.add(connection)
            self._selector.register(sock, selectors.EVENT_READ, connection)
            self._read(connection)

    def _make_room(self, peer: str) -> bool:
        """Whether a new connection from `peer` has a place: free, or taken from the one of that peer (when the
        peer has `per_peer`) or of all (when all `connections` are taken) least worth keeping (_displaced)."""
        mine = [c for c in self._live if c.peer == peer]
        crowd = mine if len(mine) >= self.per_peer else list(self._live) if len(self._live) >= self.connections else []
        if not crowd:
            return True
        victim = _displaced(crowd)
        if victim is not None:
            self._close(victim)
        return victim is not None

    def _read(self, connection: _Connection) -> None:
        """What has arrived: a request's bytes (handed to a worker once whole), or, after its answer, dropped."""
        try:
            chunk = connection.sock.recv(MAX_HEAD + MAX_BODY)
        except (BlockingIOError, InterruptedError):
            return
        except OSError:
            chunk = b""
        if not chunk:  # the client has gone (or, after reading its answer, closed its side)
            return self._close(connection)
        if connection.phase == LINGERING:  # what comes after the answer is dropped
            return
        searched = max(len(connection.data) - 3, 0)
        connection.data += chunk
        connection.phase = READING
        if connection.need is None:
            end = HEADERS_END.search(connection.data, searched)
            if end is None:
                if len(connection.data) > MAX_HEAD:
                    self._respond(connection, b"HTTP/1.0 431 Request Header Fields Too Large\r\nContent-Length: "
                                              b"0\r\n\r\n")
                return
            connection.need = end.end() + _body_length(bytes(connection.data[:end.end()]))
            connection.deadline = connection.since + self.request_seconds
        if len(connection.data) >= connection.need:
            connection.phase, connection.deadline = ANSWERING, math.inf
            self._selector.unregister(connection.sock)
            self._requests.put(connection)

    def _work(self) -> None:
        """A worker: answer whole requests in memory (the handler's rfile and wfile are buffers), never a socket."""
        while (connection := self._requests.get()) is not None:
            try:
                answer = self.RequestHandlerClass(connection, connection.address, self).answer
            except Exception:  # noqa: BLE001 (the handler answers every error it knows; anything else: hang up)
                answer = b""
            self._answers.put((connection, answer))
            try:
                self._wake.send(b"\0")
            except OSError:  # the loop has a wake-up pending already, or has stopped
                pass

    def _answered(self) -> None:
        try:
            while self._woken.recv(4096):
                pass
        except OSError:
            pass
        while True:
            try:
                connection, answer = self._answers.get_nowait()
            except queue.Empty:
                return
            if connection in self._live:  # else cut as the service stopped
                self._respond(connection, answer)

    def _respond(self, connection: _Connection, answer: bytes) -> None:
        """Send `answer` (nothing: hang up) within answer_seconds, from the loop, as the socket takes it."""
        if not answer:
            return self._close(connection)
        connection.phase, connection.out = WRITING, memoryview(answer)
        connection.deadline = time.monotonic() + self.answer_seconds
        try:
            self._selector.modify(connection.sock, selectors.EVENT_WRITE, connection)
        except KeyError:  # a request a worker answered is not registered while it is answered
            self._selector.register(connection.sock, selectors.EVENT_WRITE, connection)
        self._write(connection)

    def _write(self, connection: _Connection) -> None:
        try:
            connection.out = connection.out[connection.sock.send(connection.out):]
        except (BlockingIOError, InterruptedError):
            return
        except OSError:
            return self._close(connection)
        if connection.out:
            return
        try:  # all sent: say so, and read what the client still sends until it closes (or LINGER_SECONDS)
            connection.sock.shutdown(socket.SHUT_WR)
        except OSError:
            return self._close(connection)
        connection.phase, connection.deadline = LINGERING, time.monotonic() + LINGER_SECONDS
        self._selector.modify(connection.sock, selectors.EVENT_READ, connection)

    def _close(self, connection: _Connection) -> None:
        self._live.discard(connection)
        try:
            self._selector.unregister(connection.sock)
        except (KeyError, ValueError):
            pass  # being answered: not registered
        connection.sock.close()

    def phases(self) -> dict[str, int]:
        """How many connections are in each phase now (for whoever watches the service, tests among them)."""
        counts: dict[str, int] = {}
        for connection in list(self._live):
            counts[connection.phase] = counts.get(connection.phase, 0) + 1
        return counts

    def shutdown(self) -> None:
        """Stop the loop and wait for it (at once when it never ran); the workers end as they finish."""
        self._stop.set()
        try:
            self._wake.send(b"\0")
        except OSError:
            pass
        self._stopped.wait()

    def server_close(self) -> None:
        super().server_close()
        self._wake.close()
        self._woken.close()


def _displaced(crowd: list[_Connection]) -> _Connection | None:
    """The connection to cut for a new one: an answered one first, then the oldest request not yet whole (a page
    sends its request at once: one still coming has had longest), then the oldest answer still leaving; None
    when every one is a request being answered."""
    for phases in ((LINGERING,), (WAITING, READING), (WRITING,)):
        candidates = [c for c in crowd if c.phase in phases]
        if candidates:
            return min(candidates, key=lambda c: c.since)
    return None


def _peer(address: Any) -> str:
    """Who a connection is from, for the bound per peer: an IPv4 address, an IPv6 /64 (one host's usual share),
    or loopback (any 127.x or ::1: one machine, whichever source address a process picks)."""
    try:
        ip = ipaddress.ip_address(str(address[0]).split("%")[0])
    except (ValueError, IndexError, TypeError):
        return str(address)
    if isinstance(ip, ipaddress.IPv6Address) and ip.ipv4_mapped is not None:
        ip = ip.ipv4_mapped
    if ip.is_loopback:
        return "loopback"
    return str(ipaddress.ip_network(f"{ip}/64", strict=False)) if ip.version == 6 else str(ip)


def _body_length(head: bytes) -> int:
    """The body a request's headers promise, as the handler will read it (0 for none, or for a length it will
    refuse unread: not a number, or past MAX_BODY)."""
    try:
        headers = http.client.parse_headers(io.BytesIO(head.partition(b"\n")[2]))
    except (http.client.HTTPException, ValueError):
        return 0
    length = number(headers.get("Content-Length") or "")
    return length if length is not None and length <= MAX_BODY else 0


def _handler(service: LabelService) -> type[BaseHTTPRequestHandler]:
    class Handler(BaseHTTPRequestHandler):
        """One request, read whole by the server's loop (`request` is its _Connection): it is parsed from memory
        and answered into memory (`answer`), which the loop sends; a handler never waits on a client."""

        server_version = "drq-pref-label"

        def setup(self) -> None:
            self.rfile, self.wfile = io.BytesIO(bytes(self.request.data)), io.BytesIO()

        def finish(self) -> None:
            self.answer = self.wfile.getvalue()

        def log_message(self, format: str, *args: Any) -> None:  # quiet: the trainer's terminal is shared
            pass

        def _send(self, status: int, body: bytes, kind: str = "application/json") -> None:
            self.send_response(status)
            self.send_header("Content-Type", kind)
            self.send_header("Content-Length", str(len(body)))
            self.send_header("Cache-Control", "no-store")
            self.end_headers()
            self.wfile.write(body)

        def _json(self, status: int, value: Any) -> None:
            self._send(status, json.dumps(value).encode())

        def _route(self, method: str) -> None:
            try:
                self._answer(method)
            except Rejected as rejected:
                self._json(rejected.status, {"error": rejected.reason})
            except (BrokenPipeError, ConnectionResetError):
                pass  # the client went away
            except Exception:  # never a traceback in the trainer's terminal, never a silent hang-up, never
                self._json(500, {"error": "internal error"})  # the exception's text (paths, queries) to a client

        def _answer(self, method: str) -> None:
            url = urlsplit(self.path)
            query = parse_qs(url.query)
            if not service.host_allowed(self.headers.get("Host")):
                raise Rejected(403, "the service answers to 127.0.0.1 and localhost only")
            name = service.identify(query, self.headers)
            if url.path.startswith("/api/") and not service.same_origin(self.headers):
                raise Rejected(403, "the API answers the labelling page's own origin only")
            if method == "GET" and url.path == "/":
                return self._send(200, service._page, "text/html; charset=utf-8")
            if url.path.startswith(("/api/", "/clips/")):
                service.require_link(name)
            if method == "POST" and url.path == "/api/next":  # it leases a pair: not a GET an <img> can send
                client = (query.get("client") or query.get("annotator") or ["anonymous"])[0][:64] or "anonymous"
                typed = (query.get("annotator") or [""])[0]
                annotator = typed_name(typed) if typed.strip() else None  # shown and stored: checked as text
                if name is not None and annotator not in (None, name):
                    raise Rejected(403, f"this link labels as {name} only")
                skip = frozenset(n for i in (query.get("skip") or [""])[0].split(",")[:100]
                                 if (n := number(i)) is not None)  # an entry not a number: ignored
                pair = service.next_pair(client, skip, name or annotator, linked=name is not None)
                held = None if pair is not None else service.held_elsewhere(name or annotator, client)
                return self._json(200, {"pair": pair, "held": held, "meta": service.db.meta(),
                                        "progress": service.progress(), "you": name})
            if method == "GET" and url.path == "/api/progress":
                return self._json(200, service.progress())
            if method == "GET" and url.path == "/api/export.csv":
                if name is not None:  # every answer, open pairs' too: a person would see the others' before theirs
                    raise Rejected(403, "the export is for the person running this (drq-pref-label RUN_DIR --export "
                                        "FILE), not for a link")
                return self._send(200, service.db.export_csv_text().encode(), "text/csv")
            if method == "GET" and url.path.startswith("/clips/"):
                return self._send(200, service.clip(url.path.removeprefix("/clips/")), "image/jpeg")
            if method == "POST" and url.path == "/api/label":
                # a JSON content type makes a browser on another site ask first (CORS), and it is never let
                if (self.headers.get("Content-Type") or "").split(";")[0].strip() != "application/json":
                    raise Rejected(415, "a label is sent as application/json")
                given = self.headers.get("Content-Length") or ""
                length = number(given)
                if length is None and not (given.isascii() and given.isdigit()):
                    raise Rejected(411, "a label needs a Content-Length")
                if length is None or length > MAX_BODY:  # None: more digits than any length number() reads
                    raise Rejected(413, f"a label is at most {MAX_BODY} bytes")
                try:
                    body = json.loads(self.rfile.read(length) or b"null")
                except (json.JSONDecodeError, UnicodeDecodeError, RecursionError):
                    raise Rejected(400, "the body is not JSON") from None
                service.submit(body, name)
                return self._json(200, {"ok": True})
            raise Rejected(404 if method == "GET" else 405, f"no route {method} {url.path}")

        def do_GET(self) -> None:
            self._route("GET")

        def do_POST(self) -> None:
            self._route("POST")

    return Handler
