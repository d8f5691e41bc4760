"""The companion process's configuration sections (declared parameters).

Sections: ``link``, ``rate``, ``profile``, ``failsafe``, ``geofence``,
``servos``, ``conflicts``, ``mission``, ``signing`` and ``view``. Each is a frozen dataclass of declared
parameters (see :mod:`companion.settings.params`); every field has a default, so a
file that does not mention a section still loads. The kinematic sections
(``arm``, ``gains``, ``limits``, ``trajectory``) and the top-level
``Config`` that holds all of them are in :mod:`companion.settings.config`. Lead
compensation is the core's ``gains.t_lead_s``.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from companion.settings.params import Invalid, param


@dataclass(frozen=True)
class LinkConfig:
    url: str = param("tcp:127.0.0.1:5760",
                     doc="pymavlink connection string: udpin:/udpout:/udp:/tcp:/tcpin: "
                         "or a serial device, optionally 'device,baud'")
    baud: int = param(57600, unit="bit/s", min=1200, max=4000000,
                      doc="serial baud rate; also the capacity used by the link budget")
    source_component: int = param(191, min=1, max=255,
                                  doc="our component id (191 = MAV_COMP_ID_ONBOARD_COMPUTER)")
    target_system: int = param(0, min=0, max=255,
                               doc="autopilot system id; 0 = from the first autopilot heartbeat")
    heartbeat_hz: float = param(1.0, unit="Hz", gt=0.0, max=10.0,
                                doc="our HEARTBEAT rate (sent only while the loop is healthy)")
    reconnect_interval_s: float = param(1.0, unit="s", gt=0.0, max=60.0,
                                        doc="minimum time between reopen attempts (tcp, serial)")
    wait_report_s: float = param(10.0, unit="s", min=5.0, max=600.0,
                                 doc="waiting for the autopilot: a line at the start saying on what link and "
                                     "why nothing came (link error, nothing received), then one every this long")
    peer_switch_s: float = param(3.5, unit="s", gt=0.0, max=60.0,
                                 doc="udpin: the link hears only the address of the autopilot's first "
                                     "heartbeat; another address is taken after this long without a datagram "
                                     "from it, for a heartbeat of the same system and component (logged)")
    budget_warn_fraction: float = param(0.5, gt=0.0, max=1.0,
                                        doc="warn when the planned byte rate exceeds this share of the serial link")
    budget_refuse_fraction: float = param(0.8, gt=0.0, max=1.0,
                                          doc="refuse to start above this share of the serial link")

    def __post_init__(self) -> None:
        if not self.budget_warn_fraction < self.budget_refuse_fraction:
            raise Invalid("budget_warn_fraction", "must be below budget_refuse_fraction")


@dataclass(frozen=True)
class RateConfig:
    control_hz: float = param(50.0, unit="Hz", min=5.0, max=400.0,
                              doc="control loop and setpoint rate")
    telemetry_hz: float = param(50.0, unit="Hz", min=1.0, max=400.0,
                                doc="requested LOCAL_POSITION_NED and ATTITUDE rate")
    servo_output_hz: float = param(5.0, unit="Hz", min=0.0, max=50.0,
                                   doc="requested SERVO_OUTPUT_RAW rate (0 = not requested)")
    status_print_hz: float = param(2.0, unit="Hz", gt=0.0, max=50.0,
                                   doc="live progress lines on the terminal")
    status_hz: float = param(2.0, unit="Hz", gt=0.0, max=50.0,
                             doc="requested EXTENDED_SYS_STATE and GLOBAL_POSITION_INT rate")
    stream_retry_s: float = param(2.0, unit="s", gt=0.0, max=60.0,
                                  doc="stream requests are re-sent this often until the streams flow")
    stream_ok_fraction: float = param(0.5, gt=0.0, max=1.0,
                                      doc="a stream flows when it arrives at this share of the asked rate")
    late_cycle_periods: float = param(5.0, gt=1.0, max=100.0,
                                      doc="no heartbeat from a cycle that ran this many periods late")


@dataclass(frozen=True)
class ProfileConfig:
    autopilot: str = param("auto", choices=("auto", "ardupilot", "px4"),
                           doc="autopilot profile; auto = from the heartbeat's autopilot field")
    setpoint_frame: str = param("LOCAL_NED", choices=("LOCAL_NED", "BODY_NED"),
                                doc="MAV_FRAME of SET_POSITION_TARGET_LOCAL_NED")


@dataclass(frozen=True)
class FailsafeConfig:
    heartbeat_timeout_s: float = param(3.5, unit="s", gt=0.0, max=30.0,
                                       doc="autopilot lost after this long without a heartbeat "
                                           "or any other message from it")
    telemetry_timeout_s: float = param(0.5, unit="s", gt=0.0, max=10.0,
                                       doc="position/attitude older than this is never used")
    action: str = param("land", choices=("land", "hold", "rtl"),
                        doc="after stopping motion on a failsafe or SIGINT")
    set_setpoint_timeout: bool = param(True, doc="shorten GUID_TIMEOUT / COM_OF_LOSS_T at start")
    setpoint_timeout_s: float = param(0.5, unit="s", gt=0.0, max=10.0,
                                      doc="value written to GUID_TIMEOUT / COM_OF_LOSS_T")
    px4_offboard_loss_action: int = param(4, min=0, max=7,
                                          doc="PX4: value written to COM_OBL_RC_ACT (with set_setpoint_timeout): "
                                              "4 Land (default), 5 Hold; 0-3 Return without RC")
    param_restore_timeout_s: float = param(2.0, unit="s", gt=0.0, max=30.0,
                                           doc="at exit, wait this long for the autopilot to echo each "
                                               "restored parameter")
    healthy_timeout_s: float = param(120.0, unit="s", gt=0.0,
                                     doc="give up if the vehicle is not ready to arm by then")
    arm_attempts: int = param(10, min=1, max=100, doc="arming commands before giving up")
    arm_retry_interval_s: float = param(3.0, unit="s", gt=0.0, doc="wait after a refused arming")
    command_retry_s: float = param(1.0, unit="s", gt=0.0,
                                   doc="resend an unacknowledged command after this long")
    command_attempts: int = param(5, min=1, max=100,
                                  doc="sends of an unacknowledged command before it counts as unanswered")
    command_effect_periods: float = param(2.0, min=1.0, max=100.0,
                                          doc="a mode or take-off command accepted without effect is sent "
                                              "again after this many command_retry_s")
    land_timeout_periods: float = param(2.0, min=1.0, max=100.0,
                                        doc="landing gives up after this many phase_timeout_s")
    failsafe_timeout_periods: float = param(3.0, min=1.0, max=100.0,
                                            doc="the failsafe phase ends after this many phase_timeout_s")
    arm_accepted_wait_s: float = param(3.0, unit="s", gt=0.0, max=60.0,
                                       doc="arming accepted but not armed after this long: ask again")
    param_retry_s: float = param(1.0, unit="s", gt=0.0, max=60.0,
                                 doc="resend a parameter read or write after this long")
    param_attempts: int = param(5, min=1, max=100,
                                doc="parameter reads or writes before going on without it")
    heartbeat_fresh_s: float = param(1.0, unit="s", gt=0.0, max=30.0,
                                     doc="a heartbeat this recent is trusted for the mode and armed state "
                                         "(landed, the pilot's mode change, the autopilot back)")
    reboot_gap_s: float = param(1.5, unit="s", gt=0.0, max=60.0,
                                doc="heartbeat silence after which coming back disarmed in the air "
                                    "counts as a reboot")
    reboot_min_alt_m: float = param(1.0, unit="m", min=0.0, max=100.0,
                                    doc="... when the last height was above this (no landing in the gap)")
    time_jump_s: float = param(5.0, unit="s", gt=0.0, max=3600.0,
                               doc="a sample whose time_boot_ms is this far ahead of the autopilot's clock "
                                   "(its least delayed samples) is refused: no clock jumps forward "
                                   "(forged or corrupt); neither control input nor a reboot")
    phase_timeout_s: float = param(60.0, unit="s", gt=0.0,
                                   doc="take-off, go-to-start and landing must finish within this")
    zero_velocity_cycles: int = param(5, min=1, max=100,
                                      doc="zero-velocity setpoints sent when stopping motion")


@dataclass(frozen=True)
class GeofenceConfig:
    enabled: bool = param(True, doc="stop at the fence; refuse missions whose trajectory leaves it")
    min_enu_m: tuple[float, ...] = param((-50.0, -50.0, 0.0), unit="m", length=3,
                                         doc="lower corner of the box, ENU from home")
    max_enu_m: tuple[float, ...] = param((50.0, 50.0, 20.0), unit="m", length=3,
                                         doc="upper corner of the box, ENU from home")
    lookahead_s: float = param(1.0, unit="s", min=0.0, max=10.0,
                               doc="the fence is checked this far ahead along the velocity "
                                   "(covers the braking distance: stop at the fence, not beyond)")

    def __post_init__(self) -> None:
        for i, (lo, hi) in enumerate(zip(self.min_enu_m, self.max_enu_m)):
            if not lo < hi:
                raise Invalid(f"min_enu_m[{i}]", f"must be below max_enu_m[{i}] ({hi})")


@dataclass(frozen=True)
class JointCalibration:
    channel: int = param(9, min=0, max=253,
                         doc="servo output (ArduPilot, 1-16) / actuator index (PX4, 1-6) / "
                             "the bus's channel with a direct servos.bus (Maestro: 0-23)")
    pwm_zero_us: float = param(1500.0, unit="us", min=800.0, max=2200.0, doc="PWM at 0 rad")
    pwm_per_rad: float = param(318.3, unit="us/rad", gt=0.0, doc="PWM change per radian")
    direction: int = param(1, min=-1, max=1, doc="1 or -1: the servo's sense of rotation")
    min_rad: float = param(-1.5, unit="rad", doc="joint setpoints are kept above this")
    max_rad: float = param(1.5, unit="rad", doc="and below this")
    pwm_min_us: float = param(1000.0, unit="us", min=800.0, max=2200.0, doc="PWM output limits")
    pwm_max_us: float = param(2000.0, unit="us", min=800.0, max=2200.0, doc="PWM output limits")
    id: int = param(0, min=0, max=252, doc="the joint's Dynamixel ID (servos.bus = 'dynamixel:...'; "
                                           "0 = not set, required there)")
    units_per_rad: float = param(651.8986469044033, unit="1/rad", gt=0.0,
                                 doc="Dynamixel position units per radian (X series: 4096 a turn)")
    zero_units: float = param(2048.0, min=-1048575.0, max=1048575.0,
                              doc="the Dynamixel position (units) at 0 rad, before direction")

    def __post_init__(self) -> None:
        if self.direction not in (-1, 1):
            raise Invalid("direction", "must be 1 or -1")
        if not self.min_rad < self.max_rad:
            raise Invalid("min_rad", "must be below max_rad")
        if not self.pwm_min_us < self.pwm_max_us:
            raise Invalid("pwm_min_us", "must be below pwm_max_us")


def _default_joints() -> tuple[JointCalibration, ...]:
    # Limits as the default arm's joint limits (config [arm]).
    return (JointCalibration(channel=9, min_rad=-1.57, max_rad=1.57),
            JointCalibration(channel=10, min_rad=-1.57, max_rad=0.5),
            JointCalibration(channel=11, min_rad=0.0, max_rad=2.5))


#: Buses whose servos take joint angles and report where they are (companion/runtime/dynamixel.py).
FEEDBACK_BUSES = ("dynamixel",)
#: ``servos.bus``: the default (the arm is driven through the autopilot), or
#: ``SCHEME:DEVICE[,BAUD]``; the schemes are companion/runtime/servobus.py's drivers.
AUTOPILOT_BUS = "autopilot"
_BUS = re.compile(r"(?P<scheme>[a-z][a-z0-9_-]*):(?P<device>[^,]+?)(?:,(?P<baud>[^,]*))?")


@dataclass(frozen=True)
class BusSpec:
    """A direct servo bus, parsed from ``servos.bus``."""
    scheme: str                  # the driver's name
    device: str                  # a serial device or a pyserial URL (loop://)
    baud: int | None             # None: the driver's default


def parse_bus(text: str) -> BusSpec | None:
    """``servos.bus`` parsed: None for ``autopilot``; ValueError saying what is wrong."""
    if text == AUTOPILOT_BUS:
        return None
    m = _BUS.fullmatch(text)
    if m is None:
        raise ValueError(f"expected 'autopilot' or SCHEME:DEVICE[,BAUD] (e.g. 'maestro:/dev/ttyACM0' "
                         f"or 'maestro:/dev/ttyAMA0,115200'); got {text!r}")
    baud = m["baud"]
    if baud is not None and not (baud.isdigit() and 1200 <= int(baud) <= 4000000):
        raise ValueError(f"the baud rate after ',' must be an integer from 1200 to 4000000; got {baud!r}")
    return BusSpec(m["scheme"], m["device"], None if baud is None else int(baud))


@dataclass(frozen=True)
class ServoConfig:
    enabled: bool = param(True, doc="send arm commands (DO_SET_SERVO / DO_SET_ACTUATOR, or on servos.bus)")
    bus: str = param(AUTOPILOT_BUS,
                     doc="where arm commands go: 'autopilot' (DO_SET_SERVO / DO_SET_ACTUATOR on the MAVLink "
                         "link) or a servo controller on the companion, SCHEME:DEVICE[,BAUD], e.g. "
                         "'maestro:/dev/ttyACM0' (Pololu Mini Maestro), 'micromaestro:/dev/ttyACM0' or "
                         "'dynamixel:/dev/ttyUSB0,1000000' (Dynamixel protocol 2.0, with feedback)")
    joints: tuple[JointCalibration, ...] = param(_default_joints(), length=3,
                                                 doc="one calibration per arm joint q1, q2, q3")
    deadband_us: float = param(0.0, unit="us", min=0.0, max=100.0,
                               doc="a joint command is resent only after moving more than this "
                                   "(0: any change of the integer PWM)")
    max_rate_hz: float = param(50.0, unit="Hz", gt=0.0, max=400.0,
                               doc="commands per joint per second at most (also capped at the control "
                                   "rate, and lowered at start to what a serial link leaves room for)")
    lag_s: float = param(0.0, unit="s", min=0.0, max=1.0,
                         doc="the servos' time constant the controller models (0: the arm is where it "
                             "was commanded)")
    min_rate_hz: float = param(5.0, unit="Hz", gt=0.0, max=50.0,
                               doc="a slow serial link never lowers the arm below this (the link "
                                   "budget then warns or refuses)")
    check_tolerance_us: float = param(20.0, unit="us", gt=0.0,
                                      doc="SERVO_OUTPUT_RAW mismatch reported beyond this")
    check_age_s: float = param(0.5, unit="s", min=0.0, max=10.0,
                               doc="... for a command at least this old (the output had time to move)")
    safe_action: str = param("hold", choices=("hold", "limp"),
                             doc="a bus that reports positions (dynamixel), on every failsafe and at exit: "
                                 "hold where the arm is (goal = present position, torque on) or limp "
                                 "(torque off); never a jump to an old target")
    follow_tolerance_rad: float = param(0.2, unit="rad", gt=0.0, max=3.0,
                                        doc="a measured joint this far from its command ...")
    follow_timeout_s: float = param(0.5, unit="s", gt=0.0, max=10.0,
                                    doc="... for this long is stalled (a failsafe); a joint that does not "
                                        "answer for this long too")
    answer_timeout_s: float = param(0.034, unit="s", gt=0.0, max=1.0,
                                    doc="a Dynamixel servo's answer is awaited this long after its packet "
                                        "is sent (the SDK's default: twice a 16 ms USB latency timer + 2 ms)")

    def __post_init__(self) -> None:
        channels = [j.channel for j in self.joints]
        if len(set(channels)) != len(channels):
            raise Invalid("joints", f"two joints share a channel: {channels}")
        try:
            direct = parse_bus(self.bus) is not None
        except ValueError as err:
            raise Invalid("bus", str(err)) from None
        for j, channel in enumerate(channels):
            if not direct and not 1 <= channel <= 16:
                raise Invalid(f"joints[{j}].channel", f"{channel} is not an autopilot servo output (1-16); "
                                                      "channel 0 and above 16 exist only on a direct servos.bus")

    @property
    def direct(self) -> bool:
        """The arm is driven on a bus of the companion's own (``bus`` is not ``autopilot``)."""
        return self.bus != AUTOPILOT_BUS

    @property
    def feedback(self) -> bool:
        """The bus takes joint angles and reports the servos' positions (a Dynamixel bus)."""
        spec = parse_bus(self.bus)
        return spec is not None and spec.scheme in FEEDBACK_BUSES


