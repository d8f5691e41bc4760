"""The PX4 profile: OFFBOARD entry and loss failsafe, frames, DO_SET_ACTUATOR, params."""

from __future__ import annotations

import math
import struct

import pytest
from pymavlink.dialects.v20 import ardupilotmega as M

from tests.support.mockhelpers import acks, fast_config, fly_to, setpoint, texts
from sitl_mock.autopilot.profiles import PX4, px4_custom_mode
from sitl_mock.config import with_changes

pytestmark = pytest.mark.timeout(60)
OFFBOARD = px4_custom_mode(6)


def test_custom_mode_encoding():
    assert PX4.modes["OFFBOARD"] == 6 << 16
    assert PX4.modes["AUTO.LOITER"] == (4 << 16) | (3 << 24)
    assert PX4.modes["AUTO.LAND"] == (4 << 16) | (6 << 24)
    assert PX4.modes["AUTO.RTL"] == (4 << 16) | (5 << 24)
    assert PX4.modes["AUTO.TAKEOFF"] == (4 << 16) | (2 << 24)
    assert PX4.modes["POSCTL"] == 3 << 16


def _px4_flying(make_gcs, **kw):
    # the truth flies the estimate's velocity error (noise.estimate): off here, the
    # tests compare the truth with the command
    gcs = make_gcs(with_changes(fast_config("px4", **kw), "noise", estimate="off"))
    fly_to(gcs, 4.0)
    return gcs, gcs.link.autopilot


def test_takeoff_then_loiter(make_gcs):
    gcs, ap = _px4_flying(make_gcs)
    assert ap.mode == "AUTO.LOITER"
    hb = gcs.wait("HEARTBEAT", 1.5)
    assert hb.autopilot == M.MAV_AUTOPILOT_PX4 and hb.custom_mode == PX4.modes["AUTO.LOITER"]


def test_offboard_entry_follows_px4s_offboard_check(make_gcs):
    """PX4's rule (commander's offboard check): the newest setpoint younger than COM_OF_LOSS_T
    (1 s here), no warm-up and no rate. PX4 answers each DO_SET_MODE with two identical acks."""
    gcs, ap = _px4_flying(make_gcs)
    gcs.command(M.MAV_CMD_DO_SET_MODE, 1, 6, 0)                 # no setpoint ever sent
    got = gcs.run(0.1)
    assert acks(got, M.MAV_CMD_DO_SET_MODE) == [M.MAV_RESULT_TEMPORARILY_REJECTED] * 2
    assert "Switching to Offboard is currently not available" in texts(got)
    assert ap.mode == "AUTO.LOITER"
    # MAVSDK's offboard example: one setpoint, then the request a millisecond later.
    gcs.send(setpoint(vel=(0.0, 1.0, 0.0)))
    gcs.run(0.001)
    gcs.command(M.MAV_CMD_DO_SET_MODE, 1, 6, 0)
    assert acks(gcs.run(0.02), M.MAV_CMD_DO_SET_MODE) == [M.MAV_RESULT_ACCEPTED] * 2
    assert ap.mode == "OFFBOARD"
    gcs.run(3.0, 0.1, each=lambda t: gcs.send(setpoint(vel=(0.0, 1.0, 0.0))))
    # PX4 SIH is 0.8 of a velocity step 3 s in (drag against a slow integrator); the truth
    # also carries the estimate's flown drift (0.08 m/s std): it follows, short of the command.
    assert 0.6 < ap.truth().vel_ned[1] < 0.95
    # Back to LOITER; a stream older than COM_OF_LOSS_T no longer counts.
    gcs.send(M.MAVLink_set_mode_message(1, 1, PX4.modes["AUTO.LOITER"]))
    assert acks(gcs.run(0.05)) == [M.MAV_RESULT_ACCEPTED]       # SET_MODE: one ack
    gcs.run(1.2)
    gcs.send(M.MAVLink_set_mode_message(1, 1, OFFBOARD))
    assert acks(gcs.run(0.05)) == [M.MAV_RESULT_TEMPORARILY_REJECTED]
    assert ap.mode == "AUTO.LOITER"


