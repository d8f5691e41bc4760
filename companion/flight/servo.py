"""Arm joints: integration inside limits, PWM calibration, and when to send.

Pure. The arm has no joint encoders on the link. The controller's joint
rates are integrated into a joint *target* (:func:`integrate`, clamped to
each joint's limits); the target becomes a PWM command only when the
scheduler lets it out (deadband, rate bound). The arm's *state*
(:class:`ArmState`) is what was last sent to each joint, or, where the
autopilot reports its servo outputs (``SERVO_OUTPUT_RAW`` on ArduPilot), the
reported output of the joint's channel when that report is fresh and newer
than our last command to the joint. ``SERVO_OUTPUT_RAW`` is also compared
with what we sent (:func:`mismatches`).

Link budget: a joint command is a COMMAND_LONG (44 B) plus its ack (22 B
back), so :class:`ServoScheduler` sends a joint only when its PWM moved by
more than the deadband since the last command, and at most ``max_rate_hz``
per joint. The last commanded value is always sent eventually (when the
rate limit allows), so the arm ends where the integrator says (within
the deadband).

A servo does not reach its command at once: with ``servos.lag_s`` set,
:class:`ArmState` gives the controller the modelled position of each servo
(a first-order lag of the command), not the command.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from companion.settings.sections import JointCalibration, ServoConfig


def clamp(x: float, lo: float, hi: float) -> float:
    return lo if x < lo else hi if x > hi else x


def integrate(q: tuple[float, ...], dq: tuple[float, ...], dt: float,
              joints: tuple[JointCalibration, ...]) -> tuple[float, ...]:
    """Joint setpoints after ``dt`` at rates ``dq``, inside each joint's limits.

    A non-finite rate leaves that joint where it is.
    """
    out = []
    for qi, dqi, cal in zip(q, dq, joints):
        step = dqi * dt if math.isfinite(dqi) else 0.0
        out.append(clamp(qi + step, cal.min_rad, cal.max_rad))
    return tuple(out)


def clamp_posture(q: tuple[float, ...], joints: tuple[JointCalibration, ...]) -> tuple[float, ...]:
    return tuple(clamp(qi, c.min_rad, c.max_rad) for qi, c in zip(q, joints))


def pwm_for(angle_rad: float, cal: JointCalibration) -> int:
    """PWM (us) for a joint angle, inside the joint's PWM limits."""
    pwm = cal.pwm_zero_us + cal.direction * cal.pwm_per_rad * angle_rad
    return int(round(clamp(pwm, cal.pwm_min_us, cal.pwm_max_us)))


def angle_for(pwm_us: float, cal: JointCalibration) -> float:
    """Inverse of :func:`pwm_for` (inside the limits)."""
    return (pwm_us - cal.pwm_zero_us) / (cal.direction * cal.pwm_per_rad)


def actuator_value(pwm_us: float) -> float:
    """PX4 DO_SET_ACTUATOR value in -1..1 for a PWM in 1000..2000 us."""
    return clamp((pwm_us - 1500.0) / 500.0, -1.0, 1.0)


@dataclass(frozen=True)
class JointCommand:
    joint: int                   # 0, 1, 2
    channel: int
    pwm_us: int


class ServoScheduler:
    """Decides which joint commands go out this cycle (deadband, rate bound)."""

    def __init__(self, cfg: ServoConfig) -> None:
        self.cfg = cfg
        self.min_interval_s = 1.0 / cfg.max_rate_hz
        n = len(cfg.joints)
        self.last_sent_pwm: list[int | None] = [None] * n
        self.last_sent_t: list[float] = [-math.inf] * n
        self.commands_sent = 0

    def due(self, now_s: float, q: tuple[float, ...]) -> list[JointCommand]:
        if not self.cfg.enabled:
            return []
        out = []
        for j, (qj, cal) in enumerate(zip(q, self.cfg.joints)):
            pwm = pwm_for(qj, cal)
            last = self.last_sent_pwm[j]
            if last is not None and abs(pwm - last) <= self.cfg.deadband_us:
                continue
            if now_s - self.last_sent_t[j] < self.min_interval_s:
                continue
            self.last_sent_pwm[j] = pwm
            self.last_sent_t[j] = now_s
            self.commands_sent += 1
            out.append(JointCommand(j, cal.channel, pwm))
        return out

    def force_resend(self) -> None:
        """Send every joint again at the next chance (after a reconnect)."""
        self.last_sent_pwm = [None] * len(self.last_sent_pwm)


