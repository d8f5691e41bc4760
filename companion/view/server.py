"""The view's HTTP server: static assets and one Server-Sent-Events stream, read-only.

Standard library only (``http.server.ThreadingHTTPServer``): one thread per
page, none of them the control loop's. ``GET /`` is the page, ``GET
/static/NAME`` its assets (a fixed list, read from the package at start),
``GET /events`` the stream (``scene`` once, then ``frame`` at
``view.frame_hz`` and ``status`` at 5 Hz, the newest of each only) and, when
replaying, ``GET /replay.json`` the whole recorded flight. Any other path
is 404 and any other method 405: nothing the page can send reaches the
vehicle or changes anything.
"""

from __future__ import annotations

import base64
import hashlib
import ipaddress
import re
import socket
from collections import deque
import sys
import threading
import time
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from importlib import resources

from companion.view.feed import Slot, StatusBoard, StatusView, ViewSink, dumps, frame_dict, scene_dict

#: Every connection's read timeout (wall s): an idle or half-sent request is dropped after it
#: (one held a thread for ever; 1100 of them used up 1024 descriptors).
REQUEST_TIMEOUT_S = 5.0
#: Connections at once; more are closed when accepted (threads and descriptors stay bounded).
MAX_CONNECTIONS = 32
TYPES = {".html": "text/html; charset=utf-8", ".js": "text/javascript; charset=utf-8",
         ".css": "text/css; charset=utf-8", ".png": "image/png", ".txt": "text/plain; charset=utf-8"}
MAX_PAGES = 8                    # concurrent event streams; more are refused (503)


class Live:
    """The live flight as the server sees it: the two slots the loop fills."""

    def __init__(self, cfg) -> None:
        self.cfg = cfg
        self.frames, self.status = Slot(), Slot()
        self.board: StatusBoard | None = None
        self.scene = scene_dict(cfg, "live")

    def sink(self, inner):
        """The cycle log to give the runner: writes ``inner`` (or nothing) and feeds the view."""
        return ViewSink(inner, self.frames)

    def hook(self, then=None) -> StatusBoard:
        """The ``after_cycle`` hook to give :func:`companion.runtime.app.run`."""
        self.board = StatusBoard(self.status, then)
        return self.board

    def status_view(self) -> StatusView:
        expected = 2 * self.cfg.rate.telemetry_hz        # position + attitude streams
        return StatusView(expected, self.board.periods if self.board else deque())


def static_files() -> dict:
    """name -> bytes of every shipped asset (read once: no path from the request touches the disk)."""
    root = resources.files("companion.view") / "static"
    out = {}

    def walk(d, prefix):
        for item in d.iterdir():
            if item.is_dir():
                walk(item, prefix + item.name + "/")
            elif "." + item.name.rsplit(".", 1)[-1] in TYPES or item.name == "LICENSE":
                out[prefix + item.name] = item.read_bytes()
    walk(root, "")
    return out


def content_policy(page: bytes) -> str:
    """Only our own assets; the page's one inline script (its import map) allowed by its hash."""
    m = re.search(rb'<script type="importmap">(.*?)</script>', page, re.S)
    digest = base64.b64encode(hashlib.sha256(m.group(1)).digest()).decode() if m else ""
    return (f"default-src 'self'; script-src 'self' 'sha256-{digest}'; style-src 'self'; "
            "img-src 'self' data:; connect-src 'self'; object-src 'none'; base-uri 'none'")


def host_of(header: str) -> str:
    """The host part of a Host header (``name``, ``name:port``, ``[v6]:port``), lower case."""
    h = header.strip().lower()
    if h.startswith("["):
        return h[1:h.find("]")] if "]" in h else ""
    return h.rsplit(":", 1)[0] if h.count(":") == 1 else h


def host_allowed(header: str | None, configured: str) -> bool:
    """A request's Host may name this machine's loopback (``localhost``, 127/8, ::1) or the
    configured host; a wildcard bind (0.0.0.0, ::) also allows any IP address. A page of
    another site rebound to 127.0.0.1 sends that site's name: refused (DNS rebinding)."""
    if not header:
        return False
    host = host_of(header)
    if host in ("localhost", configured.lower()) or host.endswith(".localhost"):
        return True
    try:
        ip = ipaddress.ip_address(host)
    except ValueError:
        return False
    return ip.is_loopback or configured in ("0.0.0.0", "::")


