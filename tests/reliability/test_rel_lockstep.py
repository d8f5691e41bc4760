"""Failsafes of the real companion against sitl_mock in lockstep (deterministic, fast).

Each test injects one of the mock's faults into a flight and checks what
the companion sent (every message, recorded with its clock time) and what
the simulated vehicle did.
"""

from __future__ import annotations

import math

import pytest

from companion.settings.config import CircleParams
from tests.support.relhelpers import SP, fast_mock, fly, fly_until_phase, mission, moving

RATE = 50.0
CYCLE = 1.0 / RATE
#: 1 m/s around a 2 m circle: fast enough that stopping is visible.
FAST = {"name": "circle", "circle": CircleParams(center=(0.0, 0.0, 3.0), radius=2.0,
                                                 period_s=4.0 * math.pi)}


def cut(lk, _r):
    lk.up.cut()
    lk.down.cut()


def restore(lk, _r):
    lk.up.restore()
    lk.down.restore()


def last_moving(f, after=-math.inf):
    ts = [t for t, m in f.setpoints(after) if moving(m)]
    return max(ts) if ts else None


def finite_setpoints(f):
    for _t, m in f.setpoints():
        vals = (m.vx, m.vy, m.vz, m.afx, m.afy, m.afz, m.yaw, m.yaw_rate, m.x, m.y, m.z)
        assert all(math.isfinite(v) for v in vals), m


# --- 1. link cut mid-track ----------------------------------------------------------

@pytest.mark.parametrize("action, timeout", [("land", 0.5), ("hold", 0.5), ("land", 0.25)])
@pytest.mark.timeout(60)
def test_link_cut_mid_track_stops_holds_and_never_resumes(action, timeout):
    cfg = mission(trajectory=FAST, failsafe={"action": action, "telemetry_timeout_s": timeout},
                  mission={"duration_s": 20.0, "settle_s": 5.0})
    valid = []                                   # (t, estimate valid) every cycle
    state = {}

    def each(f):
        r = f.runner
        valid.append((r.clock.now(), r.flight.estimator.estimate(r.clock.now()).state is not None))
        if "t_cut" not in state and r.phase.value == "track" and r.flight.in_phase(r.clock.now()) >= 4.0:
            state["t_cut"] = r.clock.now()
            cut(f.lk, r)
        elif "t_cut" in state and "t_back" not in state and r.clock.now() >= state["t_cut"] + 6.0:
            state["t_back"] = r.clock.now()
            restore(f.lk, r)

    f = fly(cfg, fast_mock(), faults=True, each=each, until_s=400.0)
    t_cut, t_back = state["t_cut"], state["t_back"]
    s = f.summary
    # the vehicle was moving at ~1 m/s when the link died
    assert f.speed_at(t_cut) > 0.8
    # motion commands stop within one cycle of the detection (telemetry timeout)
    assert last_moving(f) <= t_cut + timeout + 2 * CYCLE
    assert [t for t, m in f.setpoints(t_cut + timeout + 2 * CYCLE) if moving(m)] == []
    # recorded, with time and reason
    fs = s["failsafes"][0]
    assert fs["phase"] == "track" and fs["reason"].startswith("telemetry: stale")
    assert t_cut + timeout <= fs["time"] <= t_cut + 2 * timeout + 2 * CYCLE
    # and the heartbeat loss too (estimate discarded)
    assert any("autopilot heartbeat back; not resuming" in n for _t, n in f.runner.tally.notes)
    # the autopilot's own timeout (GUID_TIMEOUT, set to 0.5 s by us) stops the vehicle
    assert f.lk.autopilot.params.get("GUID_TIMEOUT") == pytest.approx(0.5)
    t_stop = next(t for t, st in f.truth if t > t_cut and math.hypot(*st.vel_ned[:2]) < 0.1)
    assert t_stop - t_cut < 0.5 + 2.0, t_stop - t_cut          # timeout + braking (~1.4 s)
    assert t_stop - t_cut == pytest.approx(1.84, abs=0.1)      # docs/results.md: below 0.1 m/s 1.84 s after
    print(f"\nfigure: link cut ({action}, {timeout} s): last moving setpoint {last_moving(f) - t_cut:.2f} s, "
          f"failsafe {fs['time'] + f.runner.t_start - t_cut:.2f} s, below 0.1 m/s {t_stop - t_cut:.2f} s after the cut")
    # the state is re-acquired once the link is back
    assert any(ok for t, ok in valid if t_back < t < t_back + 1.0)
    # never resumes the old trajectory
    assert "track" not in s["phases"][s["phases"].index("failsafe"):]
    if action == "land":
        lands = f.commands(176, after=t_back)
        assert lands and lands[0][1].param2 == 9                 # LAND, once the link is back
        assert s["landed"] and s["phases"][-2:] == ["failsafe", "done"]
    else:
        # holds: zero-velocity setpoints in GUIDED, then (phase timeout) lands
        holds = f.setpoints(t_back + 1.0, t_back + 10.0)
        assert len(holds) > 0.9 * 9.0 * RATE and not any(moving(m) for _t, m in holds)
        # ... and lands when the hold has lasted failsafe.phase_timeout_s (60 s)
        lands = f.commands(176, after=t_back)
        t_land = fs["time"] + f.runner.t_start + cfg.failsafe.phase_timeout_s
        assert lands and lands[0][1].param2 == 9 and abs(lands[0][0] - t_land) <= 2 * CYCLE
    assert not s["completed"]


