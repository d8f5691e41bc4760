"""Commands: COMMAND_LONG / COMMAND_INT / SET_MODE, each answered as the real autopilot would.

A command handler is ``f(ap, params, t, out) -> MAV_RESULT``; ``ap`` is the
autopilot's public view (:class:`~sitl_mock.autopilot.interface.AutopilotView`),
``params`` are the seven floats (COMMAND_INT's x, y, z as params 5-7),
``out`` collects any reply besides the COMMAND_ACK (MESSAGE_INTERVAL, AUTOPILOT_VERSION, ...).
A command we do not know is UNSUPPORTED, as on both autopilots.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from pymavlink.dialects.v20 import ardupilotmega as mavlink

import sitl_mock.autopilot.profiles as P
from sitl_mock.autopilot.parameters import PX4_ACTUATOR_SET_FUNCTION, SERVO_FREE_FUNCTIONS
from sitl_mock.autopilot.streams import streamable
from sitl_mock.autopilot.telemetry import autopilot_version

if TYPE_CHECKING:
    from sitl_mock.autopilot.interface import AutopilotView as Autopilot

__all__ = ["COMMANDS", "HANDLERS", "unsupported"]

M = mavlink
FORCE_MAGIC = 21196             # param2 of ARM_DISARM that skips the checks


# Each returns a MAV_RESULT and may append extra messages to ``out``.

def unsupported(ap: "Autopilot", p, t, out) -> int:
    return M.MAV_RESULT_UNSUPPORTED


def arm(ap: "Autopilot", p, t, out) -> int:
    force = p[1] == FORCE_MAGIC
    if p[0] == 1.0:
        return ap.modes.arm(t, force)
    if p[0] != 0.0:
        return M.MAV_RESULT_UNSUPPORTED       # ArduPilot: neither 1 (arm) nor 0 (disarm)
    if not ap.state.armed:
        return M.MAV_RESULT_ACCEPTED
    if not ap.truth().landed and not force:
        ap.outbox.text(M.MAV_SEVERITY_CRITICAL, "Disarm: vehicle is flying" if ap.profile.is_ardupilot
                       else "Disarming denied: not landed")
        return ap.profile.refuse
    ap.modes.disarm(t)
    return M.MAV_RESULT_ACCEPTED


def do_set_mode(ap: "Autopilot", p, t, out) -> int:
    if not int(p[0]) & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
        return M.MAV_RESULT_DENIED            # ArduPilot: "supported but invalid parameters"
    if ap.profile.is_ardupilot:
        custom = int(p[1])
    else:
        custom = P.px4_custom_mode(int(p[1]), int(p[2]))
    name = ap.profile.mode_name(custom)
    return ap.modes.request(name, t) if name else ap.profile.refuse


def takeoff(ap: "Autopilot", p, t, out) -> int:
    tr = ap.truth()
    st = ap.state
    if ap.profile.is_ardupilot:
        if st.mode != "GUIDED" or not st.armed or not tr.landed or \
                st.phase in ("takeoff", "takeoff_spool"):
            return M.MAV_RESULT_FAILED
        alt = p[6] if math.isfinite(p[6]) else 0.0
        if alt <= 0.0:
            return M.MAV_RESULT_FAILED
        ap.modes.start_takeoff(alt, t)
        return M.MAV_RESULT_ACCEPTED
    return _px4_takeoff(ap, p, t)


def _px4_takeoff(ap: "Autopilot", p, t) -> int:
    """PX4: param7 is AMSL (NaN: MIS_TAKEOFF_ALT above home). Accepted disarmed
    (AUTO.TAKEOFF, no climb); every one restarts the take-off towards its
    altitude, and one below the vehicle is accepted with "Already higher than
    takeoff altitude" and no climb."""
    tr, st = ap.truth(), ap.state
    if not st.origin:
        return M.MAV_RESULT_TEMPORARILY_REJECTED
    # home as it was reported: in the estimate's frame (its height offset), as param7 is meant
    home_amsl = ap.cfg.autopilot.home[2] - st.home_ned[2] - ap.estimator.sensors.offset_ned[2]
    alt = p[6] - home_amsl if math.isfinite(p[6]) else ap.cfg.autopilot.takeoff_alt_m
    if math.isfinite(p[6]):
        ap.outbox.text(M.MAV_SEVERITY_INFO, f"Takeoff to {alt:.1f} m above home")
    else:
        ap.outbox.text(M.MAV_SEVERITY_INFO, f"Using default takeoff altitude: {alt:.1f} m")
    if not st.armed:
        st.mode = "AUTO.TAKEOFF"
        return M.MAV_RESULT_ACCEPTED
    if st.home_ned[2] - tr.pos_ned[2] >= alt:
        ap.outbox.text(M.MAV_SEVERITY_INFO, "Already higher than takeoff altitude")
        return M.MAV_RESULT_ACCEPTED
    st.mode = "AUTO.TAKEOFF"
    if tr.landed and st.phase not in ("takeoff_spool", "takeoff"):
        ap.modes.start_takeoff(alt, t)
    else:                                   # restarted from where it is
        st.phase, st.phase_s, st.takeoff_alt, st.guided = "takeoff", t, alt, None
        st.takeoff_pos = (tr.pos_ned[0], tr.pos_ned[1], -alt + st.home_ned[2])
    return M.MAV_RESULT_ACCEPTED


