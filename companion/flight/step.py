"""The control cycle as one pure step: ``FlightCore.step(now, inbox) -> Step``.

No socket, clock, logger or link in here: the runtime shell
(:class:`companion.runtime.loop.FlightLoop`) reads the link, decodes, calls
the step with the time and the decoded records, encodes and sends the
outbox, writes the cycle's record to its sinks. One step:

1. take the inbox: what we know about the autopilot
   (:mod:`companion.flight.vehicle`) and the state estimate
   (:mod:`companion.flight.estimator`), acks for the command tracker, the
   autopilot's warnings, the arm outputs it reports, link changes, a stop
   asked for by a signal;
2. supervise (:mod:`companion.flight.supervisor`): each finding is an
   event, and the mission table (:mod:`companion.flight.mission`) gives the
   next phase *before* anything is sent, so no setpoint leaves after the
   heartbeat that revoked control;
3. run the current phase's behaviour (:mod:`companion.flight.phases`), a
   decision: the setpoint or none, maybe an event, commands wanted;
4. the outbox: the behaviour's messages, the setpoint, the arm commands
   that are due, our heartbeat; and the cycle's :class:`CycleLog`.

Nothing on this path raises for bad data: a missing or stale estimate
gives a zero-velocity hold carrying its reason, and becomes a failsafe only
when it lasts longer than ``failsafe.telemetry_timeout_s``.

Failsafe behaviour: zero velocity for a few cycles (so the vehicle is not
left on an old velocity even before the autopilot's own timeout), then the
configured action (land, RTL, or hold in place) once the autopilot is
reachable. After a heartbeat loss or a reboot the estimate is discarded and
the old trajectory is never resumed. When the pilot took the mode away (or,
while taking off, landing or in a failsafe, chose any mode we did not ask
for), nothing more is sent at all for the rest of the run (``yielded``): we
do not fight the pilot. SIGTERM stops at once (one zero-velocity setpoint,
the autopilot holds); SIGINT in ``amm fly`` is a failsafe with its action.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

from companion.flight import ident, servo
from companion.flight.commands import CommandTracker
from companion.flight.drift import VelocityBias
from companion.flight.estimator import Estimator
from companion.flight.intents import Command, CycleLog
from companion.flight.mission import (COMMANDING, MISSION, SERVICE, Event, FailsafeKind, Phase, Reason,
                                      next_phase)
from companion.flight.memory import StopMemory, new_memory
from companion.flight.phases import BEHAVIOURS, Ctx, Forget, Output
from companion.flight.preflight import Setup
from companion.flight.inbox import InboxMixin
from companion.flight.outbox import OutboxMixin
from companion.flight.supervisor import Supervisor
from companion.flight.tally import CycleTiming, FailsafeRecord, Tally
from companion.flight.truth import Truth, end_effector_error
from companion.flight.vehicle import VehicleView


#: The service's phases in which it can act (``FlightCore.ready``).
READY_PHASES = (Phase.IDLE, Phase.TRACK, Phase.HOLD, Phase.FAILSAFE)


@dataclass(frozen=True)
class Core:
    """The pure kinematic core as the flight step uses it (injected, so tests can stub it)."""
    forward: Callable            # q -> h (ENU, m)
    control: Callable            # (q, h_d, hdot_d, dt) -> ControlOutput (.v, .h, .saturated)
    trajectory: object           # .at(t) -> (h_d, hdot_d), .accel(t), .duration_s, .shifted(offset)
    accel: Callable | None = None  # (q, hddot_d) -> the vehicle's FLU acceleration feedforward


@dataclass(slots=True)
class Step:
    """One step's result: what to send (in order), the cycle's record, what changed."""
    outbox: list
    log: CycleLog
    output: Output
    notes: list                  # (t, text) noted in this step
    transitions: list            # (old, new) phases, in order


class FlightCore(InboxMixin, OutboxMixin):
    """The flight decisions; ``service`` flies ``amm serve``'s table instead of the mission's."""

    def __init__(self, cfg, core: Core, *, service: bool = False, t0: float = 0.0,
                 shift_trajectory: bool | None = None) -> None:
        fs = cfg.failsafe
        self.cfg, self.core, self.service = cfg, core, service
        self.table = SERVICE if service else MISSION
        self.shift_trajectory = cfg.mission.shift_to_start if shift_trajectory is None else shift_trajectory
        self.vehicle = VehicleView(cfg.link.target_system, cfg.link.source_component,
                                   reboot_gap_s=fs.reboot_gap_s, reboot_min_alt_m=fs.reboot_min_alt_m,
                                   time_jump_s=fs.time_jump_s)
        vb = cfg.gains.velocity_bias
        self.estimator = Estimator(fs.telemetry_timeout_s,
                                   bias=VelocityBias(vb.omega, max_mps=vb.max_mps) if vb.enabled else None)
        self.servos = servo.ServoScheduler(cfg.servos)
        self.commands = CommandTracker(fs.command_retry_s, max_attempts=fs.command_attempts,
                                       effect_periods=fs.command_effect_periods)
        self.supervisor = Supervisor(cfg, service, self.vehicle, self.estimator, self.servos, core.forward)
        self.profile = None
        self.bound = False                      # the autopilot is known and addressed
        self.phase, self.phase_t0, self.memory = Phase.CONNECT, t0, new_memory(Phase.CONNECT)
        # q_target: the joint target the law's rates are integrated into (what gets sent);
        # q_arm: the arm's state (sent / reported PWM, servo.ArmState): h, e and the tally use it.
        self.q_target = servo.clamp_posture(cfg.mission.arm_posture_rad, cfg.servos.joints)
        self.arm = servo.ArmState(cfg.servos.joints, fs.telemetry_timeout_s, cfg.servos.lag_s)
        self.truth = Truth(fs.telemetry_timeout_s)      # SITL's true pose: scoring only
        self.q_arm = self.q_target
        self.follow = servo.FollowWatch(cfg.servos, t0)  # a feedback bus: is each joint following?
        self.arm_engaged = False                # a feedback bus: commanded since the last safe action
        self.feedback_bus = cfg.servos.feedback  # the bus takes angles and reports positions
        self.trajectory = core.trajectory
        self.tally, self.timing, self.setup = Tally(), CycleTiming(), Setup()
        self.tally.timeout_param = self.setup.timeout_param
        self.ident = ident.LagIdentifier(1.0 / cfg.rate.control_hz)   # the inner loop's lag, fitted
        self.identified: dict | None = None                             # at the end of tracking
        self.t_start = t0
        self.last_heartbeat_sent = -math.inf
        self.link_error = ""
        self.link_url = ""                      # where the link goes, for the words of a wait (the shell's)
        self._out: list = []
        self._notes: list = []
        self._transitions: list = []

    # --- state others read ------------------------------------------------------

    @property
    def finished(self) -> bool:
        return self.phase is Phase.DONE

    @property
    def ready(self) -> bool:
        """The service can act: set up, the autopilot heard, waiting for or flying a hand-over
        (systemd's WATCHDOG=1 is sent only then)."""
        return self.service and not self.hb_lost and self.phase in READY_PHASES

    # the supervisor's record: the heartbeat lost, the pilot took control (why), a stop asked (why)
    hb_lost = property(lambda self: self.supervisor.s.hb_lost)
    yielded = property(lambda self: self.supervisor.s.yielded)
    stop_reason = property(lambda self: self.supervisor.s.stop_reason)

    def in_phase(self, now: float) -> float:
        return now - self.phase_t0

    def q_of(self, s) -> tuple:
        return (*s.pos_enu, s.yaw_enu, *self.q_arm)

    def landed(self, now: float) -> bool:
        return self._ctx().landed(now)

    def identify(self, now: float) -> tuple[dict | None, list]:
        """Fit the inner loop's lag from what was fed (once; tens of milliseconds per
        excited axis: called by the shell after the flight loop, never inside a cycle).
        The fits, and the notes this call made (``(t, text)``; none after the first)."""
        if self.identified is not None or not self.ident.fed:
            return self.identified, []
        self.identified = self.ident.estimate()
        text = ident.describe(self.identified, self.ident.why)
        self.note(now, text)
        return self.identified, [(now, text)]

    def note(self, now: float, text: str) -> None:
        self.tally.notes.append((now, text))
        self._notes.append((now, text))

    # --- the step -----------------------------------------------------------------

    def step(self, now: float, inbox) -> Step:
        self._out, self._notes, self._transitions = [], [], []
        self.timing.tick(now)
        for item in inbox:
            self._take(item, now)
        self.q_arm = self.arm.angles(now, self.q_target)
        est = self.estimator.estimate(now)
        sup_notes: list = []
        events = self.supervisor.check(now, self.phase, est, self.profile, self.q_arm, sup_notes)
        for text in sup_notes:
            self.note(now, text)
        events += self._watch_arm(now)
        failsafes = len(self.tally.failsafes)
        for event, reason in events:
            if event is None:
                self.record_failsafe(now, reason)
        for event, reason in events:
            if event is not None:
                self._apply(event, now, reason)
        out = BEHAVIOURS[self.phase](self._ctx(), self.memory, now, est)
        self._take_output(out, now)
        if out.event is not None:
            kind = FailsafeKind.GAVE_UP if out.event is Event.GIVE_UP else FailsafeKind.NONE
            self._apply(out.event, now, Reason(kind, out.setpoint.reason if out.setpoint else ""))
        self._safe_arm(failsafes)
        self._send(now, out, est)
        reason = out.setpoint.reason if out.setpoint is not None else ""
        log = CycleLog(now - self.t_start, self.phase.value, out.h_d, out.h, out.e, out.v, self.q_arm,
                       out.saturated, self.timing.last_period_s, reason, self.q_target)
        return Step(self._out, log, out, self._notes, self._transitions)

    def _ctx(self) -> Ctx:
        return Ctx(self.cfg, self.vehicle, self.profile, self.commands, self.core, self.trajectory,
                   self.q_arm, self.service, self.hb_lost, self.phase_t0, self.timing.last_period_s,
                   self.setup, self.link_error, self.q_target, self.link_url)

    # --- 2-3: phases -------------------------------------------------------------------

    def record_failsafe(self, now: float, reason: Reason) -> None:
        """A failsafe event that does not change the phase (already stopping)."""
        self.tally.failsafes.append(FailsafeRecord(now, reason.text, self.phase.value, reason.kind))
        self.note(now, f"{self.phase.value}: {reason.text}")

    def _apply(self, event: Event, now: float, reason: Reason) -> None:
        new = next_phase(self.table, self.phase, event)
        if new is self.phase:
            if event is Event.FAILSAFE and (reason.autopilot_gone or reason.kind is FailsafeKind.MODE_CHANGED):
                # lost / rebooted / the pilot took over: reported even while already stopping
                self.record_failsafe(now, reason)
            return
        old = self.phase
        self.phase, self.phase_t0, self.memory = new, now, new_memory(new)
        self.tally.phases.append(new.value)
        self._transitions.append((old, new))
        if event is Event.LANDED:
            self.tally.landed_at = now      # latched: a heartbeat lost after this does not unland us
        self.note(now, f"{old.value} -> {new.value}" + (f" ({reason.text})" if reason.text else ""))
        if new is Phase.FAILSAFE or (event in (Event.FAILSAFE, Event.GIVE_UP, Event.STOP) and reason.text):
            self.tally.failsafes.append(FailsafeRecord(now, reason.text or event.value, old.value,
                                                       reason.kind))
            if isinstance(self.memory, StopMemory):
                self.memory.reason = reason
                self.memory.was_commanding = old in COMMANDING or old is Phase.FAILSAFE
        if new is Phase.TRACK:
            self._enter_track(now)
        elif new is Phase.CONNECT:
            self._forget_setup()

    def _enter_track(self, now: float) -> None:
        self.memory.t0 = now
        if self.shift_trajectory or self.service:
            est = self.estimator.estimate(now)
            if est.state is not None:
                h = self.core.forward(self.q_of(est.state))
                start = self.core.trajectory.at(0.0)[0]
                self.trajectory = self.core.trajectory.shifted(tuple(a - b for a, b in zip(h, start)))

    def _take_output(self, out: Output, now: float) -> None:
        for text in out.notes:
            self.note(now, text)
        self._out.extend(out.sends)
        for c in out.commands:
            if isinstance(c, Forget):
                self.commands.forget(c.kind)
            else:
                self._command(now, c)
        if out.q_arm is not None:
            self.q_target = out.q_arm
        s = out.sample
        if s is not None:
            if s.scored:
                self.tally.errors_m.append(s.error_m)
                self.tally.saturated_scored += out.saturated
                true = self.truth.state(now)
                if true is not None:     # the same sample from the simulator's true pose
                    self.tally.true_errors_m.append(end_effector_error(self.core.forward, true,
                                                                       self.q_arm, s.h_d))
            self.tally.final_error_m, self.tally.last_h_d = s.error_m, s.h_d
            self.tally.track.append((s.t_s, s.h_d, s.h, s.q, s.e))
        if out.tracked_to_end:
            self.tally.tracked_to_end = True

    def _command(self, now: float, want) -> None:
        self.supervisor.s.our_modes.update(want.claims)
        if self.yielded:
            return                      # the pilot has the vehicle: no commands at all
        make = (lambda: Command(want.kind, want.params))
        tag = tuple(want.params)
        tracker = self.commands
        intent = tracker.want_until_effective(now, want.kind, make, tag) if want.until_effective \
            else tracker.want(now, want.kind, make, tag)
        if intent is not None:
            self._out.append(intent)
