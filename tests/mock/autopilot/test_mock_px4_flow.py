"""The mock's PX4 profile as PX4 SITL (SIH) behaved: take-off, home, estimate error, landing.

Each test pins one fact recorded from PX4: NAV_TAKEOFF's param7 is AMSL and
every one restarts the take-off; one below the vehicle is accepted with
"Already higher than takeoff altitude" and no climb; home is re-set at
arming; after a landing the heartbeat shows the mode from before it,
disarmed; the estimate's errors are as declared while ArduPilot's stays the truth.
"""

from __future__ import annotations

import math
import statistics

import pytest
from pymavlink.dialects.v20 import ardupilotmega as M

from sitl_mock.config import NoiseParams, with_changes
from sitl_mock.dynamics import Sensors, VehicleTruth
from tests.support.mockhelpers import acks, fast_config, fly_to, setpoint, texts

pytestmark = pytest.mark.timeout(60)
NAN = math.nan


def _flying(lockstep_gcs, alt=4.0):
    gcs = lockstep_gcs(fast_config("px4"))
    fly_to(gcs, alt)
    return gcs, gcs.link.autopilot


def test_takeoff_below_the_vehicle_is_accepted_without_climbing(lockstep_gcs):
    gcs, ap = _flying(lockstep_gcs)
    alt0 = -ap.truth().pos_ned[2]
    gcs.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, NAN, NAN, NAN, 4.0)      # AMSL 4 m: far below
    got = gcs.run(2.0)
    assert acks(got, M.MAV_CMD_NAV_TAKEOFF) == [M.MAV_RESULT_ACCEPTED]
    assert "Already higher than takeoff altitude" in texts(got)
    assert ap.mode == "AUTO.LOITER" and abs(-ap.truth().pos_ned[2] - alt0) < 0.1


def test_every_takeoff_command_restarts_the_takeoff(lockstep_gcs):
    gcs, ap = _flying(lockstep_gcs, 3.0)
    home = ap.cfg.autopilot.home[2]
    gcs.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, NAN, NAN, NAN, home + 5.0)
    got = gcs.run(0.5)
    assert acks(got, M.MAV_CMD_NAV_TAKEOFF) == [M.MAV_RESULT_ACCEPTED]
    assert ap.mode == "AUTO.TAKEOFF"
    gcs.run(10.0)
    assert ap.mode == "AUTO.LOITER" and abs(-ap.truth().pos_ned[2] - 5.0) < 0.2


def test_takeoff_default_altitude_with_nan(lockstep_gcs):
    gcs = lockstep_gcs(fast_config("px4"))
    gcs.run(2.2)
    gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    gcs.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, NAN, NAN, NAN, NAN)
    got = gcs.run(12.0)
    assert "Using default takeoff altitude: 2.5 m" in texts(got)
    assert abs(-gcs.link.autopilot.truth().pos_ned[2] - 2.5) < 0.2


def test_home_is_reset_at_arming(lockstep_gcs):
    gcs = lockstep_gcs(fast_config("px4"))
    gcs.run(2.2)
    ap = gcs.link.autopilot
    ap.state.home_ned = (5.0, 5.0, 1.0)          # a home set elsewhere (before a move)
    gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    gcs.run(0.1)
    assert ap.state.home_ned == ap.truth().pos_ned
    hp = gcs.wait("HOME_POSITION", 3.0)
    lp = gcs.wait("LOCAL_POSITION_NED", 1.0)
    # in the estimate's frame, as PX4 sets it: its local z where it armed (the frame's height
    # offset included), and the altitude that z is in the frame whose origin is the configured home
    assert hp.z == pytest.approx(lp.z, abs=0.05)
    assert hp.altitude == pytest.approx((ap.cfg.autopilot.home[2] - hp.z) * 1000, abs=20)


def test_after_landing_px4_reports_the_mode_before_it_disarmed(lockstep_gcs):
    gcs, ap = _flying(lockstep_gcs, 2.0)
    for _ in range(60):
        gcs.send(setpoint())
        gcs.run(0.02)
    gcs.send(M.MAVLink_set_mode_message(1, 1, ap.profile.modes["OFFBOARD"]))
    for _ in range(25):
        gcs.send(setpoint())
        gcs.run(0.02)
    assert ap.mode == "OFFBOARD"
    gcs.command(M.MAV_CMD_DO_SET_MODE, 1, 4, 6)                           # AUTO.LAND
    gcs.run(25.0)
    assert not ap.armed
    hb = gcs.wait("HEARTBEAT", 1.5)
    assert hb.custom_mode == ap.profile.modes["OFFBOARD"] and not hb.base_mode & 128


