"""Step 4 of the flight step: the outbox (pure; a mixin of FlightCore).

The setpoint of the cycle (none after the pilot took over; after a
heartbeat loss only zero velocity; zero velocity when there is no
estimate), the arm commands that are due (servo outputs or the actuator
set, as the profile says; one target per joint for a direct
``servos.bus``), and our heartbeat while the loop is healthy.
Before the autopilot is known: our heartbeat only, as system
``link.target_system`` (or 1), so that an autopilot that waits to hear
from us first answers.
"""

from __future__ import annotations

import math

from companion.flight import ident, servo
from companion.flight.intents import (ActuatorCommand, Address, ArmSafe, JointTargets, OurHeartbeat,
                                      SendSetpoint, ServoCommand)
from companion.flight.mission import COMMANDING, Event, FailsafeKind, Phase, Reason
from companion.flight.records import Setpoint


class OutboxMixin:
    """Needs the FlightCore's cfg, phase, bound, profile, servos, q_target, arm, tally, feedback_bus,
    arm_engaged, follow, timing, last_heartbeat_sent, hb_lost, yielded and _out."""

    def _send(self, now: float, out, est) -> None:
        if not self.bound:
            # A UDP autopilot (or a router) may wait to hear from us first:
            # heartbeat as system link.target_system (or 1) until we know it.
            if self.phase is Phase.CONNECT:
                self._out.append(Address(self.cfg.link.target_system or 1))
                self._heartbeat(now)
            return
        sp = out.setpoint if not self.yielded else None
        # After a heartbeat loss only zero velocity may leave (it is always safe).
        if sp is not None and (not self.hb_lost or sp.vel_flu == (0.0, 0.0, 0.0)):
            yaw = est.state.yaw_enu if est.state is not None else math.nan
            if est.state is None:
                sp = Setpoint.zero(sp.reason, sp.hold)
            self._out.append(SendSetpoint(sp, yaw, int(now * 1000)))
            self.tally.setpoints_sent += 1
            self.tally.setpoint_times.append(now)
            if self.phase in ident.PHASES:
                ident.feed_setpoint(self.ident, now, sp, yaw)
        if self.phase in (Phase.TAKEOFF,) + COMMANDING and not self.hb_lost:
            self._send_arm(now)
        self._heartbeat(now)

    def _send_arm(self, now: float) -> None:
        if self.feedback_bus:
            # a bus that takes angles: every joint's target, every cycle (one sync write)
            if not self.arm_engaged:
                self.arm_engaged = True
                self.follow.restart(now)
            self._out.append(JointTargets(tuple(self.q_target)))
            self.tally.servo_commands += len(self.q_target)
            return
        due = self.servos.due(now, self.q_target)
        if not due:
            return
        joints = self.cfg.servos.joints
        pwm = [(cal.channel, servo.pwm_for(self.q_target[j], cal)) for j, cal in enumerate(joints)]
        # A direct servos.bus takes one target per joint (the shell routes them to the bus).
        cmds = [ServoCommand(c.channel, c.pwm_us) for c in due] if self.cfg.servos.direct \
            else self.profile.arm_commands(due, pwm)
        self._out.extend(cmds)
        self.tally.servo_commands += len(cmds)
        self.arm.sent(now, sent_pwm(cmds))

    def _watch_arm(self, now: float) -> list:
        """A feedback bus: [a failsafe event] when a commanded joint stopped following."""
        why = self.follow.check(now, self.q_target) if self.arm_engaged else ""
        return [(Event.FAILSAFE, Reason(FailsafeKind.SERVO, why))] if why else []

    def _safe_arm(self, failsafes_before: int) -> None:
        """Every failsafe on a feedback bus: the arm to its defined safe state (hold or limp), once."""
        if len(self.tally.failsafes) > failsafes_before and self.feedback_bus and self.arm_engaged:
            self.arm_engaged = False
            self._out.append(ArmSafe(self.cfg.servos.safe_action, self.tally.failsafes[-1].reason))

    def _heartbeat(self, now: float) -> None:
        # Only while the loop is healthy: this is called from a completed cycle,
        # and not when the cycle ran more than rate.late_cycle_periods late.
        rate = self.cfg.rate
        p = self.timing.last_period_s
        if math.isfinite(p) and p > rate.late_cycle_periods * (1.0 / rate.control_hz):
            return
        if now - self.last_heartbeat_sent >= 1.0 / self.cfg.link.heartbeat_hz:
            self.last_heartbeat_sent = now
            self._out.append(OurHeartbeat())


def sent_pwm(cmds) -> dict:
    """channel -> PWM (us) of the arm commands that leave: DO_SET_SERVO's value,
    or DO_SET_ACTUATOR's -1..1 back in us (NaN: that actuator is left as it is)."""
    out = {}
    for c in cmds:
        if isinstance(c, ServoCommand):
            out[c.channel] = c.pwm_us
        elif isinstance(c, ActuatorCommand):
            out.update({i + 1: 1500.0 + 500.0 * x for i, x in enumerate(c.values) if math.isfinite(x)})
    return out
