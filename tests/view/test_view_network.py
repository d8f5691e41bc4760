"""The view's server without a flight: read-only HTTP, bounded streams, and a lossy
Wi-Fi link between page and server (a proxy adding 200 ms and losing 20 %)."""

from __future__ import annotations

import http.client
import math
import random
import socket
import threading
import time
from types import SimpleNamespace

import pytest

from companion.flight.intents import CycleLog
from companion.settings.config import load_config
from companion.view.server import Live, ViewAddressError, ViewServer, check_host, parse_address
from tests.support.viewhelpers import Chromium, PageLog, chromium_path, wait_for


class FakeFlight:
    """Feeds a Live view as the loop would: a row and a status snapshot every 20 ms."""

    def __init__(self, live: Live) -> None:
        self.sink, self.hook = live.sink(None), live.hook()
        self.stop = threading.Event()
        est = SimpleNamespace(state=None)
        self.timing = SimpleNamespace(last_cycle_t=0.0, last_period_s=0.02)
        flight = SimpleNamespace(timing=self.timing, estimator=SimpleNamespace(estimate=lambda t: est),
                                 vehicle=SimpleNamespace(mode=lambda: 4, armed=lambda: True,
                                                         position_rate_hz=lambda now: 25.0,
                                                         attitude_rate_hz=lambda now: 25.0))
        self.r = SimpleNamespace(flight=flight, t_start=0.0, stop_reason="",
                                 phase=SimpleNamespace(value="track"), profile=SimpleNamespace(name="ardupilot"),
                                 link=SimpleNamespace(stats=SimpleNamespace(msgs_received=0, bad_frames=0, drops=0)),
                                 tally=SimpleNamespace(failsafes=[]))
        self.est = est
        self.sched = SimpleNamespace(overruns=0, cycles=0)
        self.thread = threading.Thread(target=self.run, daemon=True)

    def run(self) -> None:
        t = 0.0
        while not self.stop.wait(0.02):
            t += 0.02
            h = (0.07 * t, 0.2 + 0.7 * math.sin(0.2 * t), 3 + 0.2 * math.sin(0.4 * t))
            self.est.state = SimpleNamespace(pos_enu=(h[0] + 0.5, h[1], h[2] + 0.3), yaw_enu=0.1 * t)
            self.timing.last_cycle_t = t
            self.r.link.stats.msgs_received += 2
            self.sched.cycles += 1
            self.sink.write(CycleLog(t, "track", h, h, (0.0, 0.0, 0.0), (0.0,) * 7, (0.0, -0.5, 1.2), False, 0.02, "track"))
            self.hook(self.r, self.sched)


@pytest.fixture
def live_server():
    cfg = load_config("missions/short")
    live = Live(cfg)
    srv = ViewServer(("127.0.0.1", 0), live.scene, live=live).start()
    feed = FakeFlight(live)
    feed.thread.start()
    yield srv
    feed.stop.set()
    feed.thread.join(2)
    srv.stop()


def request(srv, method, path):
    c = http.client.HTTPConnection(*srv.server_address[:2], timeout=5)
    c.request(method, path)
    r = c.getresponse()
    body = r.read() if path != "/events" else r.read(300)
    c.close()
    return r.status, body


def test_read_only_only_get_of_known_paths(live_server):
    assert request(live_server, "GET", "/")[0] == 200
    assert request(live_server, "GET", "/static/three/three.module.min.js")[0] == 200
    assert request(live_server, "GET", "/static/three/LICENSE")[0] == 200
    for path in ("/static/../server.py", "/etc/passwd", "/static/", "/replay.json", "/events/x"):
        assert request(live_server, "GET", path)[0] == 404, path
    for method in ("POST", "PUT", "DELETE", "PATCH", "HEAD", "OPTIONS"):
        assert request(live_server, method, "/")[0] == 405, method
        assert request(live_server, method, "/events")[0] == 405, method
    status, body = request(live_server, "GET", "/events")
    assert status == 200 and body.startswith(b"retry: 1000\n\nevent: scene\n")


def test_addresses_loopback_by_default_elsewhere_only_when_allowed(capsys):
    assert parse_address("8000") == ("127.0.0.1", 8000)
    assert parse_address("0.0.0.0:8000") == ("0.0.0.0", 8000)
    assert parse_address("[::1]:8000") == ("::1", 8000)
    for bad in ("x", "1.2.3.4:99999", "host:"):
        with pytest.raises(ViewAddressError):
            parse_address(bad)
    check_host("127.0.0.1", False)
    with pytest.raises(ViewAddressError, match="view-allow-remote"):
        check_host("0.0.0.0", False)
    check_host("0.0.0.0", True)
    assert "WARNING" in capsys.readouterr().err


def test_a_page_that_stops_reading_costs_the_feed_nothing(live_server):
    """A client that never reads: the feeder's row() stays as fast as without it."""
    s = socket.create_connection(live_server.server_address[:2])
    s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    s.sendall(b"GET /events HTTP/1.1\r\nHost: x\r\n\r\n")
    sink = Live(load_config("missions/short")).sink(None)
    t0 = time.perf_counter()
    for k in range(20000):
        sink.write(CycleLog(k * 0.02, "track", (0, 0, 0), (0, 0, 0), (0, 0, 0), (0,) * 7, (0, 0, 0), False, 0.02, ""))
    per_row = (time.perf_counter() - t0) / 20000
    s.close()
    assert per_row < 20e-6, per_row            # a few attribute assignments, no queue, no lock


