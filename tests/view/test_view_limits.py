"""The view's server against slow, many and misaddressed clients (issue 20, item 8):
a read timeout for idle or half-sent requests, a cap on connections, a Host check
(DNS rebinding), and IPv6 loopback. Sockets on loopback, port 0; waits poll with deadlines."""

from __future__ import annotations

import http.client
import socket
import time

import pytest

from companion.settings.config import load_config
from companion.view import server as view_server
from companion.view.server import Live, ViewServer, start_live

pytestmark = pytest.mark.timeout(60)
MAX_CONNECTIONS = getattr(view_server, "MAX_CONNECTIONS", 32)


@pytest.fixture
def server():
    made = []

    def start(host="127.0.0.1", **kw):
        live = Live(load_config("missions/short"))
        srv = ViewServer((host, 0), live.scene, live=live, **kw).start()
        made.append(srv)
        return srv

    yield start
    for srv in made:
        srv.stop()


def get(srv, path="/", host_header=None, family_host=None):
    c = http.client.HTTPConnection(family_host or srv.server_address[0], srv.server_address[1], timeout=10)
    c.putrequest("GET", path, skip_host=host_header is not None)
    if host_header is not None:
        c.putheader("Host", host_header)
    c.endheaders()
    r = c.getresponse()
    body = r.read()
    c.close()
    return r.status, body


def closed_by_server(sock, timeout_s) -> bool:
    """True once the server closed ``sock`` (recv returns b"" or a reset) within ``timeout_s``."""
    sock.settimeout(0.2)
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        try:
            data = sock.recv(4096)
        except socket.timeout:
            continue
        except OSError:
            return True
        if not data:
            return True
    return False


def test_an_idle_or_half_sent_request_is_dropped_after_the_read_timeout(server):
    """It held a thread for ever: 1100 of them used up 1024 descriptors."""
    srv = server(request_timeout_s=0.5)
    idle = socket.create_connection(srv.server_address[:2])
    half = socket.create_connection(srv.server_address[:2])
    try:
        half.sendall(b"GET / HTTP/1.1\r\nHo")          # and never the rest
        assert closed_by_server(idle, 10) and closed_by_server(half, 10)
    finally:
        idle.close()
        half.close()
    assert get(srv)[0] == 200


def test_connections_beyond_the_cap_are_closed_at_once_and_the_server_recovers(server):
    srv = server(request_timeout_s=2.0)
    socks = []
    for _ in range(MAX_CONNECTIONS + 60):               # idle connections, never a request
        s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        s.setblocking(False)
        s.connect_ex(srv.server_address[:2])
        socks.append(s)
    try:
        end = time.monotonic() + 10
        while srv.refused == 0 and time.monotonic() < end:
            time.sleep(0.02)
        assert srv.refused > 0                           # those over the cap: closed when accepted
        assert srv.most_connections <= MAX_CONNECTIONS   # never more threads and descriptors than that
    finally:
        for s in socks:
            s.close()
    end = time.monotonic() + 20                          # the idle ones time out: served again
    while time.monotonic() < end:
        try:
            if get(srv)[0] == 200:
                break
        except OSError:
            pass
        time.sleep(0.1)
    else:
        raise AssertionError("the view did not serve again after the idle connections")


@pytest.mark.parametrize("host, status", [("evil.example.com", 403), ("evil.example.com:{port}", 403),
                                          ("127.0.0.1:{port}", 200), ("localhost:{port}", 200),
                                          ("LOCALHOST", 200), ("[::1]:{port}", 200), ("127.0.0.2", 200),
                                          ("", 400), ("10.1.2.3:{port}", 403)])
def test_a_host_header_that_is_not_loopback_or_the_configured_host_is_refused(server, host, status):
    """A page of another site whose name was made to resolve to 127.0.0.1 (DNS
    rebinding) sends its own name as Host: it must not read the view."""
    srv = server()
    got, body = get(srv, "/", host.format(port=srv.server_address[1]))
    assert got == status, body
    if status != 200:                                    # the event stream too
        assert get(srv, "/events", host.format(port=srv.server_address[1]))[0] == status


def test_the_configured_host_is_allowed(server):
    srv = server(host="127.0.0.1", allowed_host="amm-companion.local")
    assert get(srv, "/", f"amm-companion.local:{srv.server_address[1]}")[0] == 200
    assert get(srv, "/", "other.local")[0] == 403


def test_the_view_serves_on_ipv6_loopback():
    try:
        probe = socket.socket(socket.AF_INET6, socket.SOCK_STREAM)
        probe.bind(("::1", 0))
        probe.close()
    except OSError as err:
        pytest.skip(f"no IPv6 loopback here: {err}")
    live, srv = start_live(load_config("missions/short"), "::1", 0, False)
    try:
        assert srv.url.startswith("http://[::1]:")
        status, body = get(srv, "/", family_host="::1")
        assert status == 200 and b"<html" in body.lower()
    finally:
        srv.stop()
