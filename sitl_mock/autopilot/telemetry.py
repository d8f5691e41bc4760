"""The telemetry messages, built from the autopilot's state (pure: state and time in).

Each builder ``f(ap, t)`` reads only the autopilot's public view
(:class:`~sitl_mock.autopilot.interface.AutopilotView`) and returns a
pymavlink message object, or None when the real autopilot would not send
it (LOCAL_POSITION_NED and GLOBAL_POSITION_INT before the estimator has an
origin, POSITION_TARGET_LOCAL_NED outside GUIDED on ArduPilot, HOME_POSITION
before home is set, EKF_STATUS_REPORT on PX4). The true-state messages are
in :mod:`.truth`.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from pymavlink.dialects.v20 import ardupilotmega as mavlink

import sitl_mock.autopilot.profiles as P
from sitl_mock.autopilot.truth import TRUE_STATE_BUILDERS
from sitl_mock.dynamics.frames import ned_to_geodetic as ned_to_global

if TYPE_CHECKING:
    from sitl_mock.autopilot.interface import AutopilotView as Autopilot

__all__ = ["BUILDERS", "base_mode", "landed_state", "autopilot_version"]

M = mavlink


def base_mode(ap: "Autopilot") -> int:
    b = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | M.MAV_MODE_FLAG_STABILIZE_ENABLED
    beh = ap.profile.behaviour.get(ap.state.mode)
    if ap.profile.is_ardupilot:
        b |= M.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
    if beh in (P.GUIDED, P.HOLD, P.LAND, P.RTL, P.TAKEOFF):
        b |= M.MAV_MODE_FLAG_GUIDED_ENABLED
    if ap.state.armed:
        b |= M.MAV_MODE_FLAG_SAFETY_ARMED
    return b


def landed_state(ap: "Autopilot") -> int:
    st = ap.state
    if not st.armed:
        return M.MAV_LANDED_STATE_ON_GROUND
    if st.phase in ("takeoff", "takeoff_spool"):
        return M.MAV_LANDED_STATE_TAKEOFF
    if ap.truth().landed:
        return M.MAV_LANDED_STATE_ON_GROUND
    beh = ap.profile.behaviour.get(st.mode)
    if beh == P.LAND or st.phase == "land":
        return M.MAV_LANDED_STATE_LANDING
    return M.MAV_LANDED_STATE_IN_AIR


def heartbeat(ap: "Autopilot", t: float):
    status = M.MAV_STATE_ACTIVE if ap.state.armed else M.MAV_STATE_STANDBY
    return M.MAVLink_heartbeat_message(M.MAV_TYPE_QUADROTOR, ap.profile.autopilot,
                                       base_mode(ap), ap.profile.modes[ap.state.mode], status, 3)


S = M
# PX4's SYS_STATUS (a real PX4 SIH once ready): sensors and position control present,
# RC enabled but absent; GPS and position control healthy once the estimator fuses GPS.
_PX4_PRESENT = (S.MAV_SYS_STATUS_SENSOR_3D_GYRO | S.MAV_SYS_STATUS_SENSOR_3D_ACCEL
                | S.MAV_SYS_STATUS_SENSOR_3D_MAG | S.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
                | S.MAV_SYS_STATUS_SENSOR_GPS | S.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
                | S.MAV_SYS_STATUS_SENSOR_BATTERY)
_PX4_HEALTHY = (S.MAV_SYS_STATUS_SENSOR_3D_GYRO | S.MAV_SYS_STATUS_SENSOR_3D_ACCEL
                | S.MAV_SYS_STATUS_SENSOR_3D_MAG | S.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
                | S.MAV_SYS_STATUS_SENSOR_DIFFERENTIAL_PRESSURE | S.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
                | S.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS | S.MAV_SYS_STATUS_AHRS | S.MAV_SYS_STATUS_SENSOR_BATTERY)
_PX4_FUSED = S.MAV_SYS_STATUS_SENSOR_GPS | S.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL


def _px4_sys_status(ap: "Autopilot"):
    """PX4's bits, read by clients as health (MAVSDK: GPS present and healthy is
    "global position ok", the PREARM_CHECK health bit is "armable"). GPS and XY
    position control turn healthy when the pre-arm checks pass (the estimator
    fuses GPS), PREARM_CHECK is set exactly when an arming would be accepted
    (or is armed), so health never says ready while arming is refused. A real
    PX4 flags GPS *present* only once fused, which makes MAVSDK fall back to
    GPS_RAW_INT's fix before; the mock flags it present from boot."""
    st = ap.state
    logging = S.MAV_SYS_STATUS_LOGGING if st.armed else 0
    present = _PX4_PRESENT | logging
    health = _PX4_HEALTHY | logging
    if st.prearm_ok and st.origin and ap.estimator.fault is None:
        health |= _PX4_FUSED
    if st.armed or ap.modes.arm_refusal() is None:
        health |= S.MAV_SYS_STATUS_PREARM_CHECK
    return M.MAVLink_sys_status_message(present, present | S.MAV_SYS_STATUS_SENSOR_RC_RECEIVER, health,
                                        150, 12600, 1200, 100, 0, 0, 0, 0, 0, 0)


