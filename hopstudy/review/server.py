"""The local review page: a small HTTP server on 127.0.0.1 over the review decisions.

The page (static files shipped with the package, no build step) asks the JSON API for the queue
and one jump at a time, and posts each decision, which is written to the warehouse at once.
The warehouse is opened per request, so the CLI can work on it between two requests.

Safety: the server binds a loopback address only; every request must name this server in its
`Host` header (no DNS rebinding); writes need a same-origin `Origin` (or `Referer`), a JSON
content type and the per-server token embedded in the page; static files come from a fixed
table of names, never from a path built out of the request.
"""

from __future__ import annotations

import datetime as dt
import getpass
import hmac
import ipaddress
import json
import math
import os
import secrets
import socketserver
import threading
import webbrowser
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from typing import Any
from urllib.parse import unquote, urlsplit

import numpy as np
import pandas as pd

from hopstudy.errors import HopstudyError, WarehouseBusy
from hopstudy.pipeline import open_warehouse
from hopstudy.review import decisions
from hopstudy.store import jumps_sql
from hopstudy.store.db import Warehouse

DEFAULT_PORT = 8765
PAGE_METHOD = "page"
TOKEN_HEADER = "X-Hopstudy-Token"
MAX_BODY_BYTES = 16 * 1024
_STATIC_DIR = Path(__file__).resolve().parent / "static"
_STATIC_FILES = {
    "/static/review.js": ("review.js", "text/javascript; charset=utf-8"),
    "/static/review.css": ("review.css", "text/css; charset=utf-8"),
}
_PAGE_FILE = "review.html"
_TOKEN_PLACEHOLDER = "__HOPSTUDY_TOKEN__"
_DECISIONS = {"accepted": "accepted", "accept": "accepted", "rejected": "rejected", "reject": "rejected"}
_CSP = (
    "default-src 'none'; script-src 'self'; style-src 'self'; img-src 'self' data:; "
    "connect-src 'self'; base-uri 'none'; form-action 'none'; frame-ancestors 'none'"
)
_QUEUE_COLUMNS = (
    "jump_id", "experiment_id", "jump_index", "apex_m", "flight_s", "auto_flags",
    "decision", "decided_by", "decided_at", "reason",
)


class ApiError(Exception):
    """A request the API answers with `status` and a one-line JSON `error`."""

    def __init__(self, status: HTTPStatus, message: str):
        super().__init__(message)
        self.status = status
        self.message = message


def default_reviewer() -> str:
    """Who decides when `--by` is not given: $USER, else the login name."""
    name = os.environ.get("USER", "").strip()
    if name:
        return name
    try:
        return getpass.getuser()
    except (KeyError, OSError):
        return "unknown"


def _loopback_address(host: str) -> str:
    """The numeric loopback address to bind for `host`; anything else is refused."""
    if host == "localhost":
        return "127.0.0.1"
    try:
        address = ipaddress.ip_address(host)
    except ValueError:
        raise HopstudyError(f"review server: host {host!r} is not a loopback address (use 127.0.0.1)") from None
    if not address.is_loopback or address.version != 4:
        raise HopstudyError(f"review server: host {host!r} is not 127.0.0.1; the page is served locally only")
    return str(address)


def to_json_value(value: Any) -> Any:
    """Plain JSON values from numpy / pandas / datetime values (NaN and NaT become null)."""
    if isinstance(value, dict):
        return {str(k): to_json_value(v) for k, v in value.items()}
    if isinstance(value, pd.DataFrame):
        return [to_json_value(row) for row in value.to_dict(orient="records")]
    if isinstance(value, pd.Series):
        return to_json_value(value.tolist())
    if isinstance(value, np.ndarray):
        return to_json_value(value.tolist())
    if isinstance(value, (list, tuple, set, frozenset)):
        return [to_json_value(v) for v in value]
    if value is None or value is pd.NaT:
        return None
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        f = float(value)
        return f if math.isfinite(f) else None
    if isinstance(value, (pd.Timestamp, dt.datetime, dt.date)):
        return value.isoformat()
    if isinstance(value, (bytes, bytearray)):
        return value.hex()
    try:
        if pd.isna(value):
            return None
    except (TypeError, ValueError):
        pass
    return str(value)


