"""The control cycle: the same code in flight, against the mock and in tests.

Theory of operation. :meth:`Runner.step` is one cycle:

1. drain the link (non-blocking) and decode every message (bridge);
2. update what we know: the autopilot (:mod:`companion.vehicle`) and the
   state estimate (:mod:`companion.estimator`);
3. supervise: SIGINT/SIGTERM, heartbeat loss, telemetry loss or non-finite
   data for longer than the timeout, the pilot changing the mode, an
   unexpected disarm, the geofence. Each becomes an event, and the mission
   table (:mod:`companion.mission`) gives the next phase *before* anything
   is sent, so no setpoint leaves after the heartbeat that revoked control;
4. run the current phase's behaviour (one small method per phase), which
   returns an :class:`Output` (the setpoint or None, and maybe an event);
   the tracking behaviour calls the pure controller;
5. send: the setpoint, the arm commands that are due, our 1 Hz heartbeat;
6. log the cycle.

Nothing on this path raises for bad data: a missing or stale estimate
gives a zero-velocity hold carrying its reason, and becomes a failsafe only
when it lasts longer than ``failsafe.telemetry_timeout_s``.

Failsafe behaviour: zero velocity for a few cycles (so the vehicle is not
left on an old velocity even before the autopilot's own timeout), then the
configured action (land, RTL, or hold in place) once the autopilot is
reachable. After a heartbeat loss the estimate is discarded and the old
trajectory is never resumed. When the pilot took the mode away, nothing
more is sent at all: we do not fight the pilot.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from typing import Callable

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from companion import bridge, geofence, servo
from companion.bridge import Encoder, Setpoint
from companion.commands import CommandTracker
from companion.estimator import Estimator, VehicleState
from companion.config import Config
from companion.control import reference
from companion.mission import FLYING, MISSION, Event, Phase, Profile, next_phase, profile_for
from companion.rate import percentile
from companion.vehicle import VehicleView

NAN3 = (math.nan, math.nan, math.nan)
CMD_ARM = mavlink.MAV_CMD_COMPONENT_ARM_DISARM
CMD_MODE = mavlink.MAV_CMD_DO_SET_MODE
CMD_TAKEOFF = mavlink.MAV_CMD_NAV_TAKEOFF
#: Phases in which we send velocity setpoints (and so watch the mode).
COMMANDING = (Phase.GOTO_START, Phase.TRACK, Phase.HOLD)


@dataclass(frozen=True)
class Core:
    """The pure kinematic core as the runner uses it (injected, so tests can stub it)."""
    forward: Callable            # q -> h (ENU, m)
    control: Callable            # (q, h_d, hdot_d, dt) -> ControlOutput (.v, .h, .saturated)
    trajectory: object           # .at(t) -> (h_d, hdot_d), .duration_s, .shifted(offset)


@dataclass(frozen=True)
class Output:
    setpoint: Setpoint | None
    event: Event | None = None
    h_d: tuple = NAN3
    h: tuple = NAN3
    e: tuple = NAN3
    v: tuple = (math.nan,) * 7
    saturated: bool = False


@dataclass(frozen=True)
class FailsafeRecord:
    time_s: float
    reason: str
    phase: str


@dataclass
class Tally:
    """What the flight report needs, gathered as we go."""
    phases: list = field(default_factory=lambda: [Phase.CONNECT.value])
    failsafes: list = field(default_factory=list)
    errors_m: list = field(default_factory=list)       # |e| while tracking after settle
    final_error_m: float = math.nan
    tracked_to_end: bool = False
    setpoints_sent: int = 0
    setpoint_times: deque = field(default_factory=lambda: deque(maxlen=1 << 17))
    servo_commands: int = 0
    servo_refused: int = 0
    servo_mismatch_reports: int = 0
    notes: list = field(default_factory=list)          # (t, text) for the log / stderr
    timeout_param: dict = field(default_factory=dict)  # name, found, set
    track: deque = field(default_factory=lambda: deque(maxlen=1 << 17))  # (t, h_d, h, q, e)
    track_bytes: list = field(default_factory=list)   # t0, bytes0, t1, bytes1 of tracking


class Runner:
    def __init__(self, cfg: Config, core: Core, link, clock, *, table=MISSION,
                 logs=None, on_note: Callable | None = None, shift_trajectory: bool | None = None):
        self.cfg = cfg
        self.core = core
        self.link = link
        self.clock = clock
        self.table = table
        self.logs = logs
        self.on_note = on_note
        self.service = table is not MISSION
        self.shift_trajectory = cfg.mission.shift_to_start if shift_trajectory is None else shift_trajectory
        self.vehicle = VehicleView(cfg.link.target_system)
        self.estimator = Estimator(cfg.failsafe.telemetry_timeout_s)
        self.servos = servo.ServoScheduler(cfg.servos)
        self.commands = CommandTracker(cfg.failsafe.command_retry_s, max_attempts=5)
        self.profile: Profile | None = None
        self.encoder: Encoder | None = None
        self.phase = Phase.CONNECT
        self.phase_t0 = clock.now()
        self.pm: dict = {}                      # memory of the current phase
        self.q_arm = servo.clamp_posture(cfg.mission.arm_posture_rad, cfg.servos.joints)
        self.trajectory = core.trajectory
        self.tally = Tally()
        self.stop_reason = ""
        self.t_start = clock.now()
        self.last_cycle_t: float | None = None
        self.last_period_s = math.nan
        self.periods: deque = deque(maxlen=1 << 17)
        self.last_heartbeat_sent = -math.inf
        self.no_state_since: float | None = None
        self.hb_lost = False
        self.last_output = Output(None)
        self.setup = {"streams_t": -math.inf, "streams_tries": 0, "param": "read",
                      "param_t": -math.inf, "param_tries": 0}

    # --- public ---------------------------------------------------------------

    def clock_speedup_hint(self) -> float:
        """Clock seconds per wall second (progress printing is paced in wall time)."""
        s = getattr(self.clock, "speedup", 1.0)
        return s if math.isfinite(s) else 1.0

    @property
    def finished(self) -> bool:
        return self.phase is Phase.DONE

    def request_stop(self, reason: str) -> None:
        """From a signal handler: the next cycle stops motion (never blocks)."""
        if not self.stop_reason:
            self.stop_reason = reason

    def note(self, text: str) -> None:
        t = self.clock.now()
        self.tally.notes.append((t, text))
        if self.on_note is not None:
            self.on_note(t, text)

    def step(self) -> Output:
        now = self.clock.now()
        self._time_cycle(now)
        self._receive(now)
        est = self.estimator.estimate(now)
        for event, reason in self._supervise(now, est):
            self._apply(event, now, reason)
        out = self._behave(now, est)
        if out.event is not None:
            self._apply(out.event, now, out.setpoint.reason if out.setpoint else "")
        self._send(now, out, est)
        self._log(now, out)
        self.last_output = out
        return out

    # --- 1-2: receive -----------------------------------------------------------

    def _time_cycle(self, now: float) -> None:
        if self.last_cycle_t is not None:
            self.last_period_s = now - self.last_cycle_t
            self.periods.append(self.last_period_s)
        self.last_cycle_t = now

    def _receive(self, now: float) -> None:
        for msg, t in self.link.drain():
            record = bridge.decode(msg, t)
            if record is None:
                continue
            src = (msg.get_srcSystem(), msg.get_srcComponent())
            had_identity = self.vehicle.identity is not None
            if not self.vehicle.update(record, src):
                continue
            if not had_identity and self.vehicle.identity is not None:
                self._bind_autopilot()
            if isinstance(record, (bridge.LocalPosition, bridge.Attitude)):
                self.estimator.update(record)
            elif isinstance(record, bridge.CommandAck):
                self._on_ack(record)
            elif isinstance(record, bridge.StatusText) and record.severity <= 4:
                self.note(f"autopilot: {record.text}")
            elif isinstance(record, bridge.ServoOutputs):
                self._check_servos(record)

    def _bind_autopilot(self) -> None:
        ident = self.vehicle.identity
        self.profile = profile_for(self.cfg.profile.autopilot, ident.autopilot)
        self.link.set_source_system(ident.sysid)
        # pymavlink's wait_heartbeat leaves target_component 0: take it from the source.
        self.encoder = Encoder(ident.sysid, ident.compid, self.cfg.profile.setpoint_frame)
        self.note(f"autopilot sysid {ident.sysid} compid {ident.compid} autopilot {ident.autopilot}"
                  f" -> profile {self.profile.name if self.profile else 'unknown'}")

    def _on_ack(self, ack) -> None:
        if ack.command in (mavlink.MAV_CMD_DO_SET_SERVO, mavlink.MAV_CMD_DO_SET_ACTUATOR):
            if not ack.accepted:
                self.tally.servo_refused += 1
                if self.tally.servo_refused == 1:
                    self.note(f"arm command refused (result {ack.result}); check SERVOx_FUNCTION")
            return
        if ack.command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
            return
        self.commands.on_ack(ack.command, ack.result)

    def _check_servos(self, rec) -> None:
        if self.profile is None or self.profile.servo_command != "servo":
            return      # PX4 actuator-set indices are not output numbers
        bad = servo.mismatches(rec.pwm_us, self.servos.last_sent_pwm, self.cfg.servos.joints,
                               self.cfg.servos.check_tolerance_us)
        if bad and any(rec.t_s - self.servos.last_sent_t[j] > 0.5 for j in bad):
            self.tally.servo_mismatch_reports += 1
            if self.tally.servo_mismatch_reports == 1:
                self.note(f"SERVO_OUTPUT_RAW differs from the arm command on joints {bad}")

    # --- 3: supervise -----------------------------------------------------------

    def _supervise(self, now: float, est) -> list:
        events = []
        if self.stop_reason:
            events.append((Event.STOP if self.service else Event.FAILSAFE, self.stop_reason))
        hb_age = self.vehicle.heartbeat_age(now)
        if self.phase is not Phase.CONNECT and hb_age > self.cfg.failsafe.heartbeat_timeout_s:
            if not self.hb_lost:
                self.hb_lost = True
                self.estimator.reset()          # never fly on pre-loss data
                self.servos.force_resend()
                events.append((Event.FAILSAFE, f"autopilot heartbeat lost ({hb_age:.1f} s)"))
        elif self.hb_lost and hb_age < 1.0:
            self.hb_lost = False
            self.note("autopilot heartbeat back; not resuming the trajectory")
        if self.phase in COMMANDING or (self.service and self.phase is Phase.FAILSAFE):
            events += self._supervise_control(now, est)
        if self.phase in COMMANDING or self.phase is Phase.TAKEOFF:
            events += self._supervise_state(now, est)
        return events

    def _supervise_control(self, now: float, est) -> list:
        """Control handed to us (GUIDED/OFFBOARD, armed) and taken back."""
        mode = self.vehicle.mode()
        if mode is None or self.profile is None or self.profile.is_control_mode(mode):
            if self.phase is Phase.FAILSAFE or self.vehicle.armed():
                return []
            return [(Event.MODE_LOST if self.service else Event.FAILSAFE, "disarmed")]
        reason = f"mode changed to {mode} by the pilot or GCS"
        return [(Event.MODE_LOST if self.service else Event.FAILSAFE, reason)]

    def _supervise_state(self, now: float, est) -> list:
        if est.state is None:
            if self.no_state_since is None:
                self.no_state_since = now
            if now - self.no_state_since > self.cfg.failsafe.telemetry_timeout_s:
                return [(Event.FAILSAFE, f"telemetry: {est.reason}")]
            return []
        self.no_state_since = None
        h = self.core.forward(self._q(est.state))
        for what, point in (("vehicle", est.state.pos_enu), ("end effector", h)):
            why = geofence.outside(point, self.cfg.geofence)
            if why and self.phase is not Phase.TAKEOFF:
                return [(Event.FAILSAFE, f"geofence: {what} {why}")]
        return []

    def _apply(self, event: Event, now: float, reason: str = "") -> None:
        new = next_phase(self.table, self.phase, event)
        if new is self.phase:
            return
        old = self.phase
        self.phase, self.phase_t0, self.pm = new, now, {}
        self.tally.phases.append(new.value)
        self.note(f"{old.value} -> {new.value}" + (f" ({reason})" if reason else ""))
        if new is Phase.FAILSAFE or (event in (Event.FAILSAFE, Event.GIVE_UP, Event.STOP) and reason):
            self.tally.failsafes.append(FailsafeRecord(now, reason or event.value, old.value))
            self.pm["reason"] = reason
            self.pm["was_commanding"] = old in COMMANDING or old is Phase.FAILSAFE
        if new is Phase.TRACK:
            self._enter_track(now)
            self.tally.track_bytes = [now, self.link.stats.bytes_sent, now, self.link.stats.bytes_sent]
        elif old is Phase.TRACK and self.tally.track_bytes:
            self.tally.track_bytes[2:] = [now, self.link.stats.bytes_sent]

    # --- 4: behaviours ------------------------------------------------------------

    def _behave(self, now: float, est) -> Output:
        return getattr(self, f"_phase_{self.phase.value}")(now, est)

    def _in_phase(self, now: float) -> float:
        return now - self.phase_t0

    def _timed_out(self, now: float, limit: float) -> bool:
        return self._in_phase(now) > limit

    def _phase_connect(self, now, est) -> Output:
        if self.vehicle.identity is not None:
            if self.profile is None:
                return Output(None, Event.GIVE_UP)
            return Output(None, Event.HEARTBEAT)
        if self._timed_out(now, self.cfg.failsafe.healthy_timeout_s):
            self.note(f"no autopilot heartbeat ({self.link.last_error or 'nothing received'})")
            return Output(None, Event.GIVE_UP)
        return Output(None)

    def _phase_wait_healthy(self, now, est) -> Output:
        streams_ok = self._request_streams(now)
        param_done = self._setpoint_timeout_param(now)
        if est.state is not None and streams_ok and param_done:
            return Output(None, Event.HEALTHY)
        if self._timed_out(now, self.cfg.failsafe.healthy_timeout_s):
            self.note(f"vehicle not healthy: {est.reason or 'streams missing'}; "
                      f"{self.vehicle.last_prearm_text()}")
            return Output(None, Event.GIVE_UP)
        return Output(None)

    def _phase_set_mode(self, now, est) -> Output:
        p = self.profile
        if p.is_control_mode(self.vehicle.mode() or 0):
            return Output(self._zero("mode ok") if p.prestream_s else None, Event.MODE_OK)
        sp = self._zero(f"pre-stream for {p.control_mode_name}") if p.prestream_s else None
        if self._in_phase(now) >= p.prestream_s:
            self._command(now, CMD_MODE, p.set_mode_params(p.control_mode), retry_refused=True)
        if self._timed_out(now, self.cfg.failsafe.phase_timeout_s):
            return Output(None, Event.GIVE_UP)
        return Output(sp)

    def _phase_arm(self, now, est) -> Output:
        sp = self._zero("armed, on the ground") if self.profile.prestream_s else None
        if self.vehicle.armed():
            return Output(sp, Event.ARMED)
        fs = self.cfg.failsafe
        pm = self.pm
        pm.setdefault("attempts", 1)
        result = self.commands.result(CMD_ARM)
        p = self.commands.pending.get(CMD_ARM)
        if result is not None and result != mavlink.MAV_RESULT_ACCEPTED:
            if pm.get("noted") != pm["attempts"]:
                pm["noted"] = pm["attempts"]
                self.note(f"arming refused (result {result}, attempt {pm['attempts']}) "
                          f"{self.vehicle.last_prearm_text()}")
            if pm["attempts"] >= fs.arm_attempts:
                return Output(None, Event.GIVE_UP)
            if now - p.last_t >= fs.arm_retry_interval_s:
                self.commands.forget(CMD_ARM)
                pm["attempts"] += 1
        elif (result == mavlink.MAV_RESULT_ACCEPTED and now - p.last_t >= 3.0) or \
                self.commands.exhausted(CMD_ARM, now):
            self.commands.forget(CMD_ARM)       # accepted but never armed / never answered
            pm["attempts"] += 1
            if pm["attempts"] > fs.arm_attempts:
                return Output(None, Event.GIVE_UP)
        msg = self.commands.want(now, CMD_ARM, lambda: self.encoder.command_long(CMD_ARM, (1.0,)))
        if msg is not None:
            self.link.send(msg)
        return Output(sp)

    def _phase_takeoff(self, now, est) -> Output:
        """MAV_CMD_NAV_TAKEOFF on both autopilots. ArduCopter climbs in GUIDED (no
        velocity setpoint meanwhile: one would end the take-off); PX4 climbs in
        AUTO.TAKEOFF, ends in AUTO.LOITER, and OFFBOARD is taken back after a
        new pre-stream of setpoints."""
        m, p = self.cfg.mission, self.profile
        if self._timed_out(now, self.cfg.failsafe.phase_timeout_s):
            return Output(None, Event.GIVE_UP)
        self._arm_posture(now)
        reached = est.state is not None and est.state.pos_enu[2] >= m.takeoff_alt_m - m.takeoff_tolerance_m
        if reached:
            if p.is_control_mode(self.vehicle.mode() or 0):
                return Output(None, Event.AIRBORNE)
            t0 = self.pm.setdefault("restream_t", now)
            if now - t0 >= p.prestream_s:
                self._command(now, CMD_MODE, p.set_mode_params(p.control_mode), retry_refused=True)
            return Output(self._zero(f"pre-stream for {p.control_mode_name}"))
        if self.pm.get("restream_t") is not None:
            return Output(self._zero(f"pre-stream for {p.control_mode_name}"))
        if p.name == "px4":
            home = self.vehicle.home_amsl_m
            if home is None:
                return Output(None)             # PX4 wants AMSL: wait for GLOBAL_POSITION_INT
            params = (0, 0, 0, math.nan, math.nan, math.nan, home + m.takeoff_alt_m)
        else:
            params = (0, 0, 0, 0, 0, 0, m.takeoff_alt_m)
        self._command(now, CMD_TAKEOFF, params, retry_refused=True)
        return Output(None)

    def _phase_goto_start(self, now, est) -> Output:
        m = self.cfg.mission
        if est.state is None:
            return Output(self._zero(f"hold: {est.reason}"))
        self._arm_posture(now)
        q = self._q(est.state)
        h = self.core.forward(q)
        h_d = self.trajectory.at(0.0)[0]
        err = tuple(a - b for a, b in zip(h_d, h))
        dist = math.sqrt(sum(x * x for x in err))
        speed = math.sqrt(sum(x * x for x in est.state.vel_enu))
        if dist < m.goto_tolerance_m and speed < 0.1:
            if now - self.pm.setdefault("near_t", now) >= 0.5:
                return Output(self._zero("at start"), Event.AT_START, h_d, h, err)
        else:
            self.pm.pop("near_t", None)
        if self._timed_out(now, self.cfg.failsafe.phase_timeout_s):
            return Output(self._zero("go-to-start timed out"), Event.GIVE_UP, h_d, h, err)
        gain = m.goto_gain * min(1.0, m.goto_speed_mps / max(m.goto_gain * dist, 1e-9))
        vel = tuple(gain * x for x in err)
        return Output(Setpoint.from_enu(vel, 0.0, est.state.yaw_enu, "goto start"), None, h_d, h, err)

    def _enter_track(self, now: float) -> None:
        self.pm["t0"] = now
        if self.shift_trajectory or self.service:
            est = self.estimator.estimate(now)
            if est.state is not None:
                h = self.core.forward(self._q(est.state))
                start = self.core.trajectory.at(0.0)[0]
                self.trajectory = self.core.trajectory.shifted(tuple(a - b for a, b in zip(h, start)))

    def _track_duration(self) -> float:
        return self.cfg.mission.duration_s or self.trajectory.duration_s

    def _phase_track(self, now, est) -> Output:
        m = self.cfg.mission
        t = now - self.pm["t0"]
        if t >= self._track_duration():
            self.tally.tracked_to_end = True
            return Output(self._zero("trajectory done"), Event.TRACK_DONE)
        if est.state is None:
            return Output(self._zero(f"hold: {est.reason}"))
        dt = self._dt()
        q = self._q(est.state)
        # Lead compensation (gains.t_lead_s) is in the feedforward only: the
        # error is always against h_d(t).
        h_ref, hdot_c = reference(self.trajectory, t, self.cfg.gains.t_lead_s)
        out = self.core.control(q, h_ref, hdot_c, dt)
        v = tuple(float(x) for x in out.v)
        h = tuple(float(x) for x in out.h)
        if not all(math.isfinite(x) for x in v + h):
            return Output(self._zero("hold: controller output not finite"))
        e = tuple(a - b for a, b in zip(h_ref, h))
        err = math.sqrt(sum(x * x for x in e))
        if t >= m.settle_s:
            self.tally.errors_m.append(err)
        self.tally.final_error_m = err
        self.tally.track.append((t, h_ref, h, q, e))
        self.q_arm = servo.integrate(self.q_arm, v[4:7], dt, self.cfg.servos.joints)
        return Output(Setpoint(v[0:3], v[3], "track"), None, h_ref, h, e, v, bool(out.saturated))

    def _phase_hold(self, now, est) -> Output:
        if not self.service and self._in_phase(now) >= self.cfg.mission.hold_s:
            return Output(self._zero("hold done"), Event.HOLD_DONE)
        return Output(self._zero("hold"))

    def _phase_land(self, now, est) -> Output:
        if self._landed(now):
            return Output(None, Event.LANDED)
        action = "rtl" if self.cfg.mission.end_action == "rtl" else "land"
        self._command(now, CMD_MODE, self.profile.set_mode_params(self.profile.modes[action]),
                      retry_refused=True)
        if self._timed_out(now, self.cfg.failsafe.phase_timeout_s * 2):
            return Output(None, Event.GIVE_UP)
        return Output(None)

    def _phase_failsafe(self, now, est) -> Output:
        pm = self.pm
        reason = pm.get("reason", "")
        if self.service:
            # Stop motion, then wait for the pilot to take control back (MODE_LOST).
            left = pm.setdefault("zero_left", self.cfg.failsafe.zero_velocity_cycles)
            if left > 0 and pm.get("was_commanding"):
                pm["zero_left"] = left - 1
                return Output(self._zero(f"failsafe: {reason}"))
            return Output(None)
        if self._landed(now) and not self.hb_lost:
            return Output(None, Event.LANDED)
        if self._timed_out(now, self.cfg.failsafe.phase_timeout_s * 3):
            return Output(None, Event.GIVE_UP)
        if reason.startswith("mode changed"):
            return Output(None)                 # the pilot has it: send nothing
        left = pm.setdefault("zero_left", self.cfg.failsafe.zero_velocity_cycles
                             if pm.get("was_commanding") else 0)
        if left > 0:
            pm["zero_left"] = left - 1
            return Output(self._zero(f"failsafe: {reason}"))
        if self.hb_lost or self.profile is None:
            return Output(None)
        action = self.cfg.failsafe.action
        if action == "hold" and self._in_phase(now) < self.cfg.failsafe.phase_timeout_s \
                and self.profile.is_control_mode(self.vehicle.mode() or 0):
            return Output(self._zero(f"failsafe hold: {reason}"))
        if self.vehicle.armed():
            mode = self.profile.modes["rtl" if action == "rtl" else "land"]
            if (self.vehicle.mode() or 0) != mode:
                self._command(now, CMD_MODE, self.profile.set_mode_params(mode), retry_refused=True)
        return Output(None)

    def _phase_idle(self, now, est) -> Output:
        """Service: wait for the pilot to switch *to* GUIDED/OFFBOARD (an edge, so a
        restarted service does not grab a vehicle that was left in GUIDED) with
        the vehicle armed and in the air (never fight a take-off)."""
        mode = self.vehicle.mode()
        in_control = self.profile is not None and mode is not None and self.profile.is_control_mode(mode)
        if not in_control:
            self.pm["seen_other_mode"] = True
            return Output(None)
        if self.pm.get("seen_other_mode") and self.vehicle.armed() and self.vehicle.in_air() \
                and est.state is not None and not self.hb_lost:
            return Output(None, Event.MODE_GAINED)
        return Output(None)

    def _phase_done(self, now, est) -> Output:
        if self.pm.get("was_commanding") and not self.pm.get("zero_sent"):
            self.pm["zero_sent"] = True
            return Output(self._zero(f"stopping: {self.pm.get('reason', '')}"))
        return Output(None)

    # --- helpers of the behaviours ------------------------------------------------

    def _q(self, s: VehicleState) -> tuple:
        return (*s.pos_enu, s.yaw_enu, *self.q_arm)

    def _dt(self) -> float:
        period = 1.0 / self.cfg.rate.control_hz
        p = self.last_period_s
        return period if not math.isfinite(p) else min(max(p, 0.5 * period), 2.0 * period)

    def _zero(self, reason: str) -> Setpoint:
        return Setpoint.zero(reason)

    def _landed(self, now: float) -> bool:
        if self.vehicle.heartbeat is None or self.vehicle.heartbeat_age(now) > 1.0:
            return False
        return not self.vehicle.armed()

    def _arm_posture(self, now: float) -> None:
        self.q_arm = servo.clamp_posture(self.cfg.mission.arm_posture_rad, self.cfg.servos.joints)

    def _command(self, now: float, command: int, params, retry_refused: bool = False) -> None:
        """Send ``command`` until acknowledged; resend a refused one after the retry period."""
        if retry_refused:
            result = self.commands.result(command)
            p = self.commands.pending.get(command)
            if result not in (None, mavlink.MAV_RESULT_ACCEPTED) and now - p.last_t >= \
                    self.cfg.failsafe.command_retry_s:
                self.commands.forget(command)
            elif result == mavlink.MAV_RESULT_ACCEPTED and now - p.last_t >= \
                    2 * self.cfg.failsafe.command_retry_s:
                self.commands.forget(command)   # accepted but not effective yet: ask again
            elif self.commands.exhausted(command, now):
                self.commands.forget(command)
        msg = self.commands.want(now, command, lambda: self.encoder.command_long(command, params),
                                 tag=tuple(params))
        if msg is not None:
            self.link.send(msg)

    def _request_streams(self, now: float) -> bool:
        """Ask for the telemetry with SET_MESSAGE_INTERVAL until it arrives at rate."""
        r = self.cfg.rate
        ok = (self.vehicle.position_rate_hz(now) >= 0.5 * r.telemetry_hz
              and self.vehicle.attitude_rate_hz(now) >= 0.5 * r.telemetry_hz)
        if ok:
            return True
        if now - self.setup["streams_t"] >= 2.0:
            self.setup["streams_t"] = now
            self.setup["streams_tries"] += 1
            wanted = {"LOCAL_POSITION_NED": r.telemetry_hz, "ATTITUDE": r.telemetry_hz,
                      "EXTENDED_SYS_STATE": 2.0, "GLOBAL_POSITION_INT": 2.0}
            if r.servo_output_hz > 0:
                wanted["SERVO_OUTPUT_RAW"] = r.servo_output_hz
            for name, hz in wanted.items():
                self.link.send(self.encoder.set_message_interval(bridge.MSG_IDS[name], hz))
        return False

    def _setpoint_timeout_param(self, now: float) -> bool:
        """Read GUID_TIMEOUT / COM_OF_LOSS_T, shorten it if configured; True when settled."""
        s, fs = self.setup, self.cfg.failsafe
        name = self.profile.timeout_param
        if s["param"] == "done":
            return True
        value = self.vehicle.params.get(name)
        tp = self.tally.timeout_param
        tp.setdefault("name", name)
        if value is not None and "found" not in tp:
            tp["found"] = value
            self.note(f"{name} is {value:g} s")
        if value is not None and (not fs.set_setpoint_timeout or
                                  abs(value - fs.setpoint_timeout_s) < 1e-3):
            if fs.set_setpoint_timeout:
                tp["set"] = value
                if abs(tp["found"] - value) > 1e-3:
                    self.note(f"{name} set to {value:g} s")
            s["param"] = "done"
            return True
        if s["param_tries"] >= 5 and now - s["param_t"] >= 1.0:
            self.note(f"could not {'set' if value is not None else 'read'} {name}; continuing")
            s["param"] = "done"
            return True
        if now - s["param_t"] >= 1.0:
            s["param_t"], s["param_tries"] = now, s["param_tries"] + 1
            if value is None:
                self.link.send(self.encoder.param_request(name))
            else:
                self.link.send(self.encoder.param_set(name, fs.setpoint_timeout_s))
        return False

    # --- 5: send ---------------------------------------------------------------------

    def _send(self, now: float, out: Output, est) -> None:
        if self.encoder is None:
            # A UDP autopilot (or a router) may wait to hear from us first:
            # heartbeat as system link.target_system (or 1) until we know it.
            if self.phase is Phase.CONNECT:
                self.link.set_source_system(self.cfg.link.target_system or 1)
                self._send_heartbeat(now)
            return
        sp = out.setpoint
        # After a heartbeat loss only zero velocity may leave (it is always safe).
        if sp is not None and (not self.hb_lost or sp.vel_flu == (0.0, 0.0, 0.0)):
            yaw = est.state.yaw_enu if est.state is not None else math.nan
            if est.state is None:
                sp = Setpoint.zero(sp.reason)
            self.link.send(self.encoder.setpoint(sp, yaw, int(now * 1000)))
            self.tally.setpoints_sent += 1
            self.tally.setpoint_times.append(now)
        if self.phase in (Phase.TAKEOFF,) + COMMANDING and not self.hb_lost:
            self._send_arm(now)
        self._send_heartbeat(now)

    def _send_arm(self, now: float) -> None:
        due = self.servos.due(now, self.q_arm)
        if not due:
            return
        if self.profile.servo_command == "actuator":
            values = [math.nan] * 6             # NaN: leave that actuator as it is
            for j, cal in enumerate(self.cfg.servos.joints):
                if 1 <= cal.channel <= 6:
                    values[cal.channel - 1] = servo.actuator_value(servo.pwm_for(self.q_arm[j], cal))
            self.link.send(self.encoder.command_long(mavlink.MAV_CMD_DO_SET_ACTUATOR, (*values, 0)))
            self.tally.servo_commands += 1
            return
        for cmd in due:
            self.link.send(self.encoder.command_long(mavlink.MAV_CMD_DO_SET_SERVO,
                                                     (cmd.channel, cmd.pwm_us)))
            self.tally.servo_commands += 1

    def _send_heartbeat(self, now: float) -> None:
        # Only while the loop is healthy: this is called from a completed cycle,
        # and not when the cycle ran more than 5 periods late.
        period = 1.0 / self.cfg.rate.control_hz
        if math.isfinite(self.last_period_s) and self.last_period_s > 5 * period:
            return
        if now - self.last_heartbeat_sent >= 1.0 / self.cfg.link.heartbeat_hz:
            self.last_heartbeat_sent = now
            self.link.send(bridge.heartbeat_message())

    # --- 6: log ------------------------------------------------------------------------

    def _log(self, now: float, out: Output) -> None:
        if self.logs is None:
            return
        reason = out.setpoint.reason if out.setpoint is not None else ""
        self.logs.row(now - self.t_start, self.phase.value, out.h_d, out.h, out.e, out.v,
                      self.q_arm, out.saturated, self.last_period_s, reason)

    # --- report --------------------------------------------------------------------------

    def _tracking_rate(self) -> float | None:
        tb = self.tally.track_bytes
        if not tb or tb[2] <= tb[0]:
            return None
        return (tb[3] - tb[1]) / (tb[2] - tb[0])

    def summary(self) -> dict:
        errs = self.tally.errors_m
        elapsed = max(self.clock.now() - self.t_start, 1e-9)
        landed = self.phase is Phase.DONE and self._landed(self.clock.now())
        periods = self.periods
        return {
            "rms_error_m": math.sqrt(sum(e * e for e in errs) / len(errs)) if errs else None,
            "max_error_m": max(errs) if errs else None,
            "final_error_m": self.tally.final_error_m if math.isfinite(self.tally.final_error_m) else None,
            "phases": self.tally.phases,
            "landed": landed,
            "completed": self.tally.tracked_to_end and "land" in self.tally.phases
                         and not self.tally.failsafes,
            "failsafes": [{"time": round(f.time_s - self.t_start, 3), "reason": f.reason,
                           "phase": f.phase} for f in self.tally.failsafes],
            "period_p50_ms": percentile(periods, 50) * 1e3 if periods else None,
            "period_p99_ms": percentile(periods, 99) * 1e3 if periods else None,
            "bytes_per_s_sent": self.link.stats.bytes_sent / elapsed,
            "bytes_per_s_tracking": self._tracking_rate(),
            "bytes_sent": self.link.stats.bytes_sent,
            "msgs_sent": self.link.stats.msgs_sent,
            "setpoints_sent": self.tally.setpoints_sent,
            "servo_commands": self.tally.servo_commands,
            "servo_refused": self.tally.servo_refused,
            "timeout_param": self.tally.timeout_param,
            "elapsed_s": elapsed,
        }
