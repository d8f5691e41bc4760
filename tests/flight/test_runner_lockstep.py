"""The flight loop (pure step + shell) in lockstep with a fake autopilot: every phase, failsafes, service."""

from __future__ import annotations

import dataclasses

import pytest

from companion.runtime import app
from companion.runtime.clock import ManualClock
from companion.settings.config import load_config
from companion.flight.mission import SERVICE
from companion.runtime.loop import FlightLoop

from tests.support.fakeap import FakeAutopilot, FakeLink

RATE = 50.0


def setup(mission="missions/short.toml", autopilot="ardupilot", table=None, mission_changes=None, **ap_kw):
    cfg = load_config(mission)
    if mission_changes:
        cfg = dataclasses.replace(cfg, mission=dataclasses.replace(cfg.mission, **mission_changes))
    clock = ManualClock()
    ap = FakeAutopilot(autopilot, **ap_kw)
    link = FakeLink(ap, clock)
    kw = {} if table is None else {"table": table}
    runner = FlightLoop(cfg, app.make_core(cfg), link, clock, **kw)
    return cfg, clock, ap, runner


def cycle(clock, ap, runner, n=1):
    for _ in range(n):
        clock.advance(1 / RATE)
        ap.advance(1 / RATE)
        runner.step()


def fly_until(clock, ap, runner, phase=None, limit_s=400.0):
    while clock.now() < limit_s and not runner.finished:
        cycle(clock, ap, runner)
        if phase is not None and runner.phase.value == phase:
            return True
    return runner.finished


def test_a_cycle_is_at_or_after_everything_it_drained():
    # Reading a real socket takes time, and each message is stamped when read. The cycle's
    # time is read after the drain, so no record it uses is from after it: the replay
    # rebuilds each cycle's pose from what it had received (in a suite run under load, the
    # replay drew the arm's end 1.5 cm from the logged h while the loop read its clock first).
    cfg, clock, ap, runner = setup()
    drain = runner.link.drain

    def slow_drain():
        clock.advance(0.003)
        return drain()

    runner.link.drain = slow_drain
    step, seen = runner.flight.step, []

    def spy(now, inbox):
        seen.append((now, [item.record.t_s for item in inbox if hasattr(item, "record")]))
        return step(now, inbox)

    runner.flight.step = spy
    cycle(clock, ap, runner, 200)
    assert sum(len(ts) for _now, ts in seen) > 200
    assert all(t <= now for now, ts in seen for t in ts)


def test_landed_stays_true_when_heartbeats_stop_after_the_landing():
    # The summary is made after the exit's parameter restore, which may take
    # seconds on a lossy link: the landing seen then must still count.
    cfg, clock, ap, runner = setup()
    assert fly_until(clock, ap, runner)
    assert runner.summary()["landed"]
    clock.advance(10 * cfg.failsafe.heartbeat_fresh_s)       # nothing heard since
    assert not runner.flight.landed(clock.now())
    assert runner.summary()["landed"]


def test_short_mission_every_phase_in_order():
    cfg, clock, ap, runner = setup()
    assert fly_until(clock, ap, runner)
    s = runner.summary()
    assert s["phases"] == ["connect", "wait_healthy", "set_mode", "arm", "takeoff", "goto_start",
                           "track", "hold", "land", "done"]
    assert s["landed"] and s["completed"] and s["failsafes"] == []
    assert s["rms_error_m"] < 0.05, s
    assert ap.params["GUID_TIMEOUT"] == pytest.approx(0.5)       # shortened
    assert s["timeout_param"] == {"name": "GUID_TIMEOUT", "found": 3.0, "set": pytest.approx(0.5)}
    assert any(c[1] == 183 for c in ap.commands)                  # DO_SET_SERVO
    assert ap.servo[8] != 0
    # the arm commands stay inside their rate bound
    servo_cmds = [c for c in ap.commands if c[1] == 183]
    span = max(c[0] for c in servo_cmds) - min(c[0] for c in servo_cmds)
    assert len(servo_cmds) <= 3 * cfg.servos.max_rate_hz * span + 3


def test_arming_refused_then_retried():
    cfg, clock, ap, runner = setup(refuse_arms=2)
    assert fly_until(clock, ap, runner, "takeoff")
    arms = [c for c in ap.commands if c[1] == 400]
    assert len(arms) == 3
    assert any("PreArm" in text for _t, text in runner.tally.notes)


def test_arming_refused_for_good_gives_up():
    cfg, clock, ap, runner = setup(refuse_arms=1000)
    assert fly_until(clock, ap, runner)
    s = runner.summary()
    assert s["phases"][-1] == "done" and "takeoff" not in s["phases"]
    assert not s["completed"]


def test_px4_prestreams_before_offboard_and_uses_actuators():
    cfg, clock, ap, runner = setup("missions/saddle_px4.toml", "px4",
                                   mission_changes={"duration_s": 10.0, "settle_s": 2.0})
    assert fly_until(clock, ap, runner)
    s = runner.summary()
    assert s["completed"] and s["landed"], s
    mode_cmds = [c for c in ap.commands if c[1] == 176 and c[2][1] == 6]
    first_sp = ap.setpoints[0][0]
    assert mode_cmds[0][0] - first_sp >= 1.0                      # pre-stream of >= 1 s
    assert any(c[1] == 187 for c in ap.commands)                  # DO_SET_ACTUATOR
    assert not any(c[1] == 183 for c in ap.commands)
    assert ap.params["COM_OF_LOSS_T"] == pytest.approx(0.5)