def records(frame: pd.DataFrame) -> list[dict[str, Any]]:
    """A frame's rows as plain JSON values, column by column (a study's 7,500-jump queue in tens of
    milliseconds; `to_json_value` row by row takes seconds)."""
    columns: dict[str, list] = {}
    for name in frame.columns:
        col = frame[name]
        if pd.api.types.is_datetime64_any_dtype(col.dtype):
            values = [None if pd.isna(x) else x.isoformat() for x in col]
        elif pd.api.types.is_float_dtype(col.dtype):
            values = [x if math.isfinite(x) else None for x in col.to_numpy(dtype=float).tolist()]
        elif pd.api.types.is_integer_dtype(col.dtype) and not col.isna().any():
            values = col.astype("int64").tolist()
        else:
            values = [x if isinstance(x, str) else to_json_value(x) for x in col.tolist()]
        columns[str(name)] = values
    names = list(columns)
    return [dict(zip(names, row)) for row in zip(*columns.values())]


def _progress(queue: pd.DataFrame) -> dict[str, int]:
    decision = queue["decision"].fillna("pending") if "decision" in queue else pd.Series([], dtype=object)
    accepted = int((decision == "accepted").sum())
    rejected = int((decision == "rejected").sum())
    total = len(queue)
    return {
        "total": total,
        "decided": accepted + rejected,
        "accepted": accepted,
        "rejected": rejected,
        "pending": total - accepted - rejected,
    }


class ReviewServer(ThreadingHTTPServer):
    """The review page's HTTP server; `url` is where a browser finds it."""

    daemon_threads = True
    allow_reuse_address = False

    def __init__(self, warehouse_path: str | Path, port: int, host: str, reviewer: str):
        self.warehouse_path = Path(warehouse_path)
        self.reviewer = reviewer
        self.token = secrets.token_urlsafe(32)
        self.warehouse_lock = threading.Lock()
        self.page = _read_static(_PAGE_FILE).replace(_TOKEN_PLACEHOLDER.encode(), self.token.encode())
        self.static = {route: (_read_static(name), ctype) for route, (name, ctype) in _STATIC_FILES.items()}
        super().__init__((_loopback_address(host), port), ReviewHandler)
        bound_port = self.server_address[1]
        self.allowed_hosts = frozenset({f"127.0.0.1:{bound_port}", f"localhost:{bound_port}"})

    @property
    def port(self) -> int:
        return int(self.server_address[1])

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.port}/"

    def server_bind(self) -> None:
        socketserver.TCPServer.server_bind(self)
        self.server_name, self.server_port = "127.0.0.1", int(self.server_address[1])

    def queue(self) -> dict[str, Any]:
        with self.warehouse() as wh:
            frame = decisions.review_queue(wh)
            days = decisions.experiment_days(wh, frame.experiment_id.unique())
        keep = [c for c in _QUEUE_COLUMNS if c in frame.columns]
        return {
            "reviewer": self.reviewer,
            "progress": _progress(frame),
            "jumps": records(frame[keep]),
            "experiments": to_json_value(days),
        }

    def jump(self, jump_id: str) -> dict[str, Any]:
        with self.warehouse() as wh:
            _known(wh, jump_id)
            trace = decisions.jump_trace(wh, jump_id)
        return to_json_value(trace)

    def decide(self, jump_id: str, decision: str, reason: str | None) -> dict[str, Any]:
        with self.warehouse() as wh:
            _known(wh, jump_id)
            if decision == "accepted":
                made = decisions.accept(wh, jump_id, by=self.reviewer, reason=reason, method=PAGE_METHOD)
            else:
                made = decisions.reject(wh, jump_id, by=self.reviewer, reason=reason, method=PAGE_METHOD)
            progress = decisions.review_progress(wh)
        progress["decided"] = progress["accepted"] + progress["rejected"]
        return {
            "ok": True,
            "jump": to_json_value({
                "jump_id": made.jump_id, "decision": made.decision, "decided_by": made.decided_by,
                "decided_at": made.decided_at, "reason": made.reason,
            }),
            "progress": progress,
        }

    def decide_experiment(self, experiment_id: str, decision: str, reason: str | None) -> dict[str, Any]:
        """Accept or reject every current jump of one experiment (one transaction)."""
        with self.warehouse() as wh:
            if experiment_id not in set(jumps_sql.review_ids(wh).experiment_id):
                raise ApiError(HTTPStatus.NOT_FOUND, f"{experiment_id}: no such experiment in {wh.path}")
            made = decisions.decide_many(wh, decision, [experiment_id], by=self.reviewer, reason=reason,
                                         method=PAGE_METHOD)
            frame = decisions.review_queue(wh, experiment=experiment_id)
            progress = decisions.review_progress(wh)
        progress["decided"] = progress["accepted"] + progress["rejected"]
        keep = [c for c in _QUEUE_COLUMNS if c in frame.columns]
        return {"ok": True, "experiment_id": experiment_id, "n_decided": made.n_written,
                "jumps": records(frame[keep]), "progress": progress}

    def warehouse(self) -> _ShortWarehouse:
        return _ShortWarehouse(self)