@pytest.mark.parametrize("action,mode", [(0, "AUTO.RTL"), (1, "AUTO.RTL"), (3, "AUTO.RTL"),
                                         (4, "AUTO.LAND"), (5, "AUTO.LOITER")])
def test_offboard_loss_runs_com_obl_rc_act(make_gcs, action, mode):
    """After COM_OF_LOSS_T PX4 runs COM_OBL_RC_ACT; with no RC, Position / Altitude fall back to
    NAV_RCL_ACT (Return); 4 lands, 5 holds; "Failsafe activated" comes first."""
    gcs, ap = _px4_flying(make_gcs, offboard_loss_action=action)
    gcs.run(1.5, 0.05, each=lambda t: gcs.send(setpoint(vel=(1.0, 0.0, 0.0))))
    gcs.command(M.MAV_CMD_DO_SET_MODE, 1, 6, 0)
    gcs.run(1.0, 0.05, each=lambda t: gcs.send(setpoint(vel=(1.0, 0.0, 0.0))))
    assert ap.mode == "OFFBOARD"
    got = gcs.run(0.9)
    assert ap.mode == "OFFBOARD"            # COM_OF_LOSS_T = 1 s not yet
    got += gcs.run(0.3)
    assert ap.mode == mode
    assert "Failsafe activated" in texts(got)
    z0 = ap.truth().pos_ned[2]
    gcs.run(3.0)
    if mode == "AUTO.LAND":
        assert ap.truth().pos_ned[2] > z0 + 0.5          # descending at once
    elif mode == "AUTO.LOITER":
        assert math.hypot(*ap.truth().vel_ned[:2]) < 0.1


def test_com_obl_rc_act_is_an_int32_sent_bytewise(make_gcs):
    gcs, ap = _px4_flying(make_gcs)
    as_float = lambda i: struct.unpack("<f", struct.pack("<i", i))[0]
    gcs.send(M.MAVLink_param_set_message(1, 1, b"COM_OBL_RC_ACT", as_float(4), M.MAV_PARAM_TYPE_INT32))
    pv = gcs.wait("PARAM_VALUE", 0.5)
    assert pv.param_type == M.MAV_PARAM_TYPE_INT32
    assert struct.unpack("<i", struct.pack("<f", pv.param_value))[0] == 4
    assert ap.cfg.autopilot.offboard_loss_action == 4


def test_px4_frames_and_per_axis_mask(make_gcs):
    gcs, ap = _px4_flying(make_gcs, offboard_loss_action=5)     # Hold after the loss
    stream = lambda sp: gcs.run(1.2, 0.05, each=lambda t: gcs.send(sp))
    stream(setpoint())
    gcs.command(M.MAV_CMD_DO_SET_MODE, 1, 6, 0)
    # LOCAL_OFFSET_NED is not a PX4 frame: dropped -> after COM_OF_LOSS_T it fails safe.
    gcs.run(2.0, 0.05, each=lambda t: gcs.send(setpoint(vel=(1.0, 0.0, 0.0), frame=M.MAV_FRAME_LOCAL_OFFSET_NED)))
    assert ap.mode == "AUTO.LOITER" and abs(ap.truth().vel_ned[0]) < 0.3
    # Per-axis: vx, vy velocity + z position (mask 0x0DE3 ignores x, y pos and vz, acc, yaw)
    stream(setpoint(vel=(0.0, 1.0, 0.0), pos=(0.0, 0.0, -6.0), mask=0x0DE3))
    gcs.command(M.MAV_CMD_DO_SET_MODE, 1, 6, 0)
    gcs.run(6.0, 0.05, each=lambda t: gcs.send(setpoint(vel=(0.0, 1.0, 0.0), pos=(0.0, 0.0, -6.0), mask=0x0DE3)))
    tr = ap.truth()
    assert ap.mode == "OFFBOARD"
    # PX4 SIH: 0.85-0.9 of the velocity 6 s in (see test_px4_calibration); z holds its position.
    assert 0.7 < tr.vel_ned[1] < 1.0 and tr.pos_ned[2] == pytest.approx(-6.0, abs=0.3)


