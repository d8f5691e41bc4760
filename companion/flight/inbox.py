"""Step 1 of the flight step: taking the inbox (pure; a mixin of FlightCore).

Decoded records update the autopilot view and the estimate; the first
autopilot heartbeat binds the profile and addresses it (an
:class:`~companion.flight.intents.Address` in the outbox); acks go to the
command tracker (arm-output acks only to counters); the autopilot's
warnings and arm-output mismatches become notes; a feedback bus's joint
angles (:class:`~companion.flight.intents.JointFeedback`) become the arm's
state and the follow watch's input; link changes, a
signal's stop request and the shell's overload episodes are recorded (a
telemetry failsafe during an overload episode is an overload failsafe).
"""

from __future__ import annotations

from companion.flight import ident, servo
from companion.flight.intents import (Address, JointFeedback, LinkChange, LinkEvent, Overload, Received,
                                      StopRequest)
from companion.flight.preflight import Setup
from companion.flight.profile import profile_for
from companion.flight.records import (Attitude, CommandAck, CommandKind, HomePosition, LocalPosition,
                                      ServoOutputs, StatusText, TruePose)

ARM_OUTPUTS = (CommandKind.SET_SERVO, CommandKind.SET_ACTUATOR)


class InboxMixin:
    """Needs the FlightCore's cfg, vehicle, estimator, commands, servos, arm, follow, truth, tally,
    supervisor, profile, bound, link_error, _out and note()."""

    def _take(self, item, now: float) -> None:
        if isinstance(item, Received):
            self._received(item.record, item.src, now)
        elif isinstance(item, LinkEvent):
            self.link_error = item.detail
            if item.change is LinkChange.DROPPED:
                self.note(now, f"link dropped: {item.detail}")
            elif item.change is LinkChange.REOPENED:
                self.note(now, "link reopened")
        elif isinstance(item, JointFeedback):
            self.arm.measured(item.t_s, item.angles)     # the law and the error use what the servos report
            self.follow.feedback(item)
        elif isinstance(item, Overload):
            self.supervisor.s.overloaded = item.text if item.active else ""
        elif isinstance(item, StopRequest) and not self.supervisor.s.stop_reason:
            self.supervisor.s.stop_reason = item.signal

    def _received(self, record, src, now: float) -> None:
        had_identity, jumps = self.vehicle.identity is not None, self.vehicle.time_jumps
        if not self.vehicle.update(record, src):
            if self.vehicle.time_jumps != jumps:
                self.note(now, self.vehicle.last_time_jump)
            return
        if not had_identity and self.vehicle.identity is not None:
            self._bind(now)
        if isinstance(record, (LocalPosition, Attitude)):
            self.estimator.update(record)
            if self.phase in ident.PHASES:
                ident.feed_telemetry(self.ident, record)
        elif isinstance(record, CommandAck):
            self._on_ack(record, now)
        elif isinstance(record, StatusText) and record.warning:
            self.note(now, f"autopilot: {record.text}")
        elif isinstance(record, ServoOutputs):
            self._check_servos(record, now)
        elif isinstance(record, (TruePose, HomePosition)):
            self.truth.update(record)            # scoring only: never the estimate

    def _bind(self, now: float) -> None:
        ident = self.vehicle.identity
        self.profile = profile_for(self.cfg.profile.autopilot, ident.family)
        self.bound = True
        # pymavlink's wait_heartbeat leaves target_component 0: take it from the source.
        self._out.append(Address(ident.sysid, (ident.sysid, ident.compid)))
        self.note(now, f"autopilot sysid {ident.sysid} compid {ident.compid} autopilot {ident.family.value}"
                       f" -> profile {self.profile.name if self.profile else 'unknown'}")

    def _on_ack(self, ack: CommandAck, now: float) -> None:
        if ack.kind in ARM_OUTPUTS:
            if not ack.accepted:
                self.tally.servo_refused += 1
                if self.tally.servo_refused == 1:
                    self.note(now, f"arm command refused (result {ack.code}); check SERVOx_FUNCTION")
            return
        if ack.kind is CommandKind.SET_MESSAGE_INTERVAL:
            return
        if ack.kind is None:
            self.commands.acks_unmatched += 1
            return
        self.commands.on_ack(ack.kind, ack.result, ack.code)

    def _check_servos(self, rec: ServoOutputs, now: float) -> None:
        if self.profile is None or self.cfg.servos.direct:     # a direct servos.bus: not the autopilot's outputs
            return
        if self.profile.servo_outputs_comparable:
            self.arm.reported(rec.t_s, rec.pwm_us)
        cfg = self.cfg.servos
        if self.profile.servo_outputs_comparable:
            bad = servo.mismatches(rec.pwm_us, self.servos.last_sent_pwm, cfg.joints, cfg.check_tolerance_us)
            text = f"SERVO_OUTPUT_RAW differs from the arm command on joints {bad}"
        elif not (self.vehicle.armed() and self.vehicle.in_air()):
            # PX4 disarmed: every output reads PWM_MAIN_DIS (900 us), whatever was commanded;
            # after a landing the outputs drop before the 1 Hz heartbeat says disarmed, so the
            # check waits for the landed state to say flying.
            return
        else:       # actuator set indices are not output numbers: the command must show somewhere
            bad = servo.unseen(rec.pwm_us, self.servos.last_sent_pwm, cfg.check_tolerance_us)
            text = (f"the arm command of joints {bad} shows on no SERVO_OUTPUT_RAW output, although acked "
                    f"(PX4 acks unmapped actuators): set PWM_MAIN_FUNCn = 301.. for actuator set 1")
        if bad and any(rec.t_s - self.servos.last_sent_t[j] > cfg.check_age_s for j in bad):
            self.tally.servo_mismatch_reports += 1
            if self.tally.servo_mismatch_reports == 1:
                self.note(now, text)

    def _forget_setup(self) -> None:
        """The service lost its autopilot or the autopilot restarted: what we had set up
        and read from it (streams, parameters, the estimate) is no longer true."""
        self.setup = Setup()
        self.tally.timeout_param = self.setup.timeout_param
        self.vehicle.params.clear()
        self.estimator.reset()
        self.servos.force_resend()
