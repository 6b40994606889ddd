"""The label service: the labelling page, its clips and a small JSON API over the run's label store.

Loopback only unless told otherwise; on any other address every request must carry the token (`?token=` or
the `X-Label-Token` header). A submission that is malformed, unknown, a duplicate or late gets a 4xx with its
reason and changes nothing. Clips are served by name from the run's clip folder only.

    GET  /                    the page
    GET  /api/next?annotator= the next open pair for this annotator (held for them a while), progress, task text
    POST /api/label           {"pair_id": 3, "choice": "left|right|equal|skip", "annotator": "ana"}
    GET  /api/progress        sessions and counts
    GET  /api/export.csv      every answer
    GET  /clips/<name>.jpg    a filmstrip
"""
from __future__ import annotations

import hmac
import json
import re
import secrets
import threading
import time
from dataclasses import asdict
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from importlib.resources import files
from pathlib import Path
from typing import Any
from urllib.parse import parse_qs, urlsplit

from drq_pref.errors import DrqPrefError
from drq_pref.human.label_db import LabelDB, Rejected

LOOPBACK = ("127.0.0.1", "localhost", "::1")
LEASE_SECONDS = 120.0  # a pair shown to one annotator is not shown to another for this long
MAX_BODY = 4096
CLIP_NAME = re.compile(r"[A-Za-z0-9_]+\.jpg")


def label_dir(run_dir: Path) -> Path:
    return Path(run_dir) / "labels"


class LabelService:
    def __init__(self, run_dir: Path, host: str = "127.0.0.1", port: int = 0, token: str | None = None):
        self.dir = label_dir(run_dir)
        self.dir.mkdir(parents=True, exist_ok=True)
        (self.dir / "clips").mkdir(exist_ok=True)
        self.db = LabelDB(self.dir / "labels.sqlite")
        self.token = token or (None if host in LOOPBACK else secrets.token_urlsafe(18))
        self._leases: dict[int, tuple[str, float]] = {}
        self._lock = threading.Lock()
        self._page = files("drq_pref.human").joinpath("page.html").read_bytes()
        try:
            self.server = ThreadingHTTPServer((host, port), _handler(self))
        except OSError as exc:
            raise DrqPrefError(f"label service cannot listen on {host}:{port}: {exc.strerror or exc}") from None
        self.server.daemon_threads = True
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
        """Where people should go, for a trainer started separately to print."""
        (self.dir / "service.json").write_text(json.dumps({"url": self.url}) + "\n")

    def stop(self) -> None:
        self.server.shutdown()
        self.server.server_close()
        if self._thread is not None:
            self._thread.join(timeout=5)

    # ------------------------------------------------------------------ what the routes do
    def next_pair(self, annotator: str) -> dict[str, Any] | None:
        now = time.time()
        with self._lock:
            for pair in self.db.open_pairs():
                holder, since = self._leases.get(pair.id, (annotator, 0.0))
                if holder == annotator or now - since > LEASE_SECONDS:
                    self._leases[pair.id] = (annotator, now)
                    out = asdict(pair)
                    out["clip_1"], out["clip_2"] = f"/clips/{pair.clip_1}", f"/clips/{pair.clip_2}"
                    return out
        return None

    def submit(self, body: Any) -> None:
        if not isinstance(body, dict) or set(body) - {"pair_id", "choice", "annotator"}:
            raise Rejected(400, "the body must be a JSON object with pair_id, choice and annotator")
        self.db.submit(body.get("pair_id"), body.get("choice"), body.get("annotator"))
        with self._lock:
            self._leases.pop(body["pair_id"], None)

    def clip(self, name: str) -> bytes:
        path = (self.dir / "clips" / name).resolve()
        if not CLIP_NAME.fullmatch(name) or path.parent != (self.dir / "clips").resolve() or not path.is_file():
            raise Rejected(404, "no such clip")
        return path.read_bytes()

    def authorised(self, query: dict[str, list[str]], header: str | None) -> bool:
        if self.token is None:
            return True
        given = header or (query.get("token") or [""])[0]
        return hmac.compare_digest(given.encode(), self.token.encode())


def _handler(service: LabelService) -> type[BaseHTTPRequestHandler]:
    class Handler(BaseHTTPRequestHandler):
        server_version = "drq-pref-label"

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
            url = urlsplit(self.path)
            query = parse_qs(url.query)
            if not service.authorised(query, self.headers.get("X-Label-Token")):
                return self._json(HTTPStatus.UNAUTHORIZED, {"error": "a valid token is required"})
            try:
                if method == "GET" and url.path == "/":
                    return self._send(200, service._page, "text/html; charset=utf-8")
                if method == "GET" and url.path == "/api/next":
                    annotator = (query.get("annotator") or ["anonymous"])[0][:64] or "anonymous"
                    return self._json(200, {"pair": service.next_pair(annotator), "meta": service.db.meta(),
                                            "progress": service.db.progress()})
                if method == "GET" and url.path == "/api/progress":
                    return self._json(200, service.db.progress())
                if method == "GET" and url.path == "/api/export.csv":
                    out = service.dir / "export.csv"
                    service.db.export_csv(out)
                    return self._send(200, out.read_bytes(), "text/csv")
                if method == "GET" and url.path.startswith("/clips/"):
                    return self._send(200, service.clip(url.path.removeprefix("/clips/")), "image/jpeg")
                if method == "POST" and url.path == "/api/label":
                    length = self.headers.get("Content-Length") or "0"
                    if not length.isdigit():
                        raise Rejected(411, "a label needs a Content-Length")
                    length = int(length)
                    if length > MAX_BODY:
                        raise Rejected(413, f"a label is at most {MAX_BODY} bytes")
                    try:
                        body = json.loads(self.rfile.read(length) or b"null")
                    except (json.JSONDecodeError, UnicodeDecodeError):
                        raise Rejected(400, "the body is not JSON") from None
                    service.submit(body)
                    return self._json(200, {"ok": True})
                raise Rejected(404 if method == "GET" else 405, f"no route {method} {url.path}")
            except Rejected as rejected:
                return self._json(rejected.status, {"error": rejected.reason})

        def do_GET(self) -> None:
            self._route("GET")

        def do_POST(self) -> None:
            self._route("POST")

    return Handler