class Handler(BaseHTTPRequestHandler):
    server_version = "amm-view"
    protocol_version = "HTTP/1.1"

    def setup(self) -> None:
        self.timeout = self.server.request_timeout_s    # reading a request: never for ever
        super().setup()

    def log_message(self, *args) -> None:      # no per-request lines on the flight's stderr
        pass

    def _send(self, code: int, body: bytes, ctype: str = "text/plain; charset=utf-8") -> None:
        self.send_response(code)
        self.send_header("Content-Type", ctype)
        self.send_header("Content-Length", str(len(body)))
        self.send_header("X-Content-Type-Options", "nosniff")
        self.send_header("Content-Security-Policy", self.server.csp)
        self.send_header("Cache-Control", "no-cache")
        self.end_headers()
        self.wfile.write(body)

    def _refuse(self) -> None:
        self.send_response(HTTPStatus.METHOD_NOT_ALLOWED)
        self.send_header("Allow", "GET")
        self.send_header("Content-Length", "0")
        self.send_header("Connection", "close")
        self.end_headers()
        self.close_connection = True

    do_POST = do_PUT = do_DELETE = do_PATCH = do_HEAD = do_OPTIONS = do_CONNECT = do_TRACE = _refuse

    def do_GET(self) -> None:
        path = self.path.split("?", 1)[0]
        srv = self.server
        if not host_allowed(self.headers.get("Host"), srv.allowed_host):
            self.close_connection = True
            self._send(400 if not self.headers.get("Host") else 403,
                       b"Host not allowed: use this machine's loopback address or the configured host\n")
            return
        files = srv.files
        if path in ("/", "/index.html"):
            self._send(200, files["index.html"], TYPES[".html"])
        elif path.startswith("/static/") and path[8:] in files:
            name = path[8:]
            ext = "." + name.rsplit(".", 1)[-1] if "." in name else ".txt"
            self._send(200, files[name], TYPES.get(ext, TYPES[".txt"]))
        elif path == "/replay.json" and srv.replay is not None:
            self._send(200, srv.replay, "application/json")
        elif path == "/events":
            self._events()
        else:
            self._send(404, b"not found\n")

    def _events(self) -> None:
        srv = self.server
        if not srv.pages.acquire(blocking=False):
            self._send(503, b"too many pages\n")
            return
        try:
            self.send_response(200)
            self.send_header("Content-Type", "text/event-stream")
            self.send_header("Cache-Control", "no-cache")
            self.send_header("X-Accel-Buffering", "no")
            self.end_headers()
            self.close_connection = True
            self._stream(srv)
        except (OSError, ValueError):            # the page went away: that is all
            pass
        finally:
            srv.pages.release()

    def _write(self, event: str, obj) -> None:
        self.wfile.write(f"event: {event}\ndata: {dumps(obj)}\n\n".encode())
        self.wfile.flush()

    def _stream(self, srv) -> None:
        self.connection.settimeout(5.0)          # a page that stops reading is dropped
        self.wfile.write(b"retry: 1000\n\n")    # after a drop, the page reconnects within 1 s
        self._write("scene", srv.scene)
        live = srv.live
        if live is None:
            return
        period = 1.0 / live.cfg.view.frame_hz
        status_view = live.status_view()
        seen_f = seen_s = 0
        last_status = last_beat = 0.0
        tick = time.monotonic()
        while not srv.stopping.is_set():
            now = time.monotonic()
            seq, row = live.frames.get()
            sseq, snap = live.status.get()
            if seq != seen_f and row is not None:
                seen_f = seq
                pose = snap[2] if snap is not None else None
                self._write("frame", frame_dict(row, pose, live.cfg.arm.geometry))
                last_beat = now
            if sseq != seen_s and snap is not None and now - last_status >= 0.2:
                seen_s, last_status = sseq, now
                self._write("status", status_view.dict(snap))
                last_beat = now
            if now - last_beat >= 1.0:
                self._write("ping", {})          # lets the page tell "quiet" from "cut"
                last_beat = now
            tick = max(tick + period, now)           # paced on a grid, never catching up
            srv.stopping.wait(max(0.0, tick - time.monotonic()))


