"""The label service: the labelling page, its clips and a small JSON API over the run's label store.

Loopback only unless told otherwise; on any other address every request must carry the token (`?token=` or
the `X-Label-Token` header). A submission that is malformed, unknown, a duplicate or late gets a 4xx with its
reason and changes nothing. Clips are served by name from the run's clip folder only.

Abuse is bounded: at most MAX_CONNECTIONS connections at once, each with HEADER_SECONDS to send its request line
and headers and REQUEST_SECONDS for the whole request, however slowly it trickles in, so clients cannot exhaust
the trainer's file descriptors. A place is taken before a request is read, so it needs no credential: when every
place is taken, a new connection takes the place of the oldest that has not sent its headers yet (one that has
sent nothing at all first), and is refused only while every place holds a request being answered. Idle or
trickling sockets therefore only ever displace each other, never a page's request; `/api/*`
answers same-origin requests only (Sec-Fetch-Site / Origin), and a pair is leased by POST, which a page on
another site cannot send without asking first.

With k labels per pair (`teacher.human.labels_per_pair`) a pair is leased to as many pages at once as it still
needs answers, never to two pages of one annotator, and never again to one who answered it. Progress carries
each session's agreement (drq_pref/human/agreement.py); its oracle agreement only once the session has closed,
so that it cannot steer the answers still to come.

Who answers. With one shared token (or none, on loopback) a page's `annotator` is taken on trust: that is how a
k = 1 run without links works. Once the label store holds an annotator's link (`drq-pref-label RUN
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
import json
import re
import secrets
import threading
import time
from dataclasses import asdict, dataclass
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from importlib.resources import files
from pathlib import Path
from typing import Any
from urllib.parse import parse_qs, urlsplit

from drq_pref.foundations.errors import DrqPrefError
from drq_pref.human.agreement import finite, session_agreement
from drq_pref.human.label_db import LabelDB, Rejected

LOOPBACK = ("127.0.0.1", "localhost", "::1")
LEASE_SECONDS = 120.0  # a pair shown on one page is not shown on another (past its k) for this long
LEASED_PAGES = 2  # pages of one annotator's link that hold a pair at once: a flood of page ids takes its own over
MAX_KEY = 100  # characters: an issued key is 32
NEEDS_LINK = ("each person labelling this run needs a link of their own: ask the person running this for your own "
              "link (drq-pref-label RUN_DIR --add-annotator NAME prints it)")
MAX_BODY = 4096
MAX_CONNECTIONS = 32  # people labelling one run: a handful of pages, each with one request at a time
REQUEST_SECONDS = 30.0  # the whole request, headers and body, however slowly it arrives
HEADER_SECONDS = 3.0  # the request line and headers: a page sends them at once, with the connection
BACKLOG = 128  # connections the kernel queues before they are accepted: a flood's reconnects do not crowd a page out
CLIP_NAME = re.compile(r"[A-Za-z0-9_]+\.jpg")
NUMBER = re.compile(r"[0-9]{1,18}")  # a count or id from a request: ASCII digits ('²' is a digit to str.isdigit)


def number(text: str) -> int | None:
    """`text` as a non-negative int if it is 1 to 18 ASCII digits, else None: str.isdigit() accepts '²', which
    int() refuses, and int() refuses more than 4300 digits; either would be a 500 rather than a 4xx."""
    return int(text) if NUMBER.fullmatch(text) else None


def label_dir(run_dir: Path) -> Path:
    return Path(run_dir) / "labels"


class LabelService:
    def __init__(self, run_dir: Path, host: str = "127.0.0.1", port: int = 0, token: str | None = None,
                 connections: int = MAX_CONNECTIONS, request_seconds: float = REQUEST_SECONDS,
                 header_seconds: float = HEADER_SECONDS):
        self.dir = label_dir(run_dir)
        self.dir.mkdir(parents=True, exist_ok=True)
        (self.dir / "clips").mkdir(exist_ok=True)
        self.db = LabelDB(self.dir / "labels.sqlite")
        self.host = host
        self.token = token or (None if host in LOOPBACK else secrets.token_urlsafe(18))
        # pair -> page -> (annotator, since); a page is (the link's name or None, the page's own id)
        self._leases: dict[int, dict[tuple[str | None, str], tuple[str, float]]] = {}
        self._lock = threading.Lock()
        self._page = files("drq_pref.human").joinpath("page.html").read_bytes()
        try:
            self.server = _QuietServer((host, port), _handler(self), connections=connections,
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
        from drq_pref.foundations.files import write_atomic

        write_atomic(self.dir / "service.json", (json.dumps({"url": self.url}) + "\n").encode(), mode=0o600)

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
            for pair, needed in self.db.open_pairs(annotator):
                if pair.id in skip:
                    continue
                held = self._leases.get(pair.id, {})
                mine = page in held
                if not mine and (len(held) >= needed or any(who == annotator for who, _ in held.values())):
                    continue
                self._let_go(page, but=pair.id)  # a page shows one pair: the one it held before is free
                self._leases[pair.id] = {**held, page: (annotator, now)}
                out = asdict(pair)
                out["clip_1"], out["clip_2"] = f"/clips/{pair.clip_1}", f"/clips/{pair.clip_2}"
                return out
        return None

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
        path = (self.dir / "clips" / name).resolve()
        if path.parent != (self.dir / "clips").resolve() or not path.is_file():
            raise Rejected(404, "no such clip")
        return path.read_bytes()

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


WAITING, READING, ANSWERING = "waiting", "reading", "answering"  # a connection's request: none yet, its headers, all


@dataclass
class _Connection:
    """One accepted connection: when it came, and how far its request has come (what _evict and _watch need)."""

    since: float  # time.monotonic() when it was accepted
    phase: str = WAITING


class _QuietServer(ThreadingHTTPServer):
    """At most `connections` connections, each cut at `header_seconds` unless its headers are in and at `seconds`
    in all. A place is taken before anything is read (so without any credential): when all are taken, a new
    connection takes the place of the oldest that has not sent its headers, one that has sent nothing first, so
    that a flood of idle sockets displaces only itself; it is refused only while every place is being answered."""

    daemon_threads = True
    request_queue_size = BACKLOG

    def __init__(self, *args: Any, connections: int = MAX_CONNECTIONS, seconds: float = REQUEST_SECONDS,
                 header_seconds: float = HEADER_SECONDS, **kwargs: Any):
        self.connections, self.request_seconds = connections, seconds
        self.header_seconds = min(header_seconds, seconds)
        self._live: dict[Any, _Connection] = {}
        self._changed = threading.Condition()
        self._closed = False
        super().__init__(*args, **kwargs)
        threading.Thread(target=self._watch, name="label-service-deadlines", daemon=True).start()

    def process_request(self, request: Any, client_address: Any) -> None:
        with self._changed:
            admitted = len(self._live) < self.connections or self._evict()
            if admitted:
                self._live[request] = _Connection(time.monotonic())
                self._changed.notify()  # the watcher learns the new deadline
        if not admitted:  # every place is a request being answered: refuse at once rather than queue a thread
            self.shutdown_request(request)
            return
        super().process_request(request, client_address)

    def shutdown_request(self, request: Any) -> None:
        with self._changed:  # forgotten before it is closed: the watcher and _evict touch registered sockets only
            self._live.pop(request, None)
        super().shutdown_request(request)

    def advance(self, request: Any, phase: str) -> None:
        """The handler's word that `request` has sent its request line (READING) or all its headers (ANSWERING)."""
        with self._changed:
            if request in self._live:
                self._live[request].phase = phase

    def _evict(self) -> bool:
        """Make room: cut the oldest connection without its headers, preferring one that has sent nothing (its
        request neither read nor waiting in the socket: a page's is there as soon as it connects). False when
        every place holds a request being answered. Called with the lock held."""
        unheaded = sorted((c for c, state in self._live.items() if state.phase != ANSWERING),
                          key=lambda c: self._live[c].since)
        if not unheaded:
            return False
        idle = next((c for c in unheaded if self._live[c].phase == WAITING and not _pending(c)), None)
        self._drop(idle if idle is not None else unheaded[0])
        return True

    def _drop(self, request: Any) -> None:
        """Cut `request` and free its place now; its thread, woken by the cut, closes it. Lock held."""
        _cut(request)
        del self._live[request]

    def _watch(self) -> None:
        """Cut each connection at its deadline: HEADER_SECONDS while its headers are not in, REQUEST_SECONDS for
        the whole request, a body however slowly it trickles included. One thread for all, asleep until the next."""
        with self._changed:
            while not self._closed:
                now, due = time.monotonic(), []
                for request, state in list(self._live.items()):
                    deadline = state.since + (self.request_seconds if state.phase == ANSWERING else self.header_seconds)
                    if deadline <= now:
                        self._drop(request)
                    else:
                        due.append(deadline)
                self._changed.wait(min(due) - now if due else None)

    def server_close(self) -> None:
        with self._changed:
            self._closed = True
            for request in list(self._live):  # nothing outlives the service
                self._drop(request)
            self._changed.notify()
        super().server_close()

    def handle_error(self, request: Any, client_address: Any) -> None:
        pass  # a request that broke before routing (a timeout, a reset): nothing for the trainer's terminal