def mismatches(outputs_pwm: tuple[int, ...], sent: list[int | None],
               joints: tuple[JointCalibration, ...], tolerance_us: float) -> list[int]:
    """Joints whose reported output differs from what we last sent.

    ``outputs_pwm`` is SERVO_OUTPUT_RAW servo1..16; 0 means "not reported"
    and is not a mismatch yet (ArduPilot reads 0 until first set).
    """
    bad = []
    for j, (cal, want) in enumerate(zip(joints, sent)):
        if want is None or cal.channel > len(outputs_pwm):
            continue
        got = outputs_pwm[cal.channel - 1]
        if got and abs(got - want) > tolerance_us:
            bad.append(j)
    return bad


def unseen(outputs_pwm: tuple[int, ...], sent: list[int | None], tolerance_us: float) -> list[int]:
    """Joints whose last command shows on no output at all (an actuator set, PX4: the
    output that carries a joint is the autopilot's PWM_MAIN_FUNCn, not ours to know)."""
    return [j for j, want in enumerate(sent)
            if want is not None and not any(p and abs(p - want) <= tolerance_us for p in outputs_pwm)]


class ArmState:
    """The joint angles the arm has, as far as the link tells: per joint the
    angle of the PWM last sent (:func:`angle_for`), replaced by the
    autopilot's reported output for that channel when the report is at most
    ``fresh_s`` old and arrived after our last command to the joint (a report
    received before it cannot show it). Before anything was sent or reported
    for a joint, that joint's angle is the target's."""

    def __init__(self, joints: tuple[JointCalibration, ...], fresh_s: float, lag_s: float = 0.0) -> None:
        self.joints, self.fresh_s, self.lag_s = joints, fresh_s, lag_s
        self._model: list[float] | None = None       # the servo-lag model's angles (lag_s > 0)
        self._model_t = -math.inf
        n = len(joints)
        self.sent_pwm: list[float | None] = [None] * n
        self.sent_t: list[float] = [-math.inf] * n
        self.report_pwm: tuple = ()
        self.report_t = -math.inf
        self.measured_q: tuple = ()          # a feedback bus's joint angles (rad; NaN: no answer)
        self.measured_t = -math.inf

    def measured(self, t_s: float, angles: tuple) -> None:
        """Joint angles a bus read at ``t_s`` (a Dynamixel bus: the servos' present positions)."""
        self.measured_q, self.measured_t = tuple(angles), t_s

    def sent(self, now_s: float, channel_pwm: dict) -> None:
        """PWM values that left for channels (channel -> us)."""
        for j, cal in enumerate(self.joints):
            if cal.channel in channel_pwm:
                self.sent_pwm[j] = float(channel_pwm[cal.channel])
                self.sent_t[j] = now_s

    def reported(self, t_s: float, outputs_pwm: tuple) -> None:
        """SERVO_OUTPUT_RAW servo1..16 received at ``t_s`` (0: not reported)."""
        self.report_pwm, self.report_t = tuple(outputs_pwm), t_s

    def pwm(self, now_s: float) -> list[float | None]:
        fresh = now_s - self.report_t <= self.fresh_s
        out = []
        for j, cal in enumerate(self.joints):
            got = self.report_pwm[cal.channel - 1] if 1 <= cal.channel <= len(self.report_pwm) else 0
            if fresh and got and self.report_t > self.sent_t[j]:
                out.append(float(got))
            else:
                out.append(self.sent_pwm[j])
        return out

    def angles(self, now_s: float, target: tuple[float, ...]) -> tuple[float, ...]:
        """The joint angles; with ``lag_s`` > 0 the servos' modelled positions: the
        commanded (or reported) angle through a first-order lag of that time
        constant, advanced from the previous call (called once per cycle)."""
        raw = tuple(qt if p is None else angle_for(p, cal)
                    for p, qt, cal in zip(self.pwm(now_s), target, self.joints))
        if self.measured_q and now_s - self.measured_t <= self.fresh_s:
            # measured: what the servos report, where they answered (no model: they are there)
            return tuple(m if math.isfinite(m) else r for m, r in zip(self.measured_q, raw))
        if self.lag_s <= 0.0:
            return raw
        if self._model is None or now_s < self._model_t:
            self._model = list(raw)
        else:
            a = 1.0 - math.exp(-(now_s - self._model_t) / self.lag_s)
            self._model = [m + (r - m) * a for m, r in zip(self._model, raw)]
        self._model_t = now_s
        return tuple(self._model)