# --- 3. duplicated and corrupted frames ----------------------------------------------

@pytest.mark.timeout(60)
def test_corrupted_frames_counted_duplicates_change_nothing():
    cfg = mission()
    clean = fly(cfg, fast_mock()).summary
    dup = fly(cfg, fast_mock(duplicate=0.3), faults=True)
    bad = fly(cfg, fast_mock(corrupt=0.1), faults=True)
    assert clean["completed"] and clean["link_bad_frames"] == 0
    d = dup.summary
    assert d["completed"] and d["landed"] and d["failsafes"] == [] and d["link_bad_frames"] == 0
    assert dup.lk.up.stats["dup"] > 100 and dup.lk.down.stats["dup"] > 300
    # duplicates change nothing: same tracking to a tenth of a millimetre
    assert abs(d["rms_error_m"] - clean["rms_error_m"]) < 1e-4
    assert d["phases"] == clean["phases"]
    b = bad.summary
    assert b["completed"] and b["landed"] and b["failsafes"] == []
    # every corrupted frame from the mock was dropped by the CRC and counted
    # (a flipped bit in a frame's header can also swallow the next frame: >=)
    corrupted = bad.lk.down.stats["corrupt"]
    assert corrupted > 100 and b["link_bad_frames"] >= corrupted * 0.9
    assert b["telemetry_rejected"] == 0           # nothing corrupted reached the estimator
    finite_setpoints(bad)


# --- 4. autopilot reboot -----------------------------------------------------------

@pytest.mark.timeout(60)
def test_reboot_mid_flight_detected_stops_and_reported():
    cfg = mission()
    f = fly_until_phase(cfg, fast_mock(), "track", (3.0, lambda lk, r: lk.autopilot.reboot(lk.t)))
    t0 = f.fired_at
    s = f.summary
    reasons = [x["reason"] for x in s["failsafes"]]
    assert any(r.startswith("autopilot rebooted") for r in reasons), reasons
    assert s["autopilot_reboots"] == 1
    assert last_moving(f) <= t0 + cfg.failsafe.telemetry_timeout_s + 2 * CYCLE
    assert not s["completed"] and s["phases"][-2:] == ["failsafe", "done"]
    # once the reboot is seen, nothing more is commanded to the fresh autopilot
    # (no arming, take-off or mode; LAND may have been asked during the silence)
    t_rb = next(x["time"] for x in s["failsafes"] if x["reason"].startswith("autopilot rebooted"))
    assert t_rb <= t0 + f.lk.autopilot.cfg.autopilot.reboot_gap_s + 1.5
    assert [m for t, m in f.commands(after=t_rb) if m.command in (400, 22, 176)] == []
    assert f.setpoints(after=t_rb) == []          # not even a zero-velocity setpoint
    # between the failsafe and the reboot being seen: zero velocity only (and some was sent)
    stopping = f.setpoints(after=t0 + 1)
    assert stopping and not any(moving(m) for _t, m in stopping)