class _ShortWarehouse:
    """The warehouse opened for one request and closed at its end, one request at a time.

    Always opened for writing: DuckDB refuses a read-only and a read-write connection to the same
    file in one process, and the open is short, so the CLI waits at most one request for it."""

    def __init__(self, server: ReviewServer):
        self.server = server
        self.wh: Warehouse | None = None

    def __enter__(self) -> Warehouse:
        if not self.server.warehouse_path.exists():
            raise HopstudyError(f"{self.server.warehouse_path}: no warehouse here (run `hopstudy ingest` first)")
        self.server.warehouse_lock.acquire()
        try:
            self.wh = open_warehouse(self.server.warehouse_path, read_only=False, wait_s=1.5)
        except BaseException:
            self.server.warehouse_lock.release()
            raise
        return self.wh

    def __exit__(self, *exc: object) -> None:
        try:
            if self.wh is not None:
                self.wh.close()
        finally:
            self.server.warehouse_lock.release()


def _known(wh: Warehouse, jump_id: str) -> None:
    if jumps_sql.jump_row(wh, jump_id) is None:
        raise ApiError(HTTPStatus.NOT_FOUND, f"{jump_id}: no such jump in {wh.path}")


def _read_static(name: str) -> bytes:
    return (_STATIC_DIR / name).read_bytes()


