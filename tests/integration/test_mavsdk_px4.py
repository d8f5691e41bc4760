"""A third-party client flies the mock's PX4 profile: MAVSDK (the ``mavsdk`` wheel).

MAVSDK 4.x runs MAVSDK's C++ core inside this process (no ``mavsdk_server``
to spawn); ``Mavsdk.destroy()`` ends its threads, which the test checks on
``/proc/self/task``. The mock serves ``udpin:127.0.0.1:0``; MAVSDK sends to it
(``udpout://``), so the mock answers MAVSDK's address. MAVSDK's timeouts are
wall-clock and it streams offboard setpoints at 20 Hz of wall time, so the
mock runs at a modest speed-up (2x: COM_OF_LOSS_T's 1 s is 0.5 s of wall
time). The script: connect, health not ready and arming refused while the
mock's checks fail, health ready, arm, MIS_TAKEOFF_ALT, take-off, offboard
velocity in NED and in body axes (forward, right, down, yaw rate), set actuator,
land (landed, disarmed).

It is written as MAVSDK's own offboard example is: one setpoint, then
``Offboard.start()`` at once, as real PX4 accepts (its offboard check asks only
that the newest setpoint be younger than COM_OF_LOSS_T). Everything is judged
through MAVLink: what MAVSDK reports, and SERVO_OUTPUT_RAW read by a second
pymavlink client. The mock's clock (``srv.now()``) only paces the waits, as a
ground station would pace them on SYSTEM_TIME.
"""

from __future__ import annotations

import math
import os
import time

import pytest

from pymavlink import mavutil

from sitl_mock import MockServer
from tests.support.mockhelpers import fast_config

try:            # the test extra installs it (pyproject.toml)
    from mavsdk import ComponentType, Configuration, ConnectionResult, Mavsdk
    from mavsdk.plugins.action.action import Action, ActionError, ActionResult
    from mavsdk.plugins.offboard.offboard import Offboard, VelocityBodyYawspeed, VelocityNedYaw
    from mavsdk.plugins.param.param import Param, ParamError, ParamResult
    from mavsdk.plugins.telemetry.telemetry import FlightMode, LandedState, Telemetry
except ImportError as err:      # missing (or the gRPC API of mavsdk < 4): a failure under CI
    if os.environ.get("CI") == "true":
        raise
    pytest.skip(f"mavsdk >= 4.1 is not installed ({err}): pip install '.[test]'", allow_module_level=True)

pytestmark = pytest.mark.timeout(120)
SPEEDUP = 2.0
PREARM_S = 6.0          # simulated s from boot to the pre-arm checks passing


def _threads() -> int:
    return len(os.listdir("/proc/self/task"))


def _until(pred, wall_s: float, what: str):
    end = time.monotonic() + wall_s
    while time.monotonic() < end:
        got = pred()
        if got:
            return got
        time.sleep(0.05)
    raise AssertionError(f"timed out after {wall_s} s waiting for {what}")


@pytest.fixture
def px4():
    """The mock's PX4 profile on 127.0.0.1 (free port), its checks failing for PREARM_S."""
    cfg = fast_config("px4", origin_delay_s=1.0, prearm_delay_s=PREARM_S)
    srv = MockServer(["udpin:127.0.0.1:0"], cfg, speedup=SPEEDUP).start()
    try:
        yield srv
    finally:
        srv.stop()
    assert srv.error is None, srv.error


@pytest.fixture
def client():
    """connect(port) -> MAVSDK System; every Mavsdk made is destroyed, and its threads end."""
    base = _threads()
    made = []

    def connect(port: int):
        sdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
        made.append(sdk)
        assert sdk.add_any_connection(f"udpout://127.0.0.1:{port}") == ConnectionResult.SUCCESS
        system = sdk.first_autopilot(10.0)
        assert system is not None, "MAVSDK found no autopilot"
        return system

    try:
        yield connect
    finally:
        for sdk in made:
            sdk.destroy()
    _until(lambda: _threads() <= base, 5.0, "MAVSDK's threads to end")


def _moved(tel, srv, seconds_sim: float):
    """MAVSDK's position_velocity_ned (the estimate PX4 streams) before and after."""
    a = tel.position_velocity_ned().position
    t0 = srv.now()
    _until(lambda: srv.now() >= t0 + seconds_sim, seconds_sim / SPEEDUP + 10.0, "simulated time")
    b = tel.position_velocity_ned().position
    moved = b.north_m - a.north_m, b.east_m - a.east_m, b.down_m - a.down_m
    print(f"figure: moved in {seconds_sim:g} s (n, e, d) m: " + " ".join(f"{x:+.2f}" for x in moved))
    return moved


def _servo_out(port: int, index: int, want_us: int, wall_s: float) -> list[int]:
    """SERVO_OUTPUT_RAW as any ground station reads it: a second client on the mock's port,
    until output ``index`` (1-based) reads ``want_us`` within 2 us; returns the outputs."""
    gcs = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=254, source_component=190)
    try:
        end = time.monotonic() + wall_s
        seen: list[int] = []
        while time.monotonic() < end:
            gcs.mav.heartbeat_send(6, 8, 0, 0, 0)       # GCS, invalid autopilot: so the mock answers us
            m = gcs.recv_match(type="SERVO_OUTPUT_RAW", blocking=True, timeout=0.5)
            if m is None:
                continue
            seen = [getattr(m, f"servo{i}_raw") for i in range(1, 17)]
            if abs(seen[index - 1] - want_us) <= 2:
                return seen
        raise AssertionError(f"output {index} never read {want_us} us within {wall_s} s (last {seen})")
    finally:
        gcs.close()