# --- 5. pilot takes control ------------------------------------------------------------

PILOT = {"ardupilot": ("missions/short.toml", "LOITER", 5),
         "px4": ("missions/saddle_px4.toml", "POSCTL", 3 << 16)}


@pytest.mark.parametrize("profile", ["ardupilot", "px4"])
@pytest.mark.parametrize("when", ["track", "land"])
@pytest.mark.timeout(60)
def test_pilot_takes_control_no_setpoint_after_that_heartbeat_no_fight(when, profile):
    name, mode_name, custom_mode = PILOT[profile]
    cfg = mission(name, mission={"duration_s": 15.0, "settle_s": 5.0, "hold_s": 1.0})
    seen = {}

    def each(f):
        hb = f.runner.flight.vehicle.heartbeat
        if "t_hb" not in seen and hb is not None and hb.custom_mode == custom_mode \
                and when in f.runner.tally.phases:            # (PX4 boots in POSCTL)
            seen["t_hb"] = f.runner.clock.now()       # the cycle that read that heartbeat

    f = fly_until_phase(cfg, fast_mock(profile), when,
                        (3.0 if when == "track" else 0.5,
                         lambda lk, r: lk.autopilot.pilot_mode(mode_name, lk.t)),
                        each=each, until_s=200.0)
    t_hb = seen["t_hb"]
    # no setpoint from the cycle that saw the pilot's heartbeat on
    assert f.setpoints(after=t_hb - 1e-9) == []
    # no mode command after it: we do not switch back (nor to LAND), ever
    assert f.commands(176, after=t_hb - 1e-9) == []
    assert f.lk.autopilot.status().mode == mode_name
    s = f.summary
    assert any(x["reason"].startswith(f"mode changed to {custom_mode}") for x in s["failsafes"])
    assert not s["completed"]


# --- 6. position estimate fails ----------------------------------------------------------

@pytest.mark.parametrize("kind", ["stale", "nan"])
@pytest.mark.timeout(60)
def test_estimate_failure_never_sends_non_finite_or_stale_based_setpoints(kind):
    cfg = mission(trajectory=FAST, mission={"duration_s": 20.0, "settle_s": 5.0})
    f = fly_until_phase(cfg, fast_mock(), "track",
                        (4.0, lambda lk, r: lk.autopilot.fail_estimate(kind, lk.t)))
    t0 = f.fired_at
    finite_setpoints(f)
    timeout = cfg.failsafe.telemetry_timeout_s
    # NaN: held at once; stale: the frozen samples are used at most until they
    # are older than the telemetry timeout, then it holds
    limit = t0 + 2 * CYCLE if kind == "nan" else t0 + timeout + 2 * CYCLE
    assert last_moving(f) <= limit
    s = f.summary
    assert s["failsafes"], "the failing estimate caused no failsafe"
    fs = s["failsafes"][0]
    assert fs["phase"] == "track"
    assert ("non-finite" in fs["reason"]) if kind == "nan" else ("stale" in fs["reason"])
    # the hold's reason is logged in the setpoint stream (cycles.csv 'reason')
    assert s["landed"] and not s["completed"]


# --- 7. geofence ------------------------------------------------------------------------

