"""One forged packet must not end a flight (issue 20, item 3).

* ``udpout`` is a connected UDP socket: the kernel hands it the peer's datagrams only;
* ``udpin`` hears only the address of the autopilot's first heartbeat, and takes another
  one only after that address has been silent for ``link.peer_switch_s`` (logged);
* a sample whose ``time_boot_ms`` jumps forward as no clock does is refused: neither
  control input nor a reboot.

Sockets on 127.0.0.1 (port 0); every wait polls with a deadline. The lockstep test is
deterministic and compares the whole setpoint stream with an unforged flight.
"""

from __future__ import annotations

import socket
import time

import pytest
from pymavlink.dialects.v20 import ardupilotmega as M

from companion.mavlink.link import Link, parse_url
from companion.runtime.clock import ManualClock, MonotonicClock
from tests.support.relhelpers import fast_mock, fly_until_phase, mission
from tests.support.sechelpers import UdpPeer, fly_inprocess, from_the_mock, signed_mock  # noqa: F401

pytestmark = pytest.mark.timeout(90)
AP = (1, 1)


def autopilot_heartbeat():
    return M.MAVLink_heartbeat_message(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_ARDUPILOTMEGA,
                                       M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4, M.MAV_STATE_STANDBY, 3)


def forged_position(time_boot_ms=4_000_000_000, north=2.0):
    return M.MAVLink_local_position_ned_message(time_boot_ms, north, 0.0, -3.0, 0.0, 0.0, 0.0)


def drain_until(link, pred, timeout_s=10.0):
    """Drain ``link`` until a drained message satisfies ``pred``; every message drained."""
    got, end = [], time.monotonic() + timeout_s
    while time.monotonic() < end:
        batch = [m for m, _t in link.drain()]
        got += batch
        if any(pred(m) for m in batch):
            return got
        time.sleep(0.005)
    raise AssertionError(f"nothing expected arrived in {timeout_s} s: {[m.get_type() for m in got]}")


def test_udpout_hears_only_its_peer():
    peer = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    peer.bind(("127.0.0.1", 0))
    link = Link(parse_url(f"udpout:127.0.0.1:{peer.getsockname()[1]}"), MonotonicClock())
    try:
        assert link.open() and link.send(autopilot_heartbeat())    # (bound to its port by now)
        ours = link.conn.port.getsockname()
        genuine = UdpPeer(ours[1], *AP, via=peer)
        forger = UdpPeer(ours[1], *AP)                       # the autopilot's ids, another address
        forger.send(forged_position(north=20.0))
        genuine.send(autopilot_heartbeat())
        got = drain_until(link, lambda m: m.get_type() == "HEARTBEAT")
        assert [m.get_type() for m in got] == ["HEARTBEAT"]  # the forged position never reached us
        forger.close()
    finally:
        link.close()
        peer.close()


def test_udpin_hears_the_first_autopilots_address_only_and_switches_after_its_silence():
    clock = ManualClock()
    link = Link(parse_url("udpin:127.0.0.1:0"), clock, peer_switch_s=3.5)
    try:
        assert link.open()
        port = link.conn.port.getsockname()[1]
        ap, forger = UdpPeer(port, *AP), UdpPeer(port, *AP)
        ap.send(autopilot_heartbeat())
        drain_until(link, lambda m: m.get_type() == "HEARTBEAT")
        link.lock_peer(AP)                                   # the flight step bound it (Address)
        (note,) = link.take_notices()
        assert f"127.0.0.1:{ap.sock.getsockname()[1]}" in note and "3.5 s" in note, note
        forger.send(forged_position())
        forger.send(autopilot_heartbeat())
        clock.advance(1.0)                                   # the autopilot talks: nobody else is heard
        ap.send(M.MAVLink_attitude_message(1000, 0, 0, 0, 0, 0, 0))
        got = drain_until(link, lambda m: m.get_type() == "ATTITUDE")
        assert [m.get_type() for m in got] == ["ATTITUDE"]
        assert link.stats.other_address == 2
        assert link.send(autopilot_heartbeat())               # ours go to the autopilot only
        assert drain_sock(ap)
        assert forger.recv() == []
        # the autopilot silent for longer than peer_switch_s: a heartbeat of the same
        # system and component from a new address takes over, and says so
        clock.advance(3.6)
        forger.send(forged_position())                       # not a heartbeat: still refused
        forger.send(autopilot_heartbeat())
        got = drain_until(link, lambda m: m.get_type() == "HEARTBEAT")
        assert [m.get_type() for m in got] == ["HEARTBEAT"] and link.stats.other_address == 3
        (note,) = link.take_notices()
        assert "now talks from" in note and f":{forger.sock.getsockname()[1]}" in note, note
        ap.close()
        forger.close()
    finally:
        link.close()


