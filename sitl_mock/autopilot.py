"""The autopilot's logic: modes, arming, commands, timeouts, telemetry. No I/O.

Theory of operation
-------------------
:class:`Autopilot` owns the dynamics (:class:`~sitl_mock.dynamics.Vehicle`),
the servos, the parameter table and the telemetry scheduler. Time is always an
argument (simulated seconds, only forward):

* ``advance(now)`` steps the physics in whole steps up to ``now``; every 10 ms
  of simulated time it runs :meth:`_tick` (boot stages, timeouts, take-off /
  landing / RTL phases, scheduled faults, servos), which recomputes the
  :class:`~sitl_mock.dynamics.Demand` the inner loop follows. Messages that
  fall due are built from the state of that step and returned.
* ``handle(msg, now)`` takes one decoded pymavlink message (the caller has
  advanced to ``now`` first) and returns the replies (COMMAND_ACK,
  PARAM_VALUE, ...). Outgoing messages are pymavlink message objects; the
  byte layer (:mod:`sitl_mock.vehicle`) packs them.

What the real autopilots do and we reproduce is noted where it matters
(DESIGN.md sections 5 and 8); the profile (:mod:`sitl_mock.profiles`) holds
the data that differs between ArduPilot and PX4.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from companion.params import ConfigError
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sitl_mock import profiles as P
from sitl_mock.config import MockConfig
from sitl_mock.dynamics import Demand, Sensors, Vehicle, VehicleTruth
from sitl_mock.params_proto import PX4_ACTUATOR_SET_FUNCTION, SERVO_FREE_FUNCTIONS, ParamTable
from sitl_mock.servos import Servos
from sitl_mock.setpoints import GuidedTarget, parse_ardupilot, parse_px4
from sitl_mock.telemetry import DATA_STREAMS, STREAMABLE, Scheduler, ned_to_global

__all__ = ["Autopilot", "Status", "GuidedTarget"]

M = mavlink
TICK_S = 0.01
AUTO_DISARM_S = 10.0            # ArduPilot DISARM_DELAY / PX4 COM_DISARM_PRFLT
FACE_TRAVEL_MIN_SPEED = 0.1     # m/s of commanded velocity before the nose follows it
PX4_TAKEOFF_ALT = 2.5           # MIS_TAKEOFF_ALT
ARDUPILOT_LAND_ALT_LOW = 10.0   # LAND_ALT_LOW: below it, descend at LAND_SPEED
FORCE_MAGIC = 21196             # param2 of ARM_DISARM that skips the checks
RC_OVERRIDE_TIME_S = 3.0        # ArduPilot RC_OVERRIDE_TIME



@dataclass(frozen=True)
class Status:
    """One line of the autopilot's state (CLI status, tests)."""
    t_s: float
    mode: str
    armed: bool
    landed: bool
    pos_ned: tuple[float, float, float]
    vel_ned: tuple[float, float, float]
    yaw_ned: float