class FollowWatch:
    """A bus that reports positions: is every joint following its command?

    Three reasons to stop (each a failsafe, with the joint and its servo's id):
    a hardware error the servo reports (at once); no valid answer for
    ``follow_timeout_s`` (nothing, a bad CRC, the device gone); a measured
    angle more than ``follow_tolerance_rad`` from its command that has not
    come half a tolerance closer for ``follow_timeout_s`` (a stall: blocked,
    overloaded, or torque lost; a joint still on its way, slowed by its
    profile velocity, is not stalled)."""

    def __init__(self, cfg: ServoConfig, t0: float) -> None:
        self.cfg = cfg
        n = len(cfg.joints)
        self.answered_t = [t0] * n            # last valid answer per joint
        self.off_since: list[float | None] = [None] * n
        self.off_ref = [0.0] * n              # how far off it was when off_since started
        self.errors = (0,) * n
        self.detail = ("",) * n
        self.q: tuple = ()
        self.t = -math.inf
        self.tripped = ""

    def feedback(self, fb) -> None:
        """A :class:`~companion.flight.intents.JointFeedback`."""
        self.q, self.t = tuple(fb.angles), fb.t_s
        self.errors, self.detail = tuple(fb.errors), tuple(fb.detail)
        for j, a in enumerate(self.q):
            if math.isfinite(a):
                self.answered_t[j] = fb.t_s

    def restart(self, now: float) -> None:
        """The arm is commanded again (take-off, a new hand-over): the clocks start now."""
        self.answered_t = [now] * len(self.answered_t)
        self.off_since = [None] * len(self.off_since)
        self.tripped = ""

    def check(self, now: float, target: tuple) -> str:
        """'' while every joint follows, else why not (once: then '' until restart)."""
        if self.tripped:
            return ""
        cfg, why = self.cfg, ""
        for j, cal in enumerate(cfg.joints):
            name = f"joint q{j + 1} (id {cal.id})"
            if self.errors[j]:
                why = f"servo bus: {name} reports a hardware error (status 0x{self.errors[j]:02x})"
            elif now - self.answered_t[j] > cfg.follow_timeout_s:
                detail = self.detail[j] if j < len(self.detail) else ""
                why = (f"servo bus: no answer from {name} for {now - self.answered_t[j]:.2f} s"
                       + (f" ({detail})" if detail else ""))
            elif j < len(self.q) and math.isfinite(self.q[j]) and self.t == now:
                off = abs(self.q[j] - target[j])
                if off <= cfg.follow_tolerance_rad:
                    self.off_since[j] = None
                elif self.off_since[j] is None or off < self.off_ref[j] - 0.5 * cfg.follow_tolerance_rad:
                    self.off_since[j], self.off_ref[j] = now, off     # off, or still coming closer
                elif now - self.off_since[j] > cfg.follow_timeout_s:
                    why = (f"servo bus: {name} stalled: commanded {target[j]:.3f} rad, at {self.q[j]:.3f} rad "
                           f"for {now - self.off_since[j]:.2f} s (more than {cfg.follow_tolerance_rad:g} rad off)")
            if why:
                self.tripped = why
                return why
        return ""