@pytest.mark.parametrize("lookahead", [1.0, 0.0])
@pytest.mark.timeout(60)
def test_runtime_fence_stops_the_vehicle_at_the_fence(lookahead):
    """A trajectory that crosses the fence in flight (shifted to start where the
    end effector is, so only the runtime fence can see it): stopped at the fence."""
    fence_x = -1.0        # the circle (end effector from x = 2 to -2) crosses it at ~1 m/s
    cfg = mission(trajectory=FAST, mission={"duration_s": 20.0, "settle_s": 5.0, "shift_to_start": True},
                  geofence={"min_enu_m": (fence_x, -10.0, 0.0), "max_enu_m": (10.0, 10.0, 8.0),
                            "lookahead_s": lookahead})
    ee = []                                       # end effector from the companion's estimate

    def each(f):
        r = f.runner.flight
        est = r.estimator.estimate(f.runner.clock.now())
        if est.state is not None:
            ee.append(r.core.forward(r.q_of(est.state))[0])

    f = fly(cfg, fast_mock(), each=each)
    s = f.summary
    assert s["failsafes"], "the fence caused no failsafe"
    fs = s["failsafes"][0]
    assert fs["reason"].startswith("geofence: end effector") and fs["phase"] == "track", fs
    vehicle_x = min(st.pos_ned[1] for _t, st in f.truth)        # east = ENU x
    if lookahead > 0:
        # stopped at the fence: the end effector (the arm reaches ~0.5 m
        # ahead of the vehicle here) and the vehicle stay inside
        assert min(ee) >= fence_x and vehicle_x >= fence_x, (min(ee), vehicle_x)
    else:
        # without the lookahead the braking distance (~0.7 m at 1 m/s) is flown outside
        assert min(ee) < fence_x - 0.5, min(ee)
    assert s["landed"]


def test_end_effector_outside_the_fence_stops_too():
    # the end effector hangs ~0.3 m below the vehicle: a floor between them
    cfg = mission(geofence={"min_enu_m": (-10.0, -10.0, 2.85), "max_enu_m": (10.0, 10.0, 8.0)},
                  mission={"shift_to_start": True})
    f = fly(cfg, fast_mock())
    assert f.summary["failsafes"], "the fence caused no failsafe"
    fs = f.summary["failsafes"][0]
    assert fs["reason"].startswith("geofence: end effector"), fs


# --- 2. (lockstep twin of the socket test) loss + delay ------------------------------------

@pytest.mark.timeout(60)
def test_short_mission_completes_under_30pct_loss_and_100ms_delay_lockstep():
    """Deterministic twin of the saddle-over-UDP test (the short mission, 15 s).
    With a heartbeat-only liveness test this flight failsafes: three 1 Hz
    heartbeats in a row are lost at 30 % while telemetry still arrives."""
    cfg = mission()
    clean = fly(cfg, fast_mock()).summary
    f = fly(cfg, fast_mock(loss=0.3, delay_s=0.1, jitter_s=0.05), faults=True)
    s = f.summary
    assert s["completed"] and s["landed"] and s["failsafes"] == [], s["failsafes"]
    assert f.lk.down.stats["lost"] > 0.25 * f.lk.down.stats["in"]
    # the shipped law tracks 10x better when clean, so the faults weigh more in relative
    # terms: bounded below 1 cm (the paper's defaults gave 2.45 cm here; K 4 rang: 13.7 cm)
    assert s["rms_error_m"] < 0.01
    print(f"\nfigure: lockstep short, 30 % loss + 100 ms delay: rms {s['rms_error_m'] * 100:.2f} cm vs "
          f"clean {clean['rms_error_m'] * 100:.2f} cm ({s['rms_error_m'] / clean['rms_error_m']:.2f}x)")
    # deterministic (seeded faults, lockstep): the ratio to a few percent (measured 3.31x: 0.67 cm
    # against a clean 0.20 cm, which carries the estimate error calibrated to ArduCopter SITL)
    assert s["rms_error_m"] / clean["rms_error_m"] == pytest.approx(3.31, rel=0.05)
    finite_setpoints(f)