class LossyProxy:
    """TCP proxy, page <-> server: every chunk delayed 200 ms; on the event stream
    20 % of events lost, 20 % of stream connections refused, each stream cut after
    2-5 s, and one 3 s stall (open but silent)."""

    def __init__(self, upstream, seed: int = 7) -> None:
        self.up = upstream
        self.rng = random.Random(seed)
        self.ls = socket.socket()
        self.ls.bind(("127.0.0.1", 0))
        self.ls.listen(64)
        self.port = self.ls.getsockname()[1]
        self.stall_until = 0.0
        self.closed = False
        threading.Thread(target=self._accept, daemon=True).start()

    def _accept(self) -> None:
        while not self.closed:
            try:
                c, _ = self.ls.accept()
            except OSError:
                return
            threading.Thread(target=self._serve, args=(c,), daemon=True).start()

    def _serve(self, c) -> None:
        # The browser reuses connections (keep-alive): a connection becomes an
        # event stream when a "GET /events" goes up it.
        state = {"stream": False, "head": False, "cut_at": math.inf}
        try:
            u = socket.create_connection(self.up)
            threading.Thread(target=self._pump_up, args=(c, u, state), daemon=True).start()
            self._pump_down(u, c, state)
        except OSError:
            pass
        finally:
            c.close()

    def _pump_up(self, c, u, state) -> None:
        try:
            while data := c.recv(65536):
                if data.startswith(b"GET /events"):
                    if self.rng.random() < 0.2:
                        break                               # refused / reset
                    state.update(stream=True, head=True,
                                 cut_at=time.monotonic() + 0.2 + self.rng.uniform(2.0, 5.0))
                time.sleep(0.2)
                u.sendall(data)
        except OSError:
            pass
        finally:
            u.close()
            c.close()

    def _pump_down(self, u, c, state) -> None:
        buf = b""
        u.settimeout(0.05)
        while time.monotonic() < state["cut_at"] and not self.closed:
            try:
                data = u.recv(65536)
                if not data:
                    break
            except socket.timeout:
                continue
            if not state["stream"]:
                time.sleep(0.2)
                c.sendall(data)
                continue
            buf += data
            if state["head"]:                               # the response's HTTP headers
                if b"\r\n\r\n" not in buf:
                    continue
                head, buf = buf.split(b"\r\n\r\n", 1)
                state["head"] = False
                c.sendall(head + b"\r\n\r\n")
            while b"\n\n" in buf:
                part, buf = buf.split(b"\n\n", 1)
                if time.monotonic() < self.stall_until or self.rng.random() < 0.2:
                    continue                                # lost (or the link is stalled)
                threading.Timer(0.2, self._send_late, (c, part + b"\n\n")).start()
        u.close()

    @staticmethod
    def _send_late(c, data) -> None:
        try:
            c.sendall(data)
        except OSError:
            pass

    def close(self) -> None:
        self.closed = True
        self.ls.close()


@pytest.mark.slow
def test_lossy_link_degrades_gracefully(live_server):
    chromium_path()
    from playwright.sync_api import sync_playwright
    proxy = LossyProxy(live_server.server_address[:2])
    proc = Chromium()
    pw = sync_playwright().start()
    try:
        page = pw.chromium.connect_over_cdp(proc.ws).new_context().new_page()
        log = PageLog(page)
        page.goto(f"http://127.0.0.1:{proxy.port}/")
        assert wait_for(page, "window.__view.frames > 20", 20)
        time.sleep(3.0)
        f_before = page.evaluate("window.__view.frames")
        proxy.stall_until = time.monotonic() + 3.0
        assert wait_for(page, "window.__view.stale", 4.0, 0.05), "stale not shown during the stall"
        assert "stale" in page.inner_text("#conn")
        assert wait_for(page, "!window.__view.stale", 10.0), "did not recover after the stall"
        # the proxy cuts each stream 2.2-5.2 s after it opens: frames keep coming and the page
        # reopens the cut streams (waited for, not slept on: a loaded machine is slower at it)
        recovered = wait_for(page, f"window.__view.frames > {f_before + 30} && window.__view.opens >= 3", 30.0)
        v = page.evaluate("({frames: window.__view.frames, opens: window.__view.opens, bad: window.__view.bad || 0,"
                          " fps: window.__view.fps})")
        assert recovered, v
        assert log.errors == [], log.errors                    # no error of the page's own
    finally:
        pw.stop()
        proc.close()
        proxy.close()


def test_serve_with_view_serves_and_remote_needs_the_flag(tmp_path):
    import signal
    import subprocess
    import sys
    from tests.support.helpers import ROOT, Proc
    from tests.support.viewhelpers import free_tcp_port
    cfg = str(ROOT / "config" / "missions" / "short.toml")
    port, udp = free_tcp_port(), free_tcp_port()
    p = Proc(["serve", "--config", cfg, "--connect", f"udpin:127.0.0.1:{udp}", "--view", str(port)])
    try:
        assert p.wait_line(f"live view: http://127.0.0.1:{port}/", 20), p.lines
        c = http.client.HTTPConnection("127.0.0.1", port, timeout=5)
        c.request("GET", "/events")
        r = c.getresponse()
        assert r.status == 200 and b"event: frame" in r.read(4000)
        c.close()
        p.p.send_signal(signal.SIGTERM)
        assert p.p.wait(15) == 0
    finally:
        p.kill()
    r = subprocess.run([sys.executable, "-m", "companion", "serve", "--config", cfg, "--view", "0.0.0.0:0"],
                       capture_output=True, text=True, timeout=30, cwd=str(ROOT))
    assert r.returncode == 2 and "--view-allow-remote" in r.stderr
