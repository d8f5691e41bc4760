"""A second companion or a ground station commanding our autopilot: reported, never fought.

Real UDP on 127.0.0.1: the mock serves one port; the companion and the
other party are two clients of it, as on a shared radio or a router. What
the companion can see is what a real autopilot shows: the target it is
following (POSITION_TARGET_LOCAL_NED), the answers it sends to the other
party's commands (COMMAND_ACK with MAVLink 2 target ids), and - through a
router - the other components' heartbeats.
"""

from __future__ import annotations

import pytest
from pymavlink.dialects.v20 import ardupilotmega as M

from companion.runtime import app
from companion.flight.records import AckResult, CommandAck, CommandKind, Family, Heartbeat, Sender
from companion.mavlink.conflicts import ConflictMonitor
from companion.settings.config import load_config
from companion.flight.vehicle import VehicleView
from tests.support.sechelpers import fly_inprocess, from_the_mock, setpoint_msg, signed_mock, udp_peer  # noqa: F401

pytestmark = pytest.mark.timeout(60)
AP = (1, 1)


def kinds(runner):
    return {(c["kind"], tuple(c["source"])) for c in app.conflicts(runner)}


def test_second_companion_streaming_setpoints_is_reported(signed_mock, udp_peer):
    srv = signed_mock("ardupilot", key=None)
    cfg = load_config("missions/short.toml")
    other = {}
    track_setpoints = {"n": 0, "t0": None, "t1": None}

    def each(r):
        if r.phase.value != "track":
            return
        if not other:
            other["to_ap"] = udp_peer(srv.port, 1, 192)                        # its commands
            other["router"] = udp_peer(r.link.conn.port.getsockname()[1], 1, 192,   # its heartbeat, routed
                                       via=from_the_mock(srv))                  # (from the autopilot's address)
            track_setpoints["t0"] = r.clock.now()
            track_setpoints["n0"] = r.tally.setpoints_sent
        track_setpoints["t1"], track_setpoints["n"] = r.clock.now(), r.tally.setpoints_sent
        other["to_ap"].send(setpoint_msg(AP, (0.8, -0.8, 0.0)))
        if r.clock.now() - other.get("hb_t", -1e9) >= 1.0:      # its 1 Hz heartbeat: a late cycle
            other["hb_t"] = r.clock.now()                         # cannot skip a whole second of it
            other["router"].send(M.MAVLink_heartbeat_message(M.MAV_TYPE_ONBOARD_CONTROLLER,
                                                             M.MAV_AUTOPILOT_INVALID, 0, 0, 4, 3))

    runner, _link = fly_inprocess(cfg, srv.port, each)
    found = kinds(runner)
    assert ("second_companion", (1, 192)) in found, found
    assert any(k == "foreign_setpoint" for k, _ in found), found
    warnings = [t for _, t in runner.tally.notes if t.startswith("WARNING conflict")]
    assert len(warnings) == len(app.conflicts(runner))          # one warning per (source, kind)
    # Not fought: we kept our own rate (no burst to out-shout it) and never took the mode back.
    span = track_setpoints["t1"] - track_setpoints["t0"]
    rate = (track_setpoints["n"] - track_setpoints["n0"]) / span
    assert rate <= cfg.rate.control_hz * 1.05, rate
    assert sum(1 for p in runner.tally.phases if p == "set_mode") == 1


def test_ground_station_mode_change_is_reported_and_not_undone(signed_mock, udp_peer):
    srv = signed_mock("ardupilot", key=None)
    cfg = load_config("missions/short.toml")
    gcs = {}
    modes_after = []

    def each(r):
        if r.phase.value == "track" and not gcs and r.clock.now() - r.flight.phase_t0 > 3.0:
            gcs["peer"] = udp_peer(srv.port, 255, 190)
            gcs["peer"].send(M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 4, 3))
            gcs["peer"].send(M.MAVLink_set_mode_message(AP[0], M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 5))
            gcs["t"] = r.clock.now()
        elif gcs and r.clock.now() - gcs["t"] > 0.5:
            modes_after.append(srv.status().mode)

    runner, _link = fly_inprocess(cfg, srv.port, each, until_s=50.0)   # it stays with the pilot: no landing to wait for
    found = kinds(runner)
    assert ("foreign_command", (255, 190)) in found, found
    detail = [c["detail"] for c in app.conflicts(runner) if c["kind"] == "foreign_command"][0]
    assert "mode change" in detail
    assert runner.summary()["failsafes"], "the runner yielded control"
    assert modes_after and "GUIDED" not in modes_after, modes_after     # never switched back


def test_acks_to_someone_else_do_not_answer_our_commands():
    """A GCS's arm command acked by the autopilot must not count as our arming acked."""
    v = VehicleView(0, own_component=191)
    v.update(Heartbeat(0.0, 1, 1, Sender.AUTOPILOT, Family.ARDUPILOT, False, 0), (1, 1))
    arm, ok = CommandKind.ARM, AckResult.ACCEPTED
    assert not v.update(CommandAck(0.1, arm, ok, 0, (255, 190)), (1, 1))
    assert v.update(CommandAck(0.1, arm, ok, 0, (1, 191)), (1, 1))
    assert v.update(CommandAck(0.1, arm, ok, 0, (0, 0)), (1, 1))              # MAVLink 1 style: unset


def test_monitor_quiet_on_our_own_echo_and_gcs_heartbeats():
    mon = ConflictMonitor()
    mav = M.MAVLink(None, 1, 1)
    me = (1, 191)

    def rx(msg, src=(1, 1)):
        msg.pack(M.MAVLink(None, *src))
        return mon.on_receive(msg, t)

    t = 0.0
    assert rx(M.MAVLink_heartbeat_message(2, 3, 0, 0, 4, 3)) == []        # the autopilot
    assert rx(M.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3), (255, 190)) == []   # a GCS: noted only
    assert rx(M.MAVLink_heartbeat_message(26, 8, 0, 0, 4, 3), (1, 154)) == []     # its gimbal
    assert rx(M.MAVLink_heartbeat_message(18, 8, 0, 0, 4, 3), (1, 192))[0].kind == "second_companion"
    for k in range(100):
        t = k * 0.02
        sp = setpoint_msg(AP, (0.3 + 0.01 * k, -0.2, 0.05))
        mon.on_send(sp, t, me)
        if k % 10 == 5:
            echo = M.MAVLink_position_target_local_ned_message(
                0, M.MAV_FRAME_LOCAL_NED, sp.type_mask, 0, 0, 0, sp.vx, sp.vy, sp.vz, 0, 0, 0, 0, 0)
            assert rx(echo) == []
        ack = M.MAVLink_command_ack_message(400, 0, 0, 0, *me)
        assert rx(ack) == []
    assert [c["kind"] for c in mon.report()] == ["second_companion"]
    assert mon.ground_stations == {(255, 190)}
    del mav
