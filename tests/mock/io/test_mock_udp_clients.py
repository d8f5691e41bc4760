"""The mock's udpin endpoint: clients it has not heard from are forgotten, and its port
is its own (issue 20, items 7 and 10). Real UDP sockets on 127.0.0.1, port 0; every
wait polls with a deadline (the machine may be loaded)."""

from __future__ import annotations

import socket
import time

import pytest
from pymavlink.dialects.v20 import ardupilotmega as M

from sitl_mock import MockServer
from sitl_mock.io.endpoints import EndpointError, open_endpoint
from tests.support.mockhelpers import fast_config

pytestmark = pytest.mark.timeout(60)


def heartbeat() -> bytes:
    return M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3).pack(
        M.MAVLink(None, srcSystem=255, srcComponent=190))


def until(pred, timeout_s: float, what: str):
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if pred():
            return
        time.sleep(0.02)
    raise AssertionError(f"timed out waiting for {what}")


def test_clients_it_has_not_heard_from_are_forgotten():
    """1000 source ports write once and go away; one client keeps talking. The mock
    forgets the 1000 (it wrote every frame to each of them for ever) and keeps the live one."""
    with MockServer(["udpin:127.0.0.1:0"], fast_config(), speedup=1.0, client_timeout_s=1.0) as srv:
        port = srv.port
        live = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        live.bind(("127.0.0.1", 0))
        live.settimeout(0.2)
        try:
            frame = heartbeat()
            conn = srv.endpoints[0].conn
            clients = conn.clients
            ports = []
            try:
                for k in range(1000):       # 1000 distinct source ports (all open at once)
                    ports.append(socket.socket(socket.AF_INET, socket.SOCK_DGRAM))
                    ports[-1].sendto(frame, ("127.0.0.1", port))
                    if k % 50 == 49:        # the receive buffer holds a few hundred datagrams
                        until(lambda: len(clients) + conn.expired >= k - 10, 10, "the mock to read them")
            finally:
                for s in ports:
                    s.close()

            def live_talks_and_the_rest_expired():
                live.sendto(frame, ("127.0.0.1", port))
                with srv.lock:
                    return set(clients) == {live.getsockname()}
            until(live_talks_and_the_rest_expired, 20, "the silent clients to expire")
            assert conn.expired >= 900
            got = b""
            end = time.monotonic() + 10
            while b"\xfd" not in got and time.monotonic() < end:   # the live client is still answered
                live.sendto(frame, ("127.0.0.1", port))
                try:
                    got += live.recv(65536)
                except socket.timeout:
                    pass
            assert got, "the live client got nothing"
        finally:
            live.close()


@pytest.mark.parametrize("holder", ["SO_REUSEADDR socket", "another mock"])
def test_a_udp_port_in_use_is_refused_not_shared(holder):
    """pymavlink's mavudp binds udpin with SO_REUSEADDR, so a second program on the
    port bound too and both ran, each getting some of the datagrams."""
    first = None
    if holder == "SO_REUSEADDR socket":
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        s.bind(("127.0.0.1", 0))
        port, close = s.getsockname()[1], s.close
    else:
        first = MockServer(["udpin:127.0.0.1:0"], fast_config()).start()
        port, close = first.port, first.stop
    try:
        with pytest.raises(EndpointError) as err:
            open_endpoint(f"udpin:127.0.0.1:{port}")
        assert "already in use" in str(err.value) and str(port) in str(err.value)
    finally:
        close()
