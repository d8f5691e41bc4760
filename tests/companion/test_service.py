"""``amm serve`` against sitl_mock with a fake NOTIFY_SOCKET (systemd's protocol)."""

from __future__ import annotations

import signal
import socket
import time

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from companion.bridge import Encoder, heartbeat_message
from companion.clock import MonotonicClock
from companion.link import Link, parse_url
from tests.companion.helpers import proc, mock_server  # noqa: F401 (fixtures)


def recv_until(sock, want: bytes, timeout: float) -> list[bytes]:
    got, end = [], time.monotonic() + timeout
    while time.monotonic() < end:
        try:
            got.append(sock.recv(4096))
        except socket.timeout:
            continue
        if want in got[-1]:
            return got
    raise AssertionError(f"no {want!r} in {got!r}")


def wait(pred, timeout: float, what: str):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pred():
            return
        time.sleep(0.02)
    raise AssertionError(f"timed out waiting for {what}")


@pytest.mark.timeout(90)
def test_service_ready_watchdog_handover_yield_and_sigterm(proc, mock_server, tmp_path):
    speedup = 5.0
    srv = mock_server(speedup=speedup, endpoints=("udpin:127.0.0.1:0", "udpin:127.0.0.1:0"))
    port_companion, port_gcs = srv.addresses[0][1], srv.addresses[1][1]
    notify = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    notify.bind(str(tmp_path / "notify.sock"))
    notify.settimeout(0.2)
    gcs = Link(parse_url(f"udpout:127.0.0.1:{port_gcs}"), MonotonicClock(), source_system=255,
               source_component=190)
    try:
        p = proc(["serve", "--config", "missions/short.toml", "--connect",
                  f"udpout:127.0.0.1:{port_companion}", "--speedup", str(speedup),
                  "--out", str(tmp_path)], env={"NOTIFY_SOCKET": str(tmp_path / "notify.sock")})
        recv_until(notify, b"READY=1", 30)
        recv_until(notify, b"WATCHDOG=1", 5)
        setpoints = lambda: srv.call(lambda ap, now: len(ap.sp_times))
        time.sleep(0.5)
        assert setpoints() == 0                        # STABILIZE: the service sends nothing

        # the pilot (a GCS here) switches to GUIDED, arms and takes off
        assert gcs.open()
        gcs.send(heartbeat_message())
        enc = Encoder(1, 1)
        for cmd, params in ((176, (1, 4)), (400, (1,)), (22, (0, 0, 0, 0, 0, 0, 3.0))):
            gcs.send(enc.command_long(cmd, params))
            time.sleep(0.3)
        wait(lambda: setpoints() > 25, 30, "the service to take over and track")
        assert srv.status().mode == "GUIDED"

        # control taken back: no setpoint after the heartbeat that says so
        srv.call(lambda ap, now: ap.pilot_mode("LOITER", now))
        time.sleep(1.0)
        t_term = time.monotonic()
        p.p.send_signal(signal.SIGTERM)
        rc, _ = p.finish(10)
        assert time.monotonic() - t_term < 1.0          # clean exit in under a second
        assert rc == 0
        recv_until(notify, b"STOPPING=1", 2)
    finally:
        gcs.close()
        notify.close()

    (tlog,) = tmp_path.glob("*/flight.tlog")
    log = mavutil.mavlink_connection(str(tlog), dialect="ardupilotmega")
    msgs = []
    while (m := log.recv_match()) is not None:
        msgs.append(m)
    loiter = next(i for i, m in enumerate(msgs) if m.get_type() == "HEARTBEAT"
                  and m.get_srcComponent() == 1 and m.custom_mode == 5)
    track = [m for m in msgs[:loiter] if m.get_type() == "SET_POSITION_TARGET_LOCAL_NED"]
    assert len(track) > 25 and any(abs(m.vx) + abs(m.vy) + abs(m.vz) > 0 for m in track)
    assert not [m for m in msgs[loiter:] if m.get_type() == "SET_POSITION_TARGET_LOCAL_NED"]
    assert any("mode changed" in l or "-> idle" in l for l in p.lines)


@pytest.mark.timeout(30)
def test_service_bad_config_exits_2(proc, tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('[link]\nurl = "udpout:127.0.0.1:15400"\nbogus = 1\n')
    p = proc(["serve", "--config", str(bad)])
    rc, _ = p.finish(20)
    assert rc == 2 and any("link.bogus" in l for l in p.lines)