def sys_status(ap: "Autopilot", t: float):
    if not ap.profile.is_ardupilot:
        return _px4_sys_status(ap)
    sensors = (S.MAV_SYS_STATUS_SENSOR_3D_GYRO | S.MAV_SYS_STATUS_SENSOR_3D_ACCEL
               | S.MAV_SYS_STATUS_SENSOR_3D_MAG | S.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
               | S.MAV_SYS_STATUS_SENSOR_GPS | S.MAV_SYS_STATUS_AHRS
               | S.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS | S.MAV_SYS_STATUS_SENSOR_BATTERY
               | S.MAV_SYS_STATUS_PREARM_CHECK)
    health = sensors
    if not ap.state.origin or ap.estimator.fault is not None:
        health &= ~(S.MAV_SYS_STATUS_SENSOR_GPS | S.MAV_SYS_STATUS_AHRS)
    if not ap.state.prearm_ok:
        health &= ~S.MAV_SYS_STATUS_PREARM_CHECK
    return M.MAVLink_sys_status_message(sensors, sensors, health, 150, 12600, 1200, 100,
                                        0, 0, 0, 0, 0, 0)


def system_time(ap: "Autopilot", t: float):
    return M.MAVLink_system_time_message(int((ap.unix_epoch_s + t) * 1e6), ap.state.time_boot_ms(t))


def attitude(ap: "Autopilot", t: float):
    tr = ap.estimator.measured(ap.truth())
    r = tr.rates_frd
    return M.MAVLink_attitude_message(ap.state.time_boot_ms(t), tr.roll, tr.pitch, tr.yaw, r[0], r[1], r[2])


def local_position(ap: "Autopilot", t: float):
    tr = ap.estimator.position(ap.truth(), ap.state.origin)
    if tr is None:
        return None                     # no origin yet: not sent at all
    fault = ap.estimator.fault
    boot_ms = ap.state.time_boot_ms(tr.t_s if fault == "stale" else t)
    if fault == "nan":
        nan = float("nan")
        return M.MAVLink_local_position_ned_message(boot_ms, nan, nan, nan, nan, nan, nan)
    p, v = tr.pos_ned, tr.vel_ned
    return M.MAVLink_local_position_ned_message(boot_ms, p[0], p[1], p[2], v[0], v[1], v[2])


def global_position(ap: "Autopilot", t: float):
    tr = ap.estimator.position(ap.truth(), ap.state.origin)
    if tr is None:
        return None
    p, v = tr.pos_ned, tr.vel_ned
    if ap.estimator.fault == "nan":
        p = v = (0.0, 0.0, 0.0)
    lat, lon, alt = ned_to_global(ap.cfg.autopilot.home, p[0], p[1], p[2])
    hdg = int(round(math.degrees(tr.yaw) * 100.0)) % 36000
    clamp16 = (lambda x: max(-32768, min(32767, int(round(x * 100.0)))))
    return M.MAVLink_global_position_int_message(
        ap.state.time_boot_ms(t), int(round(lat * 1e7)), int(round(lon * 1e7)),
        int(round(alt * 1000.0)), int(round((_home_ned(ap)[2] - p[2]) * 1000.0)),
        clamp16(v[0]), clamp16(v[1]), clamp16(v[2]), hdg)


def gps_raw(ap: "Autopilot", t: float):
    lat, lon, alt = ned_to_global(ap.cfg.autopilot.home, *ap.truth().pos_ned)
    origin = ap.state.origin
    fix = 3 if origin else 1
    return M.MAVLink_gps_raw_int_message(ap.state.time_boot_us(t), fix, int(lat * 1e7),
                                         int(lon * 1e7), int(alt * 1000), 80, 120, 0, 65535,
                                         12 if origin else 0)


PX4_DISARMED_US = 900           # PWM_MAIN_DIS: what PX4's outputs carry while disarmed


def servo_output(ap: "Autopilot", t: float):
    """SERVO_OUTPUT_RAW. PX4 disarmed: every output, peripheral or motor, mapped or not,
    reads PWM_MAIN_DIS (900 us); the actuator values come back at arming."""
    r = ap.servos.output()
    if not ap.profile.is_ardupilot and not ap.state.armed:
        r = [PX4_DISARMED_US] * len(r)
    return M.MAVLink_servo_output_raw_message(ap.state.time_boot_us(t) & 0xFFFFFFFF, 0, *r)