def _pending(connection: Any) -> bool:
    """Whether bytes (or its end) wait in `connection` unread: a poll that never blocks, unlike a peek through a
    socket with a timeout."""
    import select

    try:
        poll = select.poll()
        poll.register(connection.fileno(), select.POLLIN)
        return bool(poll.poll(0))
    except (OSError, ValueError):
        return True  # closing as we look: not the idle one to cut


def _cut(connection: Any) -> None:
    import socket

    try:
        connection.shutdown(socket.SHUT_RDWR)
    except OSError:
        pass


def _handler(service: LabelService) -> type[BaseHTTPRequestHandler]:
    class Handler(BaseHTTPRequestHandler):
        server_version = "drq-pref-label"
        timeout = 30  # a client that promises a body and never sends it does not hold a thread for ever

        def log_message(self, format: str, *args: Any) -> None:  # quiet: the trainer's terminal is shared
            pass

        def parse_request(self) -> bool:
            """Tell the server how far the request has come: its line is read (READING), then all its headers
            (ANSWERING: from then on it keeps its place until the whole request's deadline)."""
            self.server.advance(self.connection, READING)
            complete = super().parse_request()
            if complete:
                self.server.advance(self.connection, ANSWERING)
            return complete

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
                annotator = ((query.get("annotator") or [""])[0][:64]).strip() or None
                if name is not None and annotator not in (None, name):
                    raise Rejected(403, f"this link labels as {name} only")
                skip = frozenset(n for i in (query.get("skip") or [""])[0].split(",")[:100]
                                 if (n := number(i)) is not None)  # an entry not a number: ignored
                pair = service.next_pair(client, skip, name or annotator, linked=name is not None)
                return self._json(200, {"pair": pair, "meta": service.db.meta(), "progress": service.progress(),
                                        "you": name})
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