def test_heartbeat_loss_stops_commanding_and_does_not_resume():
    cfg, clock, ap, runner = setup()
    assert fly_until(clock, ap, runner, "track")
    cycle(clock, ap, runner, 100)
    ap.silent = True
    t_cut = clock.now()
    cycle(clock, ap, runner, int(RATE * 6))
    assert runner.phase.value == "failsafe"
    # telemetry stops first (0.5 s), then the heartbeat (3.5 s): either way a failsafe
    assert runner.summary()["failsafes"][0]["reason"].startswith(("telemetry", "autopilot heartbeat"))
    assert runner.flight.hb_lost
    ap.silent = False
    n_before = len(ap.setpoints)
    fly_until(clock, ap, runner)
    s = runner.summary()
    assert s["phases"][-2:] == ["failsafe", "done"] and s["landed"] and not s["completed"]
    # after the link came back nothing but zero velocity, then LAND
    later = [m for t, m in ap.setpoints[n_before:]]
    assert all((m.vx, m.vy, m.vz) == (0.0, 0.0, 0.0) for m in later)
    assert any(c[1] == 176 and c[2][1] == 9 for c in ap.commands if c[0] > t_cut)


def test_pilot_mode_change_yields_at_once():
    cfg, clock, ap, runner = setup()
    assert fly_until(clock, ap, runner, "track")
    cycle(clock, ap, runner, 50)
    ap.mode = 5                                                 # pilot: LOITER
    ap.next_hb = ap.t                                           # heartbeat now
    cycle(clock, ap, runner, 1)
    t_hb = ap.t
    assert runner.phase.value == "failsafe"
    cycle(clock, ap, runner, 200)
    assert not [m for t, m in ap.setpoints if t > t_hb]         # not one setpoint more
    assert not [c for c in ap.commands if c[0] > t_hb and c[1] == 176]   # no fight


def test_nan_telemetry_holds_then_failsafes():
    cfg, clock, ap, runner = setup()
    assert fly_until(clock, ap, runner, "track")
    ap.pos[0] = float("nan")
    cycle(clock, ap, runner, 3)
    last = ap.setpoints[-1][1]
    assert (last.vx, last.vy, last.vz) == (0.0, 0.0, 0.0)
    cycle(clock, ap, runner, 40)
    assert runner.phase.value == "failsafe"
    assert "non-finite" in runner.summary()["failsafes"][0]["reason"]


def test_sigint_stops_motion_and_lands():
    cfg, clock, ap, runner = setup()
    assert fly_until(clock, ap, runner, "track")
    runner.request_stop("SIGINT")
    cycle(clock, ap, runner, 1)
    assert runner.phase.value == "failsafe"
    m = ap.setpoints[-1][1]
    assert (m.vx, m.vy, m.vz) == (0.0, 0.0, 0.0)
    fly_until(clock, ap, runner)
    assert runner.summary()["landed"]


def test_service_waits_for_guided_tracks_and_yields():
    cfg, clock, ap, runner = setup("missions/short.toml", table=SERVICE)
    assert fly_until(clock, ap, runner, "idle", 60)
    # the pilot takes off in another mode, then hands over
    ap.mode, ap.armed, ap.pos[2] = 2, True, -3.0
    cycle(clock, ap, runner, 100)
    assert runner.phase.value == "idle" and not ap.setpoints
    ap.mode = 4
    fly_until(clock, ap, runner, "track", clock.now() + 5)
    f = runner.flight
    start_h = f.core.forward(f.q_of(f.estimator.estimate(clock.now()).state))
    assert f.trajectory.at(0.0)[0] == pytest.approx(start_h, abs=0.05)   # from where it is
    cycle(clock, ap, runner, 100)
    assert len(ap.setpoints) > 90
    ap.mode = 5
    ap.next_hb = ap.t
    cycle(clock, ap, runner, 1)
    t_hb = ap.t
    assert runner.phase.value == "idle"
    cycle(clock, ap, runner, 50)
    assert not [m for t, m in ap.setpoints if t > t_hb]
    runner.request_stop("SIGTERM")
    cycle(clock, ap, runner, 1)
    assert runner.finished


def test_no_heartbeat_from_a_hung_loop():
    cfg, clock, ap, runner = setup()
    assert fly_until(clock, ap, runner, "track")
    sent_before = runner.flight.last_heartbeat_sent
    clock.advance(1.2)                    # the loop hung for 60 periods: a heartbeat is due
    ap.advance(1.2)
    runner.step()
    assert runner.flight.last_heartbeat_sent == sent_before   # no heartbeat from that cycle
    cycle(clock, ap, runner, 60)
    assert runner.flight.last_heartbeat_sent > sent_before    # healthy again: heartbeats resume