def _rest(t):
    return VehicleTruth(t, (0.0, 0.0, -5.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0, 0.0, 0.0,
                        (0.0, 0.0, 0.0), 0.5, False)


def test_px4_estimate_errors_as_declared():
    """The fast velocity error alone outside OFFBOARD; the flown drift added while the loop
    flies on it (the closed loop at rest against SIH's hover: tests/mock/test_px4_calibration.py)."""
    p = NoiseParams()
    s = Sensors(p, estimate_error=True)
    got = [s.measure(_rest(0.02 * k)) for k in range(60000)]      # 20 min: >100 correlation times
    for i, want in enumerate(p.px4_vel_std_ned):
        assert statistics.pstdev(m.vel_ned[i] for m in got) == pytest.approx(want, rel=0.1)
    pos_std = statistics.pstdev(m.pos_ned[0] for m in got)
    assert 0.05 < pos_std < 0.11                        # SIH: estimate - truth 0.06-0.10 m std
    flown = Sensors(p, estimate_error=True)
    got = []
    for k in range(60000):
        flown.fly(0.02 * k)
        got.append(flown.measure(_rest(0.02 * k)))
    want = math.hypot(p.px4_vel_std_ned[0], p.px4_drift_std)
    assert statistics.pstdev(m.vel_ned[0] for m in got) == pytest.approx(want, rel=0.15)


def test_ardupilot_estimate_is_the_truth_plus_its_ekf_velocity_error():
    """ArduPilot: the position is the truth's; the velocity carries the EKF's slow error
    (Gauss-Markov per axis, the declared std and correlation time), which its velocity loop
    regulates (Estimator.flown); estimate = "off" reports the truth itself."""
    p = NoiseParams()
    s = Sensors(p, estimate_error=False)
    got = [s.measure(_rest(0.2 * k)) for k in range(30000)]       # 100 min: >500 correlation times
    assert all(m.pos_ned == _rest(0.0).pos_ned for m in got)
    for i, (want, tau) in enumerate(zip(p.ap_vel_err_std_ned, p.ap_vel_err_tau_s)):
        v = [m.vel_ned[i] for m in got]
        assert statistics.pstdev(v) == pytest.approx(want, rel=0.15)
        lag = max(1, round(tau / 0.2))
        mean = statistics.fmean(v)
        ac = sum((a - mean) * (b - mean) for a, b in zip(v, v[lag:])) / ((len(v) - lag) * statistics.pvariance(v))
        assert ac == pytest.approx(math.exp(-lag * 0.2 / tau), abs=0.1)              # 1/e at tau
    tr = _rest(1.0)
    off = Sensors(NoiseParams(estimate="off"), estimate_error=True)
    assert off.measure(tr) is tr
    assert Sensors(NoiseParams(estimate="off"), estimate_error=False).measure(tr) is tr


def _local_z_before_arming(lockstep_gcs, profile: str, seed: int) -> tuple[float, float]:
    """(LOCAL_POSITION_NED z, the truth's z) on the ground, before arming, with noise seed ``seed``."""
    gcs = lockstep_gcs(with_changes(fast_config(profile), "noise", seed=seed))
    gcs.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 50000)
    gcs.run(2.2)
    lp = gcs.wait("LOCAL_POSITION_NED", 1.0)
    return lp.z, gcs.link.autopilot.truth().pos_ned[2]


def test_px4_local_z_before_arming_carries_its_frames_height_offset(lockstep_gcs):
    """PX4 SIH on the ground before arming reads a local z of -0.6 to +0.56 m (a new offset on
    every boot), where the truth is 0: the mock's px4 profile draws one per boot (seeded), std
    0.3 m; ArduPilot's estimate stays the truth's (within its declared noise: none here)."""
    zs = [_local_z_before_arming(lockstep_gcs, "px4", seed)[0] for seed in range(1, 41)]
    std = statistics.pstdev(zs)
    print(f"\nfigure: mock px4 local z before arming over 40 boots: {min(zs):+.2f} to {max(zs):+.2f} m, "
          f"std {std:.2f} m")
    assert 0.2 < std < 0.45 and min(zs) < -0.3 and max(zs) > 0.3 and max(map(abs, zs)) < 1.5
    assert len({round(z, 3) for z in zs}) > 35
    assert _local_z_before_arming(lockstep_gcs, "px4", 5) == _local_z_before_arming(lockstep_gcs, "px4", 5)
    z, truth = _local_z_before_arming(lockstep_gcs, "ardupilot", 5)
    assert z == pytest.approx(truth, abs=1e-3)


def test_px4_takeoff_ends_short_and_its_loiter_climbs_on(lockstep_gcs):
    """PX4 ends a take-off NAV_MC_ALT_RAD (0.8 m) short of its altitude: AUTO.LOITER comes at
    2.2-2.6 m of a 3 m take-off (SIH: the companion saw 2.3-2.6 m), and the loiter holds the
    take-off's own setpoint, so the vehicle climbs on to 3 m (navigator's takeoff.cpp)."""
    gcs = lockstep_gcs(fast_config("px4"))
    ap = gcs.link.autopilot
    gcs.run(2.2)
    gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    gcs.run(0.2)
    hp = gcs.wait("HOME_POSITION", 3.0)
    gcs.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, NAN, NAN, NAN, hp.altitude / 1000.0 + 3.0)
    at_loiter = None
    for _ in range(1000):
        gcs.run(0.02)
        if ap.mode == "AUTO.LOITER":
            at_loiter = ap.state.home_ned[2] - ap.truth().pos_ned[2]
            break
    assert at_loiter is not None, ap.mode
    gcs.run(8.0)
    final = ap.state.home_ned[2] - ap.truth().pos_ned[2]
    print(f"\nfigure: mock px4 3 m take-off: AUTO.LOITER at {at_loiter:.2f} m, {final:.2f} m 8 s later")
    assert 2.2 <= at_loiter <= 2.6
    assert ap.mode == "AUTO.LOITER" and final == pytest.approx(3.0, abs=0.1)