@dataclass(frozen=True)
class ConflictConfig:
    watch: bool = param(True, doc="detect and report other controllers and ground-station commands "
                                  "on the link (companion/mavlink/conflicts.py); never fought")
    position_target_hz: float = param(2.0, unit="Hz", min=0.0, max=50.0,
                                      doc="requested POSITION_TARGET_LOCAL_NED rate: the target the "
                                          "autopilot follows (0 = not requested)")
    velocity_tolerance_mps: float = param(0.1, unit="m/s", gt=0.0, max=5.0,
                                          doc="an echoed velocity this far from all of our setpoints "
                                              "of the last second is someone else's")


@dataclass(frozen=True)
class MissionConfig:
    takeoff_alt_m: float = param(2.5, unit="m", gt=0.3, max=100.0, doc="take-off altitude above home")
    takeoff_tolerance_m: float = param(0.15, unit="m", gt=0.0, doc="take-off done this close to it")
    takeoff_end_tolerance_m: float = param(0.5, unit="m", gt=0.0, max=5.0,
                                           doc="or when the autopilot ends its own take-off "
                                               "(PX4: AUTO.TAKEOFF -> AUTO.LOITER) this close to it")
    arm_posture_rad: tuple[float, ...] = param((0.0, -0.5, 1.2), unit="rad", length=3,
                                               doc="initial joint angles q1, q2, q3")
    duration_s: float = param(0.0, unit="s", min=0.0,
                              doc="tracking time; 0 = the trajectory's own duration")
    settle_s: float = param(20.0, unit="s", min=0.0,
                            doc="errors are scored over the tracking phase after this")
    end_action: str = param("land", choices=("land", "hold", "rtl"),
                            doc="after tracking and hold_s: land here, RTL, or hold (= hover, then land)")
    hold_s: float = param(2.0, unit="s", min=0.0, doc="hover before the end action")
    goto_tolerance_m: float = param(0.05, unit="m", gt=0.0,
                                    doc="go-to-start ends when the mean end-effector error over the "
                                        "window is this close to the start ...")
    goto_speed_mps: float = param(1.0, unit="m/s", gt=0.0, max=10.0, doc="go-to-start speed limit")
    goto_gain: float = param(1.0, unit="1/s", gt=0.0, max=10.0, doc="go-to-start proportional gain")
    goto_settle_speed_mps: float = param(0.1, unit="m/s", gt=0.0, max=5.0,
                                         doc="... and the mean vehicle velocity over it is below this")
    goto_settle_s: float = param(1.0, unit="s", min=0.0, max=60.0,
                                 doc="the go-to-start window (means, not every sample: a GNSS "
                                     "estimate jitters by more than the tolerance)")
    shift_to_start: bool = param(False, doc="translate the trajectory to start at the end effector "
                                             "(always on for amm serve)")