def test_do_set_actuator_and_no_do_set_servo(make_gcs):
    gcs = make_gcs(fast_config("px4"))
    gcs.set_interval(M.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW, 50)
    gcs.command(M.MAV_CMD_DO_SET_SERVO, 9, 1500)
    assert acks(gcs.run(0.1), M.MAV_CMD_DO_SET_SERVO) == [M.MAV_RESULT_UNSUPPORTED]
    nan = float("nan")
    gcs.command(M.MAV_CMD_DO_SET_ACTUATOR, 0.5, nan, -1.0, nan, nan, nan, 0)
    got = gcs.run(1.0)
    assert acks(got, M.MAV_CMD_DO_SET_ACTUATOR) == [M.MAV_RESULT_ACCEPTED]
    sor = [m for m in got if m.get_type() == "SERVO_OUTPUT_RAW"][-1]
    assert {getattr(sor, f"servo{n}_raw") for n in range(1, 17)} == {900}       # disarmed: PWM_MAIN_DIS
    gcs.run(1.5)
    gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    got = gcs.run(1.0)
    assert acks(got, M.MAV_CMD_COMPONENT_ARM_DISARM) == [M.MAV_RESULT_ACCEPTED]
    sor = [m for m in got if m.get_type() == "SERVO_OUTPUT_RAW"][-1]
    assert (sor.servo9_raw, sor.servo10_raw, sor.servo11_raw) == (1750, 0, 1000)   # armed: the commands
    # As PX4: acked whatever it does. Beyond [-1, 1] is clamped; set index 1 moves nothing.
    gcs.command(M.MAV_CMD_DO_SET_ACTUATOR, 2.0, nan, nan, nan, nan, nan, 0)
    got = gcs.run(1.0)
    assert acks(got, M.MAV_CMD_DO_SET_ACTUATOR) == [M.MAV_RESULT_ACCEPTED]
    assert [m for m in got if m.get_type() == "SERVO_OUTPUT_RAW"][-1].servo9_raw == 2000
    gcs.command(M.MAV_CMD_DO_SET_ACTUATOR, 0.0, 0.0, 0.0, nan, nan, nan, 1)
    got = gcs.run(1.0)
    assert acks(got, M.MAV_CMD_DO_SET_ACTUATOR) == [M.MAV_RESULT_ACCEPTED]
    sor = [m for m in got if m.get_type() == "SERVO_OUTPUT_RAW"][-1]
    assert (sor.servo9_raw, sor.servo10_raw, sor.servo11_raw) == (2000, 0, 1000)     # unchanged


def test_px4_params(make_gcs):
    gcs = make_gcs(fast_config("px4"))
    gcs.send(M.MAVLink_param_request_list_message(1, 1))
    names = {m.param_id for m in gcs.run(0.1) if m.get_type() == "PARAM_VALUE"}
    assert "COM_OF_LOSS_T" in names and "GUID_TIMEOUT" not in names
    assert "PWM_AUX_FUNC1" in names and "SERVO9_FUNCTION" not in names


def test_px4_arming_refused_before_ready(make_gcs):
    gcs = make_gcs(fast_config("px4", prearm_delay_s=3.0))
    gcs.run(0.5)
    gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    got = gcs.run(0.1)
    assert acks(got, M.MAV_CMD_COMPONENT_ARM_DISARM) == [M.MAV_RESULT_TEMPORARILY_REJECTED]
    assert texts(got)


def test_px4_offboard_takes_off_from_the_ground_on_setpoints(make_gcs):
    gcs = make_gcs(fast_config("px4"))
    ap = gcs.link.autopilot
    gcs.run(2.2)
    up = setpoint(vel=(0.0, 0.0, -1.0))
    gcs.run(1.2, 0.05, each=lambda t: gcs.send(up))
    gcs.command(M.MAV_CMD_DO_SET_MODE, 1, 6, 0)
    gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    got = gcs.run(0.1, 0.05, each=lambda t: gcs.send(up))
    assert acks(got, M.MAV_CMD_DO_SET_MODE) == [M.MAV_RESULT_ACCEPTED] * 2       # PX4 acks it twice
    assert acks(got, M.MAV_CMD_COMPONENT_ARM_DISARM) == [M.MAV_RESULT_ACCEPTED]
    gcs.run(4.0, 0.05, each=lambda t: gcs.send(up))
    assert ap.mode == "OFFBOARD" and -ap.truth().pos_ned[2] > 2.0