class ReviewHandler(BaseHTTPRequestHandler):
    """Routes: GET /, GET /static/<fixed names>, GET /api/queue, GET /api/jump/<id>, POST /api/decision
    (one jump), POST /api/experiment-decision (every jump of one experiment)."""

    server: ReviewServer
    server_version = "hopstudy-review"
    sys_version = ""
    protocol_version = "HTTP/1.1"
    timeout = 30

    def log_message(self, format: str, *args: Any) -> None:
        if os.environ.get("HOPSTUDY_REVIEW_LOG"):
            super().log_message(format, *args)

    def do_GET(self) -> None:
        self._dispatch(self._get)

    def do_POST(self) -> None:
        self._dispatch(self._post)

    def do_PUT(self) -> None:
        self._method_not_allowed()

    def do_DELETE(self) -> None:
        self._method_not_allowed()

    def do_PATCH(self) -> None:
        self._method_not_allowed()

    def do_OPTIONS(self) -> None:
        self._method_not_allowed()

    def _method_not_allowed(self) -> None:
        self._send_json(HTTPStatus.METHOD_NOT_ALLOWED, {"error": f"{self.command} is not served"})

    def _dispatch(self, route) -> None:
        try:
            self._check_host()
            route(urlsplit(self.path).path)
        except ApiError as exc:
            self._send_json(exc.status, {"error": exc.message})
        except WarehouseBusy as exc:
            self._send_json(HTTPStatus.SERVICE_UNAVAILABLE, {"error": str(exc), "busy": True})
        except HopstudyError as exc:
            self._send_json(HTTPStatus.BAD_REQUEST, {"error": str(exc)})
        except Exception as exc:  # noqa: BLE001  (the page shows any failure as one JSON line)
            self._send_json(HTTPStatus.INTERNAL_SERVER_ERROR, {"error": f"{type(exc).__name__}: {exc}"})

    def _check_host(self) -> None:
        host = (self.headers.get("Host") or "").strip().lower()
        if host not in self.server.allowed_hosts:
            raise ApiError(HTTPStatus.FORBIDDEN, "this page is served for 127.0.0.1 only")

    def _get(self, path: str) -> None:
        if path == "/":
            self._send(HTTPStatus.OK, self.server.page, "text/html; charset=utf-8")
        elif path in self.server.static:
            body, ctype = self.server.static[path]
            self._send(HTTPStatus.OK, body, ctype)
        elif path == "/api/queue":
            self._send_json(HTTPStatus.OK, self.server.queue())
        elif path.startswith("/api/jump/") and len(path) > len("/api/jump/"):
            jump_id = unquote(path[len("/api/jump/"):])
            self._send_json(HTTPStatus.OK, self.server.jump(jump_id))
        else:
            raise ApiError(HTTPStatus.NOT_FOUND, "not found")

    def _post(self, path: str) -> None:
        if path not in ("/api/decision", "/api/experiment-decision"):
            raise ApiError(HTTPStatus.NOT_FOUND, "not found")
        self._check_same_origin()
        payload = self._read_json()
        key = "jump_id" if path == "/api/decision" else "experiment_id"
        target = payload.get(key)
        decision = _DECISIONS.get(str(payload.get("decision", "")).strip().lower())
        reason = payload.get("reason")
        if not isinstance(target, str) or not target:
            raise ApiError(HTTPStatus.BAD_REQUEST, f"{key} is missing")
        if decision is None:
            raise ApiError(HTTPStatus.BAD_REQUEST, "decision must be 'accepted' or 'rejected'")
        if reason is not None and not isinstance(reason, str):
            raise ApiError(HTTPStatus.BAD_REQUEST, "reason must be text")
        reason = reason.strip() if reason else None
        if decision == "rejected" and not reason:
            raise ApiError(HTTPStatus.BAD_REQUEST, "a reject needs a reason")
        if path == "/api/decision":
            self._send_json(HTTPStatus.OK, self.server.decide(target, decision, reason or None))
        else:
            self._send_json(HTTPStatus.OK, self.server.decide_experiment(target, decision, reason or None))

    def _check_same_origin(self) -> None:
        origin = self.headers.get("Origin")
        source = origin if origin is not None else self.headers.get("Referer")
        if not source:
            raise ApiError(HTTPStatus.FORBIDDEN, "cross-origin write refused: no Origin or Referer")
        parts = urlsplit(source.strip())
        if parts.scheme != "http" or (parts.netloc or "").lower() not in self.server.allowed_hosts:
            raise ApiError(HTTPStatus.FORBIDDEN, "cross-origin write refused")
        ctype = (self.headers.get("Content-Type") or "").split(";")[0].strip().lower()
        if ctype != "application/json":
            raise ApiError(HTTPStatus.FORBIDDEN, "writes must be application/json")
        token = self.headers.get(TOKEN_HEADER) or ""
        if not hmac.compare_digest(token.encode(), self.server.token.encode()):
            raise ApiError(HTTPStatus.FORBIDDEN, "missing or wrong page token (reload the page)")

    def _read_json(self) -> dict[str, Any]:
        try:
            length = int(self.headers.get("Content-Length") or "0")
        except ValueError:
            raise ApiError(HTTPStatus.BAD_REQUEST, "bad Content-Length") from None
        if length <= 0 or length > MAX_BODY_BYTES:
            raise ApiError(HTTPStatus.BAD_REQUEST, f"body must be 1..{MAX_BODY_BYTES} bytes of JSON")
        try:
            payload = json.loads(self.rfile.read(length))
        except (UnicodeDecodeError, json.JSONDecodeError):
            raise ApiError(HTTPStatus.BAD_REQUEST, "body is not JSON") from None
        if not isinstance(payload, dict):
            raise ApiError(HTTPStatus.BAD_REQUEST, "body must be a JSON object")
        return payload

    def _send_json(self, status: HTTPStatus, payload: dict[str, Any]) -> None:
        body = json.dumps(payload, allow_nan=False).encode()
        self._send(status, body, "application/json; charset=utf-8")

    def _send(self, status: HTTPStatus, body: bytes, ctype: str) -> None:
        if self.command == "POST" and status >= 400:
            self.close_connection = True
        self.send_response(status)
        self.send_header("Content-Type", ctype)
        self.send_header("Content-Length", str(len(body)))
        self.send_header("Cache-Control", "no-store")
        self.send_header("X-Content-Type-Options", "nosniff")
        self.send_header("X-Frame-Options", "DENY")
        self.send_header("Referrer-Policy", "same-origin")
        self.send_header("Cross-Origin-Resource-Policy", "same-origin")
        self.send_header("Content-Security-Policy", _CSP)
        self.end_headers()
        self.wfile.write(body)


def make_server(
    warehouse_path: str | Path,
    port: int = DEFAULT_PORT,
    host: str = "127.0.0.1",
    reviewer: str | None = None,
) -> ReviewServer:
    """A bound, not yet serving review server (`port=0` picks a free port); run `serve_forever()`."""
    try:
        return ReviewServer(warehouse_path, port, host, reviewer or default_reviewer())
    except OSError as exc:
        raise HopstudyError(f"review server: cannot listen on {host}:{port}: {exc.strerror or exc}") from exc


def serve(
    warehouse_path: str | Path,
    port: int = DEFAULT_PORT,
    open_browser: bool = True,
    host: str = "127.0.0.1",
    reviewer: str | None = None,
) -> None:
    """Serve the review page until interrupted (Ctrl-C), opening it in the browser if asked."""
    server = make_server(warehouse_path, port=port, host=host, reviewer=reviewer)
    print(f"review page for {server.reviewer}: {server.url}  (Ctrl-C to stop)", flush=True)
    if open_browser:
        webbrowser.open(server.url)
    try:
        server.serve_forever()
    except KeyboardInterrupt:
        pass
    finally:
        server.server_close()