def drain_sock(peer, timeout_s=5.0):
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        got = peer.recv()
        if got:
            return got
        time.sleep(0.01)
    return []


def _forge_at_track(delay_s, frame_msg):
    """fly_until_phase's action: push one forged frame from the autopilot's ids, as if it
    came over the autopilot's own link (lockstep: the link's next drain)."""
    def forge(lk, runner):
        mav = M.MAVLink(None, srcSystem=AP[0], srcComponent=AP[1])
        runner.link.push(frame_msg.pack(mav))
    return (delay_s, forge)


def test_a_forged_sample_from_the_future_is_neither_control_input_nor_a_reboot():
    cfg = mission()
    clean = fly_until_phase(cfg, fast_mock(), "track", (3.0, lambda lk, r: None))
    forged = fly_until_phase(cfg, fast_mock(), "track", _forge_at_track(3.0, forged_position()))
    s = forged.summary
    assert s["completed"] and s["landed"] and s["failsafes"] == [], s["failsafes"]
    assert s["autopilot_reboots"] == 0
    assert forged.runner.flight.vehicle.time_jumps == 1
    # refused whole: every setpoint is the unforged flight's, to the bit
    assert [(t, m.vx, m.vy, m.vz, m.yaw_rate) for t, m in forged.setpoints()] == \
        [(t, m.vx, m.vy, m.vz, m.yaw_rate) for t, m in clean.setpoints()]
    assert any("ahead of the autopilot's clock" in text for _t, text in forged.runner.tally.notes)


@pytest.mark.timeout(150)
def test_one_forged_packet_over_udp_ends_no_flight(signed_mock):
    """The issue's probe: one unsigned LOCAL_POSITION_NED claiming system 1 with
    time_boot_ms = 4e9, mid-track: from another address (the connected socket drops
    it) and from the autopilot's own address (the time-jump rule refuses it). The mock
    and the companion share this process, so 4x, not 10x; a failsafe of the machine's
    own overload (both cores busy) is not the forger's and is allowed."""
    srv = signed_mock("ardupilot", key=None, speedup=4.0)
    cfg = mission()
    sent = {}

    def each(r):
        if r.phase.value != "track":
            return
        t = r.flight.in_phase(r.clock.now())
        ours = r.link.conn.port.getsockname()[1]
        if t >= 2.0 and "elsewhere" not in sent:
            sent["elsewhere"] = UdpPeer(ours, *AP)
            sent["elsewhere"].send(forged_position())
        if t >= 4.0 and "same address" not in sent:
            sent["same address"] = UdpPeer(ours, *AP, via=from_the_mock(srv))
            sent["same address"].send(forged_position())

    runner, _link = fly_inprocess(cfg, srv.port, each, speedup=4.0)
    for peer in sent.values():
        peer.close()
    s = runner.summary()
    assert set(sent) == {"elsewhere", "same address"}, s["failsafes"]
    assert s["landed"] and [f for f in s["failsafes"] if not f["reason"].startswith("overload")] == [], \
        s["failsafes"]
    assert s["autopilot_reboots"] == 0
    assert runner.flight.vehicle.time_jumps == 1          # only the one from its address reached us