class ViewServer(ThreadingHTTPServer):
    daemon_threads = True
    allow_reuse_address = True
    request_queue_size = 64      # a burst is accepted (and what is over the cap closed), not left in SYN retries

    def __init__(self, address, scene: dict, live: Live | None = None, replay: bytes | None = None, *,
                 request_timeout_s: float = REQUEST_TIMEOUT_S, max_connections: int = MAX_CONNECTIONS,
                 allowed_host: str | None = None):
        if ":" in address[0]:
            self.address_family = socket.AF_INET6          # [::1]:PORT
        self.request_timeout_s = request_timeout_s
        self.allowed_host = address[0] if allowed_host is None else allowed_host
        self.connections = threading.BoundedSemaphore(max_connections)
        self.open_connections = self.most_connections = self.refused = 0
        self._count = threading.Lock()
        super().__init__(address, Handler)
        self.scene, self.live, self.replay = scene, live, replay
        self.files = static_files()
        self.csp = content_policy(self.files["index.html"])
        self.pages = threading.BoundedSemaphore(MAX_PAGES)
        self.stopping = threading.Event()
        self.thread: threading.Thread | None = None

    @property
    def url(self) -> str:
        host, port = self.server_address[:2]
        return f"http://{host if ':' not in host else '[' + host + ']'}:{port}/"

    def process_request(self, request, client_address) -> None:
        """A thread per connection, at most ``max_connections`` at once: one more is closed at once."""
        if not self.connections.acquire(blocking=False):
            self.refused += 1
            self.shutdown_request(request)
            return
        with self._count:
            self.open_connections += 1
            self.most_connections = max(self.most_connections, self.open_connections)
        try:
            super().process_request(request, client_address)
        except BaseException:
            self._release()
            raise

    def process_request_thread(self, request, client_address) -> None:
        try:
            super().process_request_thread(request, client_address)
        finally:
            self._release()

    def _release(self) -> None:
        with self._count:
            self.open_connections -= 1
        self.connections.release()

    def handle_error(self, request, client_address) -> None:
        """A page that went away mid-request is normal; anything else gets one line."""
        exc = sys.exc_info()[1]
        if not isinstance(exc, (ConnectionError, TimeoutError)):
            print(f"view: request from {client_address[0]} failed: {exc!r}", file=sys.stderr)

    def start(self) -> "ViewServer":
        self.thread = threading.Thread(target=self.serve_forever, kwargs={"poll_interval": 0.2},
                                       name="amm-view", daemon=True)
        self.thread.start()
        return self

    def stop(self) -> None:
        self.stopping.set()
        self.shutdown()
        self.server_close()


class ViewAddressError(ValueError):
    pass


def parse_address(text: str, default_host: str = "127.0.0.1") -> tuple[str, int]:
    """``PORT`` or ``HOST:PORT`` (``[v6]:PORT``) -> (host, port)."""
    host, _, port = text.rpartition(":")
    host = host.strip("[]") or default_host
    try:
        p = int(port)
    except ValueError:
        raise ViewAddressError(f"--view {text!r}: expected [HOST:]PORT") from None
    if not 0 <= p <= 65535:
        raise ViewAddressError(f"--view {text!r}: port must be 0..65535")
    return host, p


def is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def check_host(host: str, allow_remote: bool) -> None:
    """Loopback, or an explicit permission (then a warning on stderr)."""
    if is_loopback(host):
        return
    if not allow_remote:
        raise ViewAddressError(f"the view would bind {host}, beyond this machine: "
                               "add --view-allow-remote (or view.allow_remote = true) to allow it")
    print(f"WARNING: the live view is served on {host}: anyone who can reach this address can watch "
          "the flight (read-only)", file=sys.stderr, flush=True)


def start_live(cfg, host: str, port: int, allow_remote: bool) -> tuple[Live, ViewServer]:
    """The live view of a flight, serving on its own thread (ViewAddressError, OSError if it cannot bind)."""
    check_host(host, allow_remote)
    live = Live(cfg)
    server = ViewServer((host, port), live.scene, live=live).start()
    return live, server