@dataclass(frozen=True)
class SigningConfig:
    enabled: bool = param(False, doc="sign outgoing MAVLink 2 frames and require signed input")
    key_file: str = param("", doc="32-byte key (raw or 64 hex digits); must not be readable by others")
    timestamp_file: str = param("", doc="where the last signing timestamp is kept across restarts "
                                        "(default: key_file + '.timestamp')")
    link_id: int = param(0, min=0, max=255, doc="signing link id of this end")

    def __post_init__(self) -> None:
        if self.enabled and not self.key_file:
            raise Invalid("key_file", "signing is enabled but no key file is named")


@dataclass(frozen=True)
class ViewConfig:
    """The live 3D view in a browser (``amm fly/serve --view``); read-only."""
    enabled: bool = param(False, doc="serve the live view of the flight (same as --view)")
    host: str = param("127.0.0.1", doc="address the view's HTTP server binds; anything but loopback "
                                      "also needs allow_remote (or --view-allow-remote)")
    port: int = param(8765, min=0, max=65535, doc="TCP port of the view (0 = any free port)")
    allow_remote: bool = param(False, doc="allow binding an address other than loopback (prints a warning)")
    frame_hz: float = param(25.0, unit="Hz", min=1.0, max=60.0,
                            doc="frames per second sent to each page (newest only; older ones dropped)")
    stale_s: float = param(1.0, unit="s", gt=0.0, max=30.0,
                           doc="the page shows 'stale' when no frame arrived for this long")


@dataclass(frozen=True)
class LogConfig:
    """``amm serve --out DIR``: the run folders' history (companion/runtime/history.py)."""
    keep_runs: int = param(20, min=1, max=100000,
                           doc="run folders kept in --out (the oldest go first, never the current one)")
    max_total_mb: float = param(1000.0, unit="MB", gt=0.0,
                                doc="the run folders together at most this (the oldest go first)")
    max_run_mb: float = param(100.0, unit="MB", gt=0.0,
                              doc="a run folder whose flight.tlog and cycles.csv reach this while nothing flies "
                                  "is closed and a new one started")
    idle_row_s: float = param(1.0, unit="s", min=0.0, max=3600.0,
                              doc="while nothing flies (connect, wait_healthy, idle) cycles.csv has one row per "
                                  "this long (0: every cycle); every cycle otherwise")