class Autopilot:
    """One simulated autopilot (see the module docstring)."""

    def __init__(self, cfg: MockConfig, now_s: float = 0.0, unix_epoch_s: float = 1.7672256e9) -> None:
        self.cfg = cfg
        self.profile = P.get_profile(cfg.autopilot.profile)
        self.params = ParamTable(cfg, self.profile.name)
        self.sysid = cfg.autopilot.sysid
        self.compid = cfg.autopilot.compid
        self.unix_epoch_s = unix_epoch_s
        self.vehicle = Vehicle(cfg.dynamics, cfg.wind)
        self.vehicle.steps = int(round(now_s / self.vehicle.h))
        self.sensors = Sensors(cfg.noise)
        self.servos = Servos(cfg.servo)
        self.t0 = now_s
        self.faults_done: set[str] = set()
        self.estimate_fault: str | None = None
        self.rebooting_until = -math.inf
        self._src = (0, 0)
        self._motors: list[int] | None = None
        self._after_reboot: list = []
        self.rc_override: dict[int, float] = {}
        self.rc_override_s = -math.inf
        self.boot(now_s)

    # ----------------------------------------------------------------- state
    def boot(self, now_s: float) -> None:
        """Power-on state (also after a reboot); parameters and servos 9+ persist."""
        ap = self.cfg.autopilot
        self.boot_s = now_s
        self.mode = self.profile.boot_mode
        self.armed = False
        self.armed_s = now_s
        self.origin = False
        self.prearm_ok = False
        self.sched = Scheduler(self.profile.default_rates_hz, now_s)
        self.outbox: list = []
        self.guided: GuidedTarget | None = None
        self.last_sp_s = -math.inf
        self.sp_times: list[float] = []
        self.phase = ""                  # "takeoff", "rtl_climb", "rtl_return", "land", ...
        self.phase_s = now_s
        self.takeoff_alt = 0.0
        self.landed_s: float | None = None
        self.frozen_pos: VehicleTruth | None = None
        self.demand = Demand(kind="off")
        self.next_tick = now_s
        self.home_ned = (0.0, 0.0, 0.0)
        self.ap = ap
        self._pending_reboot = False
        self._text(M.MAV_SEVERITY_INFO, "ArduCopter V4.7.0-dev (mock)" if self._is_ap
                   else "PX4 v1.15 (mock)")

    @property
    def _is_ap(self) -> bool:
        return self.profile.name == "ardupilot"

    def truth(self) -> VehicleTruth:
        return self.vehicle.truth()

    def status(self) -> Status:
        tr = self.vehicle.truth()
        return Status(tr.t_s, self.mode, self.armed, tr.landed, tr.pos_ned, tr.vel_ned, tr.yaw)

    def _time_boot_ms(self, t: float) -> int:
        return int((t - self.boot_s) * 1000.0) & 0xFFFFFFFF

    def _text(self, severity: int, text: str) -> None:
        self.outbox.append(M.MAVLink_statustext_message(severity, text[:50].encode(), 0, 0))

    def _ack(self, command: int, result: int) -> object:
        src = self._src
        return M.MAVLink_command_ack_message(command, result, 0, 0, src[0], src[1])

    # ----------------------------------------------------------------- time
    def advance(self, now_s: float) -> list:
        """Step physics and logic to ``now_s``; return the messages due meanwhile."""
        v = self.vehicle
        h = v.h
        target = int(math.floor(now_s / h + 1e-9))
        out = self.outbox
        self.outbox = []
        while v.steps < target:
            v.step(self.demand)
            t = v.steps * h
            if t >= self.next_tick - 1e-9:
                self.next_tick += TICK_S
                self._tick(t)
                if self.outbox:
                    if t >= self.rebooting_until:
                        out.extend(self.outbox)
                    self.outbox = []
            if t >= self.sched.next_due and t >= self.rebooting_until:
                for msg_id in self.sched.pop_due(t):
                    m = self._build(msg_id, t)
                    if m is not None:
                        out.append(m)
        if self.outbox:
            out.extend(self.outbox)
            self.outbox = []
        return out

    def _tick(self, t: float) -> None:
        ap = self.ap
        self._faults(t)
        if self._pending_reboot:
            self.reboot(t)
        if t < self.rebooting_until:
            self.demand = Demand(kind="off")
            return
        if self._after_reboot:
            self.outbox.extend(self._after_reboot)
            self._after_reboot = []
        up = t - self.boot_s
        if not self.origin and up >= ap.origin_delay_s:
            self.origin = True
            tr = self.vehicle.truth()
            self.home_ned = tr.pos_ned
            self._text(M.MAV_SEVERITY_INFO, "EKF3 IMU0 origin set" if self._is_ap
                       else "home set")
        if not self.prearm_ok and up >= ap.prearm_delay_s and self.origin:
            self.prearm_ok = True
            if self._is_ap:
                self._text(M.MAV_SEVERITY_INFO, "EKF3 IMU0 is using GPS")
        if self.rc_override and t - self.rc_override_s > RC_OVERRIDE_TIME_S:
            self._apply_rc_passthrough(t)
            self.rc_override = {}
        self.servos.step(TICK_S)
        self._outputs_motors()
        tr = self.vehicle.truth()
        beh = self.profile.behaviour.get(self.mode, P.HOLD)
        # Timeouts of the external setpoint stream.
        if beh == P.GUIDED and self.guided is not None:
            age = t - self.last_sp_s
            if self._is_ap:
                if self.guided.kind in ("vel", "accel", "posvel") and age > ap.guid_timeout_s:
                    # GUID_TIMEOUT: zero the velocity, keep the position target (hold).
                    self.guided = GuidedTarget(kind="stop")
            elif age > ap.offboard_loss_s:
                self._text(M.MAV_SEVERITY_CRITICAL, "Failsafe: offboard signal lost")
                self._enter_mode(self.profile.hold_mode, t)
                beh = P.HOLD
        self.demand = self._demand(beh, tr, t)
        # Landing completion and auto-disarm.
        if self.armed:
            if tr.landed and self.phase not in ("takeoff_spool", "takeoff"):
                if self.landed_s is None:
                    self.landed_s = t
                wait = ap.disarm_delay_s if beh in (P.LAND, P.RTL) else AUTO_DISARM_S
                if t - self.landed_s >= wait:
                    self._disarm(t, "Disarming motors" if self._is_ap else "Disarmed by auto preflight disarming")
            else:
                self.landed_s = None

    def _faults(self, t: float) -> None:
        f = self.cfg.faults
        rel = t - self.t0
        if 0.0 <= f.reboot_at_s <= rel and "reboot" not in self.faults_done:
            self.faults_done.add("reboot")
            self.reboot(t)
        if 0.0 <= f.pilot_mode_at_s <= rel and "pilot" not in self.faults_done:
            self.faults_done.add("pilot")
            self.pilot_mode(f.pilot_mode, t)
        if 0.0 <= f.estimate_fail_at_s <= rel and "estimate" not in self.faults_done:
            self.faults_done.add("estimate")
            self.fail_estimate(f.estimate_fail, t)

    # --------------------------------------------------------- fault API
    def reboot(self, now_s: float) -> None:
        """Autopilot reboot: silent for reboot_gap_s, then fresh boot on the ground."""
        self.rebooting_until = now_s + self.ap.reboot_gap_s
        x = self.vehicle.x
        self.vehicle.x = [x[0], x[1], 0.0] + [0.0] * (len(x) - 3)
        self.vehicle.landed = True
        self.vehicle._truth = None
        self.outbox = []
        self.boot(self.rebooting_until)
        self._after_reboot = self.outbox      # the boot banner, once the gap is over
        self.outbox = []

    def pilot_mode(self, mode: str, now_s: float) -> None:
        """The pilot flips the mode switch (RC): no command, no ack."""
        if mode in self.profile.modes:
            self._enter_mode(mode, now_s)

    def fail_estimate(self, kind: str | None, now_s: float) -> None:
        """'stale': position telemetry frozen (same values and timestamp); 'nan'; None heals."""
        self.estimate_fault = kind
        self.frozen_pos = self.sensors.measure(self.vehicle.truth()) if kind == "stale" else None

    # -------------------------------------------------------- behaviours
    def _demand(self, beh: str, tr: VehicleTruth, t: float) -> Demand:
        if not self.armed:
            return Demand(kind="off")
        phase = self.phase
        if phase == "takeoff_spool":
            if t - self.phase_s >= self.ap.takeoff_spool_s:
                self.phase = "takeoff"
                self.vehicle.inner.reset(tr.pos_ned, tr.yaw)
                self._takeoff_pos = (tr.pos_ned[0], tr.pos_ned[1], -self.takeoff_alt + self.home_ned[2])
            return Demand(kind="ground")
        if phase == "takeoff":
            if -tr.pos_ned[2] >= self.takeoff_alt - self.home_ned[2] - 0.05 or \
                    t - self.phase_s > 60.0:
                self.phase = "flying"
                if self.profile.takeoff_mode == self.mode:
                    self._enter_mode(self.profile.hold_mode, t)
            return Demand(kind="pos", pos_ned=self._takeoff_pos, climb_max=self.ap.takeoff_speed,
                          yaw_rate_ned=0.0)
        if tr.landed and beh not in (P.LAND, P.RTL) and phase != "flying":
            return Demand(kind="ground")
        if beh == P.GUIDED:
            return self._guided_demand(tr)
        if beh == P.LAND:
            alt = -tr.pos_ned[2]
            rate = self.cfg.dynamics.land_speed if alt < ARDUPILOT_LAND_ALT_LOW else self.cfg.dynamics.speed_dn_max
            return Demand(kind="vel", vel_ned=(0.0, 0.0, rate), descent_max=rate)
        if beh == P.RTL:
            return self._rtl_demand(tr, t)
        return Demand(kind="vel")        # HOLD / MANUAL with centred sticks: hold position

    def _guided_demand(self, tr: VehicleTruth) -> Demand:
        g = self.guided
        if g is None or g.kind == "stop":
            return Demand(kind="vel")
        yaw = g.yaw_ned
        if g.face_travel:
            vn, ve = g.vel_ned[0], g.vel_ned[1]
            if g.kind == "pos" and g.pos_ned is not None:
                vn, ve = g.pos_ned[0] - tr.pos_ned[0], g.pos_ned[1] - tr.pos_ned[1]
                if math.hypot(vn, ve) < 2.0:
                    vn = ve = 0.0
            yaw = math.atan2(ve, vn) if math.hypot(vn, ve) > FACE_TRAVEL_MIN_SPEED else None
        kind = {"posvel": "pos", "pos": "pos", "vel": "vel", "accel": "accel"}[g.kind]
        pos = g.pos_ned
        if self.profile.name == "px4" and any(g.pos_axes) and not all(g.pos_axes):
            # PX4 per axis: position on some axes, velocity on the others.
            pt = self.vehicle.inner.pt
            pos = tuple(g.pos_ned[i] if g.pos_axes[i] else pt[i] for i in range(3))
            kind = "pos"
        return Demand(kind=kind, pos_ned=pos, vel_ned=g.vel_ned, accel_ned=g.accel_ned,
                      yaw_ned=yaw, yaw_rate_ned=g.yaw_rate_ned)

    def _rtl_demand(self, tr: VehicleTruth, t: float) -> Demand:
        rtl_alt = max(self.ap.rtl_alt_m, -tr.pos_ned[2])
        hn, he, hd = self.home_ned
        if self.phase not in ("rtl_climb", "rtl_return", "land"):
            self.phase = "rtl_climb"
            self._rtl_alt = rtl_alt
        if self.phase == "rtl_climb":
            if -tr.pos_ned[2] >= self._rtl_alt - 0.2:
                self.phase = "rtl_return"
            return Demand(kind="pos", pos_ned=(tr.pos_ned[0], tr.pos_ned[1], hd - self._rtl_alt))
        if self.phase == "rtl_return":
            if math.hypot(tr.pos_ned[0] - hn, tr.pos_ned[1] - he) < 0.5 and \
                    math.hypot(tr.vel_ned[0], tr.vel_ned[1]) < 0.2:
                self.phase = "land"
            return Demand(kind="pos", pos_ned=(hn, he, hd - self._rtl_alt))
        alt = -tr.pos_ned[2]
        rate = self.cfg.dynamics.land_speed if alt < ARDUPILOT_LAND_ALT_LOW else self.cfg.dynamics.speed_dn_max
        return Demand(kind="vel", vel_ned=(0.0, 0.0, rate), descent_max=rate)

    def _motor_outputs(self) -> list[int]:
        out = []
        for n in range(1, 17):
            fn = self.params.output_function(n)
            if (self._is_ap and 33 <= fn <= 40) or (not self._is_ap and 101 <= fn <= 108):
                out.append(n)
        return out

    def _outputs_motors(self) -> None:
        thr = self.vehicle.truth().thrust_ratio if self.armed else 0.0
        pwm = 1000.0 + 1000.0 * thr if self.armed else 1000.0
        if self._motors is None:
            self._motors = self._motor_outputs()
        for n in self._motors:
            self.servos.set_direct(n, pwm)

    # -------------------------------------------------------------- modes
    def _enter_mode(self, name: str, t: float) -> None:
        prev = self.mode
        self.mode = name
        beh = self.profile.behaviour.get(name, P.HOLD)
        tr = self.vehicle.truth()
        if self.phase in ("takeoff", "takeoff_spool") and beh != P.TAKEOFF and name != prev:
            self.phase = "flying" if not tr.landed else ""
        if self.phase.startswith("rtl") or self.phase == "land":
            self.phase = "flying" if not tr.landed else ""
        if beh == P.GUIDED and name != prev and self._is_ap:
            self.guided = None      # GUIDED entry: hold where it is
        if beh == P.TAKEOFF and self.armed and tr.landed and self.phase not in ("takeoff", "takeoff_spool"):
            self._start_takeoff(PX4_TAKEOFF_ALT, t)
        if not tr.landed and self.phase == "":
            self.phase = "flying"

    def set_mode(self, name: str, t: float) -> int:
        """A mode change asked over MAVLink; returns the MAV_RESULT."""
        prof = self.profile
        if name not in prof.modes:
            return prof.refuse
        if name == self.mode:
            return M.MAV_RESULT_ACCEPTED
        if name in prof.needs_position and not self.origin:
            self._text(M.MAV_SEVERITY_WARNING, f"Mode change to {name} failed: requires position"
                       if self._is_ap else "Switching to mode is currently not possible")
            return prof.refuse
        if name == "OFFBOARD" and not self._offboard_stream_ok(t):
            self._text(M.MAV_SEVERITY_CRITICAL, "Switching to Offboard is currently not available")
            return prof.refuse
        self._enter_mode(name, t)
        return M.MAV_RESULT_ACCEPTED

    def _offboard_stream_ok(self, t: float) -> bool:
        ap = self.ap
        times = [s for s in self.sp_times if s >= t - ap.offboard_warmup_s - 0.5]
        if not times or t - times[-1] > 1.0 / ap.offboard_min_rate_hz:
            return False
        # Streamed for the warm-up, without a gap longer than the minimum rate allows.
        start = times[-1]
        for a, b in zip(reversed(times[:-1]), reversed(times)):
            if b - a > 1.0 / ap.offboard_min_rate_hz:
                break
            start = a
        return times[-1] - start >= 0.9 * ap.offboard_warmup_s

    # ------------------------------------------------------------- arming
    def _arm(self, t: float, force: bool) -> int:
        prof = self.profile
        if self.armed:
            return M.MAV_RESULT_ACCEPTED
        if not force:
            if not self.prearm_ok:
                if self._is_ap:
                    self._text(M.MAV_SEVERITY_CRITICAL, "PreArm: AHRS: waiting for home" if not self.origin
                               else "PreArm: Need Position Estimate")
                else:
                    self._text(M.MAV_SEVERITY_CRITICAL, "Preflight Fail: ekf2 missing data")
                return prof.refuse
            if self.mode not in prof.armable:
                self._text(M.MAV_SEVERITY_CRITICAL, "Arm: Mode not armable" if self._is_ap
                           else "Arming denied: not possible in this mode")
                return prof.refuse
        self.armed = True
        self.armed_s = t
        self.landed_s = None
        self.phase = ""
        tr = self.vehicle.truth()
        self.vehicle.inner.reset(tr.pos_ned, tr.yaw)
        if not self._is_ap:
            self._text(M.MAV_SEVERITY_INFO, "Armed by external command")
        return M.MAV_RESULT_ACCEPTED

    def _disarm(self, t: float, text: str = "") -> None:
        self.armed = False
        self.phase = ""
        self.guided = None
        if text:
            self._text(M.MAV_SEVERITY_INFO, text)

    def _start_takeoff(self, alt_rel: float, t: float) -> None:
        self.phase = "takeoff_spool"
        self.phase_s = t
        self.takeoff_alt = alt_rel
        self.guided = None

    # ----------------------------------------------------------- messages
    def handle(self, msg, now_s: float) -> list:
        """Replies to one decoded message (the caller advanced to ``now_s`` first)."""
        if now_s < self.rebooting_until:
            return []
        kind = msg.get_type()
        self._src = (msg.get_srcSystem(), msg.get_srcComponent())
        fn = _HANDLERS.get(kind)
        out = fn(self, msg, now_s) if fn is not None else []
        if self.outbox:
            out = out + self.outbox
            self.outbox = []
        return out

    def _for_me(self, target_system: int, target_component: int | None = None) -> bool:
        if target_system not in (0, self.sysid):
            return False
        return target_component in (None, 0, self.compid)

    def _on_command_long(self, m, t: float) -> list:
        if not self._for_me(m.target_system, m.target_component):
            return []
        p = (m.param1, m.param2, m.param3, m.param4, m.param5, m.param6, m.param7)
        return self._command(m.command, p, t)

    def _on_command_int(self, m, t: float) -> list:
        if not self._for_me(m.target_system, m.target_component):
            return []
        p = (m.param1, m.param2, m.param3, m.param4, float(m.x), float(m.y), float(m.z))
        return self._command(m.command, p, t, frame=m.frame)

    def _command(self, cmd: int, p: tuple, t: float, frame: int | None = None) -> list:
        out: list = []
        try:
            res = _COMMANDS.get(cmd, _cmd_unsupported)(self, p, t, out)
        except (ValueError, OverflowError):     # NaN/inf where an integer is needed
            res, out = M.MAV_RESULT_DENIED, []
        return [self._ack(cmd, res)] + out

    def _on_set_mode(self, m, t: float) -> list:
        if m.target_system not in (0, self.sysid):
            return []
        if not m.base_mode & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return [self._ack(M.MAVLINK_MSG_ID_SET_MODE if self._is_ap else M.MAV_CMD_DO_SET_MODE,
                              M.MAV_RESULT_UNSUPPORTED)]
        name = self.profile.mode_name(m.custom_mode)
        res = self.set_mode(name, t) if name else self.profile.refuse
        # ArduPilot acks SET_MODE with a COMMAND_ACK whose "command" is the message id (11).
        return [self._ack(M.MAVLINK_MSG_ID_SET_MODE if self._is_ap else M.MAV_CMD_DO_SET_MODE, res)]

    def _on_setpoint(self, m, t: float) -> list:
        if not self._for_me(m.target_system, m.target_component):
            return []
        self.sp_times.append(t)
        if len(self.sp_times) > 200:
            del self.sp_times[:100]
        tr = self.vehicle.truth()
        target = (parse_ardupilot if self._is_ap else parse_px4)(m, tr.pos_ned, tr.yaw)
        if self.profile.behaviour.get(self.mode) != P.GUIDED:
            if not self._is_ap and target is not None:
                self.guided = target         # PX4 keeps the latest for OFFBOARD entry
                self.last_sp_s = t
            return []                        # ArduPilot: ignored outside GUIDED
        if not self.armed or (tr.landed and self.phase not in ("flying",)) or \
                self.phase == "takeoff_spool":
            return []                        # on the ground: ignored until a take-off
        if target is None:
            return []
        if self.phase == "takeoff":
            self.phase = "flying"            # a new target ends the take-off (ArduPilot)
        self.guided = target
        self.last_sp_s = t
        return []

    def _on_param_request_list(self, m, t: float) -> list:
        if not self._for_me(m.target_system, m.target_component):
            return []
        return [self._param_value(i) for i in range(len(self.params.names))]

    def _on_param_request_read(self, m, t: float) -> list:
        if not self._for_me(m.target_system, m.target_component):
            return []
        names = self.params.names
        name = _param_id(m.param_id)
        if m.param_index >= 0:
            if m.param_index >= len(names):
                return []
            return [self._param_value(m.param_index)]
        if name not in names:
            return []                        # unknown: the real ones stay silent
        return [self._param_value(names.index(name))]

    def _on_param_set(self, m, t: float) -> list:
        if not self._for_me(m.target_system, m.target_component):
            return []
        name = _param_id(m.param_id)
        if name not in self.params.names:
            return []
        self._motors = None             # an output function may have changed
        try:
            cfg = self.params.set(name, float(m.param_value))
        except ConfigError as err:
            self._text(M.MAV_SEVERITY_WARNING, f"Param {name}: {err.problem}"[:50])
        else:
            self._apply_config(cfg)
        return [self._param_value(self.params.names.index(name))]

    def _apply_config(self, cfg: MockConfig) -> None:
        self.cfg = cfg
        self.ap = cfg.autopilot
        self.vehicle.set_params(cfg.dynamics)
        self.vehicle.wind.p = cfg.wind
        self.sensors.p = cfg.noise
        self.servos.p = cfg.servo

    def _param_value(self, index: int) -> object:
        name = self.params.names[index]
        return M.MAVLink_param_value_message(name.encode(), float(self.params.get(name)),
                                             self.params.param_type(name), len(self.params.names), index)

    def _on_request_data_stream(self, m, t: float) -> list:
        if not self._is_ap or not self._for_me(m.target_system, m.target_component):
            return []                        # PX4 does not implement it
        ids = DATA_STREAMS.get(m.req_stream_id)
        if m.req_stream_id == M.MAV_DATA_STREAM_ALL:
            ids = tuple(i for group in DATA_STREAMS.values() for i in group)
        for msg_id in ids or ():
            self.sched.set_rate(msg_id, m.req_message_rate if m.start_stop else 0.0, t)
        return []

    def _on_rc_override(self, m, t: float) -> list:
        """ArduPilot: outputs with SERVOn_FUNCTION = RCINk (50 + k) follow override channel k.

        This is ArduPilot's one-message way to move several servo outputs at
        once. 0 and 65535 leave a channel alone; the override lapses after
        RC_OVERRIDE_TIME (3 s) without a new message, and then the outputs
        fall back to their trim (1500 us: there is no RC receiver here).
        Channels 1-4 (sticks) are accepted but do not fly the vehicle. Like
        ArduPilot it obeys only the system id in SYSID_MYGCS (default 255):
        a companion sending as the vehicle's system id must set it.
        """
        if not self._is_ap or not self._for_me(m.target_system, m.target_component):
            return []
        if self._src[0] != int(self.params.get("SYSID_MYGCS")):
            return []                        # only from the GCS named by SYSID_MYGCS
        for k in range(1, 19):
            v = getattr(m, f"chan{k}_raw", 0)
            if v not in (0, 0xFFFF):
                self.rc_override[k] = float(v)
        self.rc_override_s = t
        self._apply_rc_passthrough(t)
        return []

    def _apply_rc_passthrough(self, t: float) -> None:
        lapsed = t - self.rc_override_s > RC_OVERRIDE_TIME_S
        for n in range(1, 17):
            fn = self.params.output_function(n)
            if 51 <= fn <= 66:
                k = fn - 50
                if lapsed or k not in self.rc_override:
                    if self.servos.target[n - 1] != 0.0:
                        self.servos.set(n, 1500.0)
                else:
                    self.servos.set(n, self.rc_override[k])

    def _on_mission_request_list(self, m, t: float) -> list:
        """No missions here: an empty list, so ground stations finish their download."""
        if not self._for_me(m.target_system, m.target_component):
            return []
        return [M.MAVLink_mission_count_message(self._src[0], self._src[1], 0,
                                                getattr(m, "mission_type", 0))]

    def _on_timesync(self, m, t: float) -> list:
        """Answer a TIMESYNC request (tc1 == 0) with our clock, as both autopilots do."""
        if m.tc1 != 0:
            return []
        return [M.MAVLink_timesync_message(int((t - self.boot_s) * 1e9), m.ts1)]

    # -------------------------------------------------------------- telemetry
    def _measured(self) -> VehicleTruth:
        return self.sensors.measure(self.vehicle.truth())

    def _base_mode(self) -> int:
        b = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | M.MAV_MODE_FLAG_STABILIZE_ENABLED
        beh = self.profile.behaviour.get(self.mode)
        if self._is_ap:
            b |= M.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
        if beh in (P.GUIDED, P.HOLD, P.LAND, P.RTL, P.TAKEOFF):
            b |= M.MAV_MODE_FLAG_GUIDED_ENABLED
        if self.armed:
            b |= M.MAV_MODE_FLAG_SAFETY_ARMED
        return b

    def landed_state(self) -> int:
        if not self.armed:
            return M.MAV_LANDED_STATE_ON_GROUND
        if self.phase in ("takeoff", "takeoff_spool"):
            return M.MAV_LANDED_STATE_TAKEOFF
        tr = self.vehicle.truth()
        if tr.landed:
            return M.MAV_LANDED_STATE_ON_GROUND
        beh = self.profile.behaviour.get(self.mode)
        if beh == P.LAND or self.phase == "land":
            return M.MAV_LANDED_STATE_LANDING
        return M.MAV_LANDED_STATE_IN_AIR

    def _build(self, msg_id: int, t: float):
        b = _BUILDERS.get(msg_id)
        return b(self, t) if b else None

    def _b_heartbeat(self, t):
        status = M.MAV_STATE_ACTIVE if self.armed else M.MAV_STATE_STANDBY
        return M.MAVLink_heartbeat_message(M.MAV_TYPE_QUADROTOR, self.profile.autopilot,
                                           self._base_mode(), self.profile.modes[self.mode], status, 3)

    def _b_sys_status(self, t):
        S = M
        sensors = (S.MAV_SYS_STATUS_SENSOR_3D_GYRO | S.MAV_SYS_STATUS_SENSOR_3D_ACCEL
                   | S.MAV_SYS_STATUS_SENSOR_3D_MAG | S.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
                   | S.MAV_SYS_STATUS_SENSOR_GPS | S.MAV_SYS_STATUS_AHRS
                   | S.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS | S.MAV_SYS_STATUS_SENSOR_BATTERY
                   | S.MAV_SYS_STATUS_PREARM_CHECK)
        health = sensors
        if not self.origin:
            health &= ~(S.MAV_SYS_STATUS_SENSOR_GPS | S.MAV_SYS_STATUS_AHRS)
        if not self.prearm_ok:
            health &= ~S.MAV_SYS_STATUS_PREARM_CHECK
        return M.MAVLink_sys_status_message(sensors, sensors, health, 150, 12600, 1200, 100,
                                            0, 0, 0, 0, 0, 0)

    def _b_system_time(self, t):
        return M.MAVLink_system_time_message(int((self.unix_epoch_s + t) * 1e6), self._time_boot_ms(t))

    def _b_attitude(self, t):
        tr = self._measured()
        r = tr.rates_frd
        return M.MAVLink_attitude_message(self._time_boot_ms(t), tr.roll, tr.pitch, tr.yaw, r[0], r[1], r[2])

    def _pos_source(self) -> VehicleTruth | None:
        if not self.origin:
            return None
        if self.estimate_fault == "stale" and self.frozen_pos is not None:
            return self.frozen_pos
        return self._measured()

    def _b_local_position(self, t):
        tr = self._pos_source()
        if tr is None:
            return None                     # no origin yet: not sent at all
        boot_ms = self._time_boot_ms(tr.t_s if self.estimate_fault == "stale" else t)
        if self.estimate_fault == "nan":
            nan = float("nan")
            return M.MAVLink_local_position_ned_message(boot_ms, nan, nan, nan, nan, nan, nan)
        p, v = tr.pos_ned, tr.vel_ned
        return M.MAVLink_local_position_ned_message(boot_ms, p[0], p[1], p[2], v[0], v[1], v[2])

    def _b_global_position(self, t):
        tr = self._pos_source()
        if tr is None:
            return None
        p, v = tr.pos_ned, tr.vel_ned
        if self.estimate_fault == "nan":
            p = v = (0.0, 0.0, 0.0)
        lat, lon, alt = ned_to_global(self.ap.home, p[0], p[1], p[2])
        hdg = int(round(math.degrees(tr.yaw) * 100.0)) % 36000
        clamp16 = (lambda x: max(-32768, min(32767, int(round(x * 100.0)))))
        return M.MAVLink_global_position_int_message(
            self._time_boot_ms(t), int(round(lat * 1e7)), int(round(lon * 1e7)),
            int(round(alt * 1000.0)), int(round((self.home_ned[2] - p[2]) * 1000.0)),
            clamp16(v[0]), clamp16(v[1]), clamp16(v[2]), hdg)

    def _b_gps_raw(self, t):
        lat, lon, alt = ned_to_global(self.ap.home, *self.vehicle.truth().pos_ned)
        fix = 3 if self.origin else 1
        return M.MAVLink_gps_raw_int_message(int((t - self.boot_s) * 1e6), fix, int(lat * 1e7),
                                             int(lon * 1e7), int(alt * 1000), 80, 120, 0, 65535,
                                             12 if self.origin else 0)

    def _b_servo_output(self, t):
        r = self.servos.raw()
        return M.MAVLink_servo_output_raw_message(int((t - self.boot_s) * 1e6) & 0xFFFFFFFF, 0, *r)

    def _b_position_target(self, t):
        g = self.guided
        if g is None or self.profile.behaviour.get(self.mode) != P.GUIDED:
            return None
        pos = g.pos_ned or (0.0, 0.0, 0.0)
        v, a = g.vel_ned, g.accel_ned
        return M.MAVLink_position_target_local_ned_message(
            self._time_boot_ms(t), M.MAV_FRAME_LOCAL_NED, g.type_mask, pos[0], pos[1], pos[2],
            v[0], v[1], v[2], a[0], a[1], a[2], g.yaw_ned or 0.0, g.yaw_rate_ned)

    def _b_home(self, t):
        if not self.origin:
            return None
        lat, lon, alt = ned_to_global(self.ap.home, *self.home_ned)
        return M.MAVLink_home_position_message(int(lat * 1e7), int(lon * 1e7), int(alt * 1000),
                                               self.home_ned[0], self.home_ned[1], self.home_ned[2],
                                               [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0,
                                               int((self.unix_epoch_s + t) * 1e6))

    def _b_ext_state(self, t):
        return M.MAVLink_extended_sys_state_message(M.MAV_VTOL_STATE_UNDEFINED, self.landed_state())

    def _b_vfr_hud(self, t):
        tr = self.vehicle.truth()
        gs = math.hypot(tr.vel_ned[0], tr.vel_ned[1])
        return M.MAVLink_vfr_hud_message(gs, gs, int(round(math.degrees(tr.yaw))) % 360,
                                         int(round(tr.thrust_ratio * 100)), -tr.pos_ned[2], -tr.vel_ned[2])

    def autopilot_version(self):
        caps = (M.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
                | M.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT | M.MAV_PROTOCOL_CAPABILITY_MISSION_INT)
        return M.MAVLink_autopilot_version_message(caps, 0x04070000, 0, 0, 0, [0] * 8, [0] * 8,
                                                   [0] * 8, 0x1209, 0x5740, 0x4D4F434B00000000 + self.sysid)


def _param_id(raw) -> str:
    if isinstance(raw, bytes):
        raw = raw.decode("ascii", "replace")
    return raw.split("\x00", 1)[0]


# --- commands ---------------------------------------------------------------
# Each returns a MAV_RESULT and may append extra messages to ``out``.

def _cmd_unsupported(ap: Autopilot, p, t, out) -> int:
    return M.MAV_RESULT_UNSUPPORTED


def _cmd_arm(ap: Autopilot, p, t, out) -> int:
    force = int(round(p[1])) == FORCE_MAGIC
    if p[0] >= 0.5:
        return ap._arm(t, force)
    if not ap.armed:
        return M.MAV_RESULT_ACCEPTED
    if not ap.vehicle.truth().landed and not force:
        ap._text(M.MAV_SEVERITY_CRITICAL, "Disarm: vehicle is flying" if ap._is_ap
                 else "Disarming denied: not landed")
        return ap.profile.refuse
    ap._disarm(t)
    return M.MAV_RESULT_ACCEPTED


def _cmd_do_set_mode(ap: Autopilot, p, t, out) -> int:
    if not int(p[0]) & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
        return M.MAV_RESULT_UNSUPPORTED
    if ap._is_ap:
        custom = int(p[1])
    else:
        custom = P.px4_custom_mode(int(p[1]), int(p[2]))
    name = ap.profile.mode_name(custom)
    return ap.set_mode(name, t) if name else ap.profile.refuse


def _cmd_takeoff(ap: Autopilot, p, t, out) -> int:
    tr = ap.vehicle.truth()
    if ap._is_ap:
        if ap.mode != "GUIDED" or not ap.armed or not tr.landed or \
                ap.phase in ("takeoff", "takeoff_spool"):
            return M.MAV_RESULT_FAILED
        alt = p[6] if math.isfinite(p[6]) else 0.0
        if alt <= 0.0:
            return M.MAV_RESULT_FAILED
        ap._start_takeoff(alt, t)
        return M.MAV_RESULT_ACCEPTED
    # PX4: param7 is AMSL; NaN means MIS_TAKEOFF_ALT above home.
    if not ap.armed or not tr.landed or not ap.origin:
        return M.MAV_RESULT_TEMPORARILY_REJECTED
    alt = p[6] - ap.ap.home[2] if math.isfinite(p[6]) else PX4_TAKEOFF_ALT
    if alt <= 0.0:
        return M.MAV_RESULT_DENIED
    ap.mode = "AUTO.TAKEOFF"
    ap._start_takeoff(alt, t)
    return M.MAV_RESULT_ACCEPTED


def _cmd_land(ap: Autopilot, p, t, out) -> int:
    return ap.set_mode(ap.profile.land_mode, t)


def _cmd_rtl(ap: Autopilot, p, t, out) -> int:
    return ap.set_mode(ap.profile.rtl_mode, t)


def _cmd_set_servo(ap: Autopilot, p, t, out) -> int:
    if not ap._is_ap:
        return M.MAV_RESULT_UNSUPPORTED           # PX4 has no DO_SET_SERVO
    n, pwm = int(round(p[0])), p[1]
    if not 1 <= n <= 16 or not math.isfinite(pwm) or not 0 <= pwm <= 65535:
        return M.MAV_RESULT_FAILED
    if ap.params.output_function(n) not in SERVO_FREE_FUNCTIONS:
        ap._text(M.MAV_SEVERITY_WARNING, f"Channel {n} is already in use")
        return M.MAV_RESULT_FAILED
    ap.servos.set(n, pwm)
    return M.MAV_RESULT_ACCEPTED


def _cmd_set_actuator(ap: Autopilot, p, t, out) -> int:
    if ap._is_ap:
        return M.MAV_RESULT_UNSUPPORTED
    index = int(round(p[6])) if math.isfinite(p[6]) else 0
    if index != 0:
        return M.MAV_RESULT_DENIED                # only the first set of six exists here
    vals = p[:6]
    if any(math.isfinite(v) and not -1.0 <= v <= 1.0 for v in vals):
        return M.MAV_RESULT_DENIED
    for out_n in range(1, 17):
        fn = ap.params.output_function(out_n)
        k = fn - PX4_ACTUATOR_SET_FUNCTION
        if 0 <= k < 6 and math.isfinite(vals[k]):
            ap.servos.set(out_n, 1500.0 + 500.0 * vals[k])
    return M.MAV_RESULT_ACCEPTED


def _cmd_set_interval(ap: Autopilot, p, t, out) -> int:
    msg_id, us = int(round(p[0])), p[1]
    if msg_id not in STREAMABLE:
        return M.MAV_RESULT_FAILED
    if us == 0:
        ap.sched.reset_default(msg_id, t)
    elif us < 0:
        ap.sched.set_interval(msg_id, 0.0, t)
    else:
        ap.sched.set_interval(msg_id, us * 1e-6, t)
    return M.MAV_RESULT_ACCEPTED


def _cmd_get_interval(ap: Autopilot, p, t, out) -> int:
    msg_id = int(round(p[0]))
    if not 0 <= msg_id <= 0xFFFF:
        return M.MAV_RESULT_DENIED
    out.append(M.MAVLink_message_interval_message(msg_id, ap.sched.interval_us(msg_id)))
    return M.MAV_RESULT_ACCEPTED


def _cmd_request_message(ap: Autopilot, p, t, out) -> int:
    msg_id = int(round(p[0]))
    if msg_id == M.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
        out.append(ap.autopilot_version())
        return M.MAV_RESULT_ACCEPTED
    m = ap._build(msg_id, t) if msg_id in STREAMABLE else None
    if m is None:
        return M.MAV_RESULT_FAILED
    out.append(m)
    return M.MAV_RESULT_ACCEPTED


def _cmd_capabilities(ap: Autopilot, p, t, out) -> int:
    out.append(ap.autopilot_version())
    return M.MAV_RESULT_ACCEPTED


def _cmd_reboot(ap: Autopilot, p, t, out) -> int:
    if int(round(p[0])) != 1:
        return M.MAV_RESULT_UNSUPPORTED
    if ap.armed:
        return M.MAV_RESULT_FAILED
    # The ack goes out first; the reboot happens at the next tick.
    ap._pending_reboot = True
    return M.MAV_RESULT_ACCEPTED


_COMMANDS = {
    M.MAV_CMD_COMPONENT_ARM_DISARM: _cmd_arm,
    M.MAV_CMD_DO_SET_MODE: _cmd_do_set_mode,
    M.MAV_CMD_NAV_TAKEOFF: _cmd_takeoff,
    M.MAV_CMD_NAV_LAND: _cmd_land,
    M.MAV_CMD_NAV_RETURN_TO_LAUNCH: _cmd_rtl,
    M.MAV_CMD_DO_SET_SERVO: _cmd_set_servo,
    M.MAV_CMD_DO_SET_ACTUATOR: _cmd_set_actuator,
    M.MAV_CMD_SET_MESSAGE_INTERVAL: _cmd_set_interval,
    M.MAV_CMD_GET_MESSAGE_INTERVAL: _cmd_get_interval,
    M.MAV_CMD_REQUEST_MESSAGE: _cmd_request_message,
    M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: _cmd_capabilities,
    M.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN: _cmd_reboot,
}

_HANDLERS = {
    "COMMAND_LONG": Autopilot._on_command_long,
    "COMMAND_INT": Autopilot._on_command_int,
    "SET_MODE": Autopilot._on_set_mode,
    "SET_POSITION_TARGET_LOCAL_NED": Autopilot._on_setpoint,
    "PARAM_REQUEST_LIST": Autopilot._on_param_request_list,
    "PARAM_REQUEST_READ": Autopilot._on_param_request_read,
    "PARAM_SET": Autopilot._on_param_set,
    "REQUEST_DATA_STREAM": Autopilot._on_request_data_stream,
    "MISSION_REQUEST_LIST": Autopilot._on_mission_request_list,
    "TIMESYNC": Autopilot._on_timesync,
    "RC_CHANNELS_OVERRIDE": Autopilot._on_rc_override,
}

_BUILDERS = {
    M.MAVLINK_MSG_ID_HEARTBEAT: Autopilot._b_heartbeat,
    M.MAVLINK_MSG_ID_SYS_STATUS: Autopilot._b_sys_status,
    M.MAVLINK_MSG_ID_SYSTEM_TIME: Autopilot._b_system_time,
    M.MAVLINK_MSG_ID_ATTITUDE: Autopilot._b_attitude,
    M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: Autopilot._b_local_position,
    M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: Autopilot._b_global_position,
    M.MAVLINK_MSG_ID_GPS_RAW_INT: Autopilot._b_gps_raw,
    M.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW: Autopilot._b_servo_output,
    M.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED: Autopilot._b_position_target,
    M.MAVLINK_MSG_ID_HOME_POSITION: Autopilot._b_home,
    M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: Autopilot._b_ext_state,
    M.MAVLINK_MSG_ID_VFR_HUD: Autopilot._b_vfr_hud,
}