def land(ap: "Autopilot", p, t, out) -> int:
    return ap.modes.request(ap.profile.land_mode, t)


def rtl(ap: "Autopilot", p, t, out) -> int:
    return ap.modes.request(ap.profile.rtl_mode, t)


def set_servo(ap: "Autopilot", p, t, out) -> int:
    if not ap.profile.is_ardupilot:
        return M.MAV_RESULT_UNSUPPORTED           # PX4 has no DO_SET_SERVO
    n, pwm = int(round(p[0])), p[1]
    if not 1 <= n <= 16 or not math.isfinite(pwm) or not 0 <= pwm <= 65535:
        return M.MAV_RESULT_FAILED
    if ap.params.output_function(n) not in SERVO_FREE_FUNCTIONS:
        ap.outbox.text(M.MAV_SEVERITY_WARNING, f"Channel {n} is already in use")
        return M.MAV_RESULT_FAILED
    ap.servos.set(n, pwm)
    return M.MAV_RESULT_ACCEPTED


def set_actuator(ap: "Autopilot", p, t, out) -> int:
    if ap.profile.is_ardupilot:
        return M.MAV_RESULT_UNSUPPORTED
    # PX4 acks every variant: an index other than 0 (actuator set 1), unmapped
    # outputs and values beyond [-1, 1] (clamped) included; NaN leaves an output as it is.
    index = int(round(p[6])) if math.isfinite(p[6]) else 0
    if index != 0:
        return M.MAV_RESULT_ACCEPTED              # acked, and nothing moves
    vals = [min(1.0, max(-1.0, v)) if math.isfinite(v) else v for v in p[:6]]
    for out_n in range(1, 17):
        fn = ap.params.output_function(out_n)
        k = fn - PX4_ACTUATOR_SET_FUNCTION
        if 0 <= k < 6 and math.isfinite(vals[k]):
            ap.servos.set(out_n, 1500.0 + 500.0 * vals[k])
    return M.MAV_RESULT_ACCEPTED


def set_interval(ap: "Autopilot", p, t, out) -> int:
    msg_id, us = int(round(p[0])), p[1]
    if msg_id not in streamable(ap.profile):
        return M.MAV_RESULT_FAILED
    # ArduPilot's reading: 0 default, -1 stop, below 1 ms -> 1 ms, above 60 s -> 60 s.
    if us == 0:
        ap.sched.reset_default(msg_id, t)
    elif us == -1:
        ap.sched.set_interval(msg_id, 0.0, t)
    else:
        ap.sched.set_interval(msg_id, min(max(us, 1000.0), 60e6) * 1e-6, t)
    return M.MAV_RESULT_ACCEPTED


def get_interval(ap: "Autopilot", p, t, out) -> int:
    msg_id = int(round(p[0]))
    if not 0 <= msg_id <= 0xFFFF:
        return M.MAV_RESULT_FAILED
    if msg_id not in streamable(ap.profile):
        out.append(M.MAVLink_message_interval_message(msg_id, 0))       # not available
        return M.MAV_RESULT_FAILED
    out.append(M.MAVLink_message_interval_message(msg_id, ap.sched.interval_us(msg_id)))
    return M.MAV_RESULT_ACCEPTED


def request_message(ap: "Autopilot", p, t, out) -> int:
    msg_id = int(round(p[0]))
    if msg_id == M.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
        out.append(autopilot_version(ap))
        return M.MAV_RESULT_ACCEPTED
    m = ap.build(msg_id, t) if msg_id in streamable(ap.profile) else None
    if m is None:
        return M.MAV_RESULT_FAILED
    out.append(m)
    return M.MAV_RESULT_ACCEPTED