def test_mavsdk_flies_the_px4_profile(px4, client):
    srv = px4
    system = client(srv.port)
    tel, act, par, off = Telemetry(system), Action(system), Param(system), Offboard(system)

    # Before the mock would arm: health says not ready, and arming is refused.
    tried = False
    while srv.now() < PREARM_S - 1.0:
        h = tel.health()
        assert not (h.is_armable or h.is_global_position_ok or tel.health_all_ok()), (srv.now(), h)
        if not tried and srv.now() > 1.5:                # home is set (origin at 1 s), checks not passed
            with pytest.raises(ActionError) as err:
                act.arm()
            assert err.value.result == ActionResult.COMMAND_DENIED
            assert not tel.armed()
            tried = True
        time.sleep(0.05)
    assert tried
    _until(lambda: tel.health().is_armable and tel.health_all_ok(), 10.0, "health ready")
    assert tel.health().is_home_position_ok

    # Parameters, as PX4 answers them: REAL32, INT32 bytewise, unknown names.
    par.set_param_float("MIS_TAKEOFF_ALT", 3.5)
    assert par.get_param_float("MIS_TAKEOFF_ALT") == 3.5
    act.set_takeoff_altitude(3.0)
    assert act.get_takeoff_altitude() == 3.0
    par.set_param_int("COM_OBL_RC_ACT", 4)
    assert par.get_param_int("COM_OBL_RC_ACT") == 4
    # MAVSDK's 20 Hz stream is wall time: on a loaded machine a 0.5 s gap (1 s simulated,
    # the default COM_OF_LOSS_T) would land the vehicle, so allow 3 s simulated.
    par.set_param_float("COM_OF_LOSS_T", 3.0)
    assert par.get_param_float("COM_OF_LOSS_T") == 3.0
    with pytest.raises(ParamError) as perr:
        par.get_param_float("NO_SUCH_PARAM")
    assert perr.value.result == ParamResult.DOES_NOT_EXIST

    act.arm()                                         # raises ActionError unless ACCEPTED
    _until(tel.armed, 5.0, "HEARTBEAT to report armed")          # the 1 Hz heartbeat
    act.takeoff()
    _until(lambda: tel.flight_mode() == FlightMode.HOLD and srv.now() > 0, 20.0,
           "the take-off to end in HOLD (AUTO.LOITER)")
    assert -tel.position_velocity_ned().position.down_m == pytest.approx(3.0, abs=0.8)   # PX4's estimate

    # OFFBOARD as MAVSDK's example enters it: one setpoint, then start() at once.
    off.set_velocity_ned(VelocityNedYaw(1.0, 0.0, 0.0, 90.0))
    off.start()                                       # raises OffboardError unless ACCEPTED
    assert off.is_active()
    _until(lambda: tel.flight_mode() == FlightMode.OFFBOARD, 5.0, "HEARTBEAT to report OFFBOARD")
    # 1 m/s for 4 s is 4 m less the ramp (about 2.5-3 m); a frame or sign error moves
    # another way: the commanded axis must carry > 1.5 m and dominate the others.
    dn, de, dd = _moved(tel, srv, 4.0)
    assert dn > 1.5 and dn > 2 * abs(de) and abs(dd) < 0.6, (dn, de, dd)  # nose east
    assert tel.attitude_euler().yaw_deg == pytest.approx(90.0, abs=10.0)
    off.set_velocity_body(VelocityBodyYawspeed(1.0, 0.0, 0.0, 0.0))             # forward = east now
    dn, de, dd = _moved(tel, srv, 4.0)
    assert de > 1.5 and de > 2 * abs(dn) and abs(dd) < 0.6, (dn, de, dd)
    off.set_velocity_body(VelocityBodyYawspeed(0.0, 1.0, 0.0, 0.0))             # right = south
    dn, de, dd = _moved(tel, srv, 4.0)
    assert dn < -1.5 and -dn > 2 * abs(de) and abs(dd) < 0.6, (dn, de, dd)
    off.set_velocity_body(VelocityBodyYawspeed(0.0, 0.0, 0.5, 0.0))             # down
    dn, de, dd = _moved(tel, srv, 4.0)
    assert dd > 1.0 and math.hypot(dn, de) < 1.2, (dn, de, dd)   # the last segment's stop
    y0 = tel.attitude_euler().yaw_deg
    off.set_velocity_body(VelocityBodyYawspeed(0.0, 0.0, 0.0, 30.0))            # yaw rate, deg/s
    _moved(tel, srv, 2.0)
    turned = (tel.attitude_euler().yaw_deg - y0 + 180.0) % 360.0 - 180.0
    assert 30.0 < turned < 70.0, turned                                         # 60 deg less the lag

    # DO_SET_ACTUATOR: actuator 1 is actuator set 1 = PWM_AUX_FUNC1 = 301, output 9.
    act.set_actuator(1, 0.5)
    out = _servo_out(srv.port, 9, 1750, 10.0)
    assert all(abs(out[i] - 1750) > 2 for i in (9, 10)), out        # outputs 10 and 11 untouched

    act.land()
    _until(lambda: tel.flight_mode() == FlightMode.LAND, 5.0, "LAND")
    _until(lambda: not tel.armed(), 30.0, "landed and disarmed")
    _until(lambda: tel.landed_state() == LandedState.ON_GROUND, 5.0, "landed_state ON_GROUND")
    assert abs(tel.position().relative_altitude_m) < 0.5                        # PX4's estimate