def position_target(ap: "Autopilot", t: float):
    """ArduPilot echoes the GUIDED target. PX4 streams its internal setpoint in
    every mode, NaN where a field is not controlled: on the ground outside
    OFFBOARD (AUTO.TAKEOFF before lift-off included) type_mask 63 and x..vz
    NaN; flying in its own modes the position controller's (finite) target;
    in OFFBOARD with velocity setpoints type_mask 7, x/y/z NaN and the
    commanded velocity."""
    g = ap.state.guided
    guided = ap.profile.behaviour.get(ap.state.mode) == P.GUIDED
    if not ap.profile.is_ardupilot and not (guided and g is not None):
        return _px4_own_target(ap, t)
    if g is None or not guided:
        return None
    nan = math.nan
    v, a = g.vel_ned, g.accel_ned
    if ap.profile.is_ardupilot:
        pos = g.pos_ned or (0.0, 0.0, 0.0)
        mask = g.type_mask
    else:
        pos = g.pos_ned or (nan, nan, nan)
        mask = g.type_mask & ~0x7 | (0x7 if g.pos_ned is None else 0)
    return M.MAVLink_position_target_local_ned_message(
        ap.state.time_boot_ms(t), M.MAV_FRAME_LOCAL_NED, mask, pos[0], pos[1], pos[2],
        v[0], v[1], v[2], a[0], a[1], a[2], g.yaw_ned or 0.0, g.yaw_rate_ned)


def _px4_own_target(ap: "Autopilot", t: float):
    tr = ap.truth()
    if not ap.state.armed or tr.landed:
        nan = math.nan
        return M.MAVLink_position_target_local_ned_message(
            ap.state.time_boot_ms(t), M.MAV_FRAME_LOCAL_NED, 63, nan, nan, nan, nan, nan, nan,
            nan, nan, nan, tr.yaw, nan)
    p, v = tr.pos_ned, tr.vel_ned
    return M.MAVLink_position_target_local_ned_message(
        ap.state.time_boot_ms(t), M.MAV_FRAME_LOCAL_NED, 0, p[0], p[1], p[2], v[0], v[1], v[2],
        0.0, 0.0, 0.0, tr.yaw, 0.0)


def _home_ned(ap: "Autopilot"):
    """Home as reported: in the estimate's frame (PX4 sets it from its estimate at arming)."""
    off = ap.estimator.sensors.offset_ned
    return tuple(a + o for a, o in zip(ap.state.home_ned, off))


def home(ap: "Autopilot", t: float):
    st = ap.state
    if not st.origin:
        return None
    h = _home_ned(ap)
    lat, lon, alt = ned_to_global(ap.cfg.autopilot.home, *h)
    return M.MAVLink_home_position_message(int(lat * 1e7), int(lon * 1e7), int(alt * 1000),
                                           h[0], h[1], h[2],
                                           [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0,
                                           int((ap.unix_epoch_s + t) * 1e6))


def ext_state(ap: "Autopilot", t: float):
    return M.MAVLink_extended_sys_state_message(M.MAV_VTOL_STATE_UNDEFINED, landed_state(ap))


def vfr_hud(ap: "Autopilot", t: float):
    tr = ap.truth()
    gs = math.hypot(tr.vel_ned[0], tr.vel_ned[1])
    return M.MAVLink_vfr_hud_message(gs, gs, int(round(math.degrees(tr.yaw))) % 360,
                                     int(round(tr.thrust_ratio * 100)), -tr.pos_ned[2], -tr.vel_ned[2])


def ekf_status(ap: "Autopilot", t: float):
    """ArduPilot's EKF_STATUS_REPORT: attitude from boot, position once the origin is set."""
    if not ap.profile.is_ardupilot:
        return None
    flags = M.EKF_ATTITUDE | M.EKF_VELOCITY_HORIZ | M.EKF_VELOCITY_VERT | M.EKF_POS_VERT_ABS
    var = 0.05
    if ap.state.origin and ap.estimator.fault is None:
        flags |= (M.EKF_POS_HORIZ_REL | M.EKF_POS_HORIZ_ABS | M.EKF_PRED_POS_HORIZ_REL
                  | M.EKF_PRED_POS_HORIZ_ABS)
    else:
        var = 1.5                       # position variance ratio > 1: not usable
    return M.MAVLink_ekf_status_report_message(flags, 0.05, var, 0.05, 0.05, 0.0, 0.0)


def autopilot_version(ap: "Autopilot"):
    caps = (M.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
            | M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
            | M.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT | M.MAV_PROTOCOL_CAPABILITY_MISSION_INT)
    return M.MAVLink_autopilot_version_message(caps, 0x04070000, 0, 0, 0, [0] * 8, [0] * 8,
                                               [0] * 8, 0x1209, 0x5740, 0x4D4F434B00000000 + ap.sysid)


BUILDERS = {
    M.MAVLINK_MSG_ID_EKF_STATUS_REPORT: ekf_status,
    M.MAVLINK_MSG_ID_HEARTBEAT: heartbeat,
    M.MAVLINK_MSG_ID_SYS_STATUS: sys_status,
    M.MAVLINK_MSG_ID_SYSTEM_TIME: system_time,
    M.MAVLINK_MSG_ID_ATTITUDE: attitude,
    M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: local_position,
    M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: global_position,
    M.MAVLINK_MSG_ID_GPS_RAW_INT: gps_raw,
    M.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW: servo_output,
    M.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED: position_target,
    M.MAVLINK_MSG_ID_HOME_POSITION: home,
    M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: ext_state,
    M.MAVLINK_MSG_ID_VFR_HUD: vfr_hud,
    **TRUE_STATE_BUILDERS,
}