def capabilities(ap: "Autopilot", p, t, out) -> int:
    out.append(autopilot_version(ap))
    return M.MAV_RESULT_ACCEPTED


def reboot(ap: "Autopilot", p, t, out) -> int:
    if int(round(p[0])) != 1:
        return M.MAV_RESULT_UNSUPPORTED
    if ap.state.armed:
        return M.MAV_RESULT_FAILED
    # The ack goes out first; the reboot happens at the next tick.
    ap.state.pending_reboot = True
    return M.MAV_RESULT_ACCEPTED


COMMANDS = {
    M.MAV_CMD_COMPONENT_ARM_DISARM: arm,
    M.MAV_CMD_DO_SET_MODE: do_set_mode,
    M.MAV_CMD_NAV_TAKEOFF: takeoff,
    M.MAV_CMD_NAV_LAND: land,
    M.MAV_CMD_NAV_RETURN_TO_LAUNCH: rtl,
    M.MAV_CMD_DO_SET_SERVO: set_servo,
    M.MAV_CMD_DO_SET_ACTUATOR: set_actuator,
    M.MAV_CMD_SET_MESSAGE_INTERVAL: set_interval,
    M.MAV_CMD_GET_MESSAGE_INTERVAL: get_interval,
    M.MAV_CMD_REQUEST_MESSAGE: request_message,
    M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: capabilities,
    M.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN: reboot,
}


# --- the messages that carry commands ---------------------------------------

def run_command(ap: "Autopilot", cmd: int, p: tuple, t: float) -> list:
    """COMMAND_ACK first (PX4: two for DO_SET_MODE), then any reply the handler made."""
    out: list = []
    try:
        res = COMMANDS.get(cmd, unsupported)(ap, p, t, out)
    except (ValueError, OverflowError):     # NaN/inf where an integer is needed
        res, out = M.MAV_RESULT_DENIED, []
        ap.rejected["command_bad_params"] += 1
    acks = [ap.ack(cmd, res)]
    if cmd == M.MAV_CMD_DO_SET_MODE and not ap.profile.is_ardupilot:
        acks.append(ap.ack(cmd, res))       # PX4 answers every DO_SET_MODE twice, identically
    return acks + out


def on_command_long(ap: "Autopilot", m, t: float) -> list:
    if not ap.for_me(m.target_system, m.target_component):
        ap.rejected["command_not_for_me"] += 1
        return []
    return run_command(ap, m.command, (m.param1, m.param2, m.param3, m.param4, m.param5, m.param6,
                                       m.param7), t)


def on_command_int(ap: "Autopilot", m, t: float) -> list:
    if not ap.for_me(m.target_system, m.target_component):
        ap.rejected["command_not_for_me"] += 1
        return []
    return run_command(ap, m.command, (m.param1, m.param2, m.param3, m.param4, float(m.x), float(m.y),
                                       float(m.z)), t)


def on_set_mode(ap: "Autopilot", m, t: float) -> list:
    """SET_MODE: ArduPilot acks it with a COMMAND_ACK whose "command" is the message id (11)."""
    if m.target_system not in (0, ap.sysid):
        ap.rejected["command_not_for_me"] += 1
        return []
    acked = M.MAVLINK_MSG_ID_SET_MODE if ap.profile.is_ardupilot else M.MAV_CMD_DO_SET_MODE
    if not m.base_mode & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
        return [ap.ack(acked, M.MAV_RESULT_DENIED)]
    name = ap.profile.mode_name(m.custom_mode)
    return [ap.ack(acked, ap.modes.request(name, t) if name else ap.profile.refuse)]


def on_mission_request_list(ap: "Autopilot", m, t: float) -> list:
    """No missions here: an empty list, so ground stations finish their download."""
    if not ap.for_me(m.target_system, m.target_component):
        return []
    return [M.MAVLink_mission_count_message(ap.src[0], ap.src[1], 0, getattr(m, "mission_type", 0))]


def on_timesync(ap: "Autopilot", m, t: float) -> list:
    """Answer a TIMESYNC request (tc1 == 0) with our clock, as both autopilots do."""
    if m.tc1 != 0:
        return []
    return [M.MAVLink_timesync_message(int((t - ap.state.boot_s) * 1e9), m.ts1)]


HANDLERS = {
    "COMMAND_LONG": on_command_long,
    "COMMAND_INT": on_command_int,
    "SET_MODE": on_set_mode,
    "MISSION_REQUEST_LIST": on_mission_request_list,
    "TIMESYNC": on_timesync,
}
