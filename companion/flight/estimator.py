"""The vehicle state estimate: latest valid telemetry, or a reason to hold.

Pure: records in, an :class:`Estimate` out, with the time as an argument.
A record with a non-finite number is rejected (counted, never stored,
and the previous one of its kind dropped: the sensor is failing); a
stored record older than ``timeout_s`` is stale, and so is one that keeps arriving with the same autopilot
timestamp (a frozen estimator). Either way the estimate
has ``state=None`` and a ``reason`` the flight step logs with its hold command.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from companion.flight.drift import VelocityBias
from companion.flight.records import Attitude, LocalPosition

Vec3 = tuple[float, float, float]


@dataclass(frozen=True)
class VehicleState:
    t_s: float                   # time of the older of the two records used
    pos_enu: Vec3
    vel_enu: Vec3
    yaw_enu: float
    yaw_rate_enu: float
    vel_bias_enu: Vec3 = (0.0, 0.0, 0.0)   # the reported velocity minus the position's rate (drift.py)


@dataclass(frozen=True)
class Estimate:
    state: VehicleState | None
    reason: str = ""             # why there is no state


def _finite(*values: float) -> bool:
    return all(math.isfinite(v) for v in values)


class SampleClock:
    """When a sample was taken, on our clock, from the autopilot's ``time_boot_ms``.

    ``offset`` is the smallest (arrival - boot time) seen: the least delayed
    sample. It may creep up by ``drift`` s/s (clock rates differ slightly) and
    restarts on a reboot (boot time going back). Sample times are then free
    of the arrival jitter of the link and of our polling.
    """

    def __init__(self, drift: float = 1e-3) -> None:
        self.drift = drift
        self.offset: float | None = None
        self._last_arrival = 0.0
        self._last_boot = -1.0

    def sample_time(self, arrival_s: float, time_boot_ms: int) -> float:
        boot = time_boot_ms / 1000.0
        off = arrival_s - boot
        if self.offset is None or boot < self._last_boot - 1.0:
            self.offset = off
        else:
            self.offset = min(self.offset + self.drift * max(0.0, arrival_s - self._last_arrival), off)
        self._last_arrival, self._last_boot = arrival_s, boot
        return boot + self.offset


class Estimator:
    """``predict``: extrapolate each record from when it was sampled to ``now``
    with its own velocity / yaw rate. The loop is not synchronised with the
    telemetry, so a sample is 0..1 telemetry periods old when used; without
    this its age shows up as jitter in the error."""

    def __init__(self, timeout_s: float, predict: bool = True, bias: VelocityBias | None = None) -> None:
        self.timeout_s = timeout_s
        self.predict = predict
        self.bias = bias             # observes the velocity's bias against the position (None: off)
        self.position: LocalPosition | None = None
        self.attitude: Attitude | None = None
        self.clock = SampleClock()
        self._pos_sample_t = self._att_sample_t = 0.0
        self.rejected = 0
        self.frozen = 0              # repeated samples (same autopilot timestamp)
        self.last_reject_reason = ""

    def _fresh(self, new, old) -> bool:
        """False for a record whose autopilot timestamp did not move on.

        A frozen estimator keeps sending the same sample with the same
        ``time_boot_ms``: receiving it again must not make it fresh. A
        timestamp far in the past is a reboot (accepted); slightly in the
        past, a reordered packet (dropped).
        """
        if old is None or new.time_boot_ms > old.time_boot_ms:
            return True
        if old.time_boot_ms - new.time_boot_ms > 1000:
            return True
        self.frozen += 1
        return False

    def update(self, record) -> None:
        if isinstance(record, LocalPosition):
            if not self._fresh(record, self.position):
                return
            if _finite(*record.pos_enu, *record.vel_enu):
                self.position = record
                self._pos_sample_t = self.clock.sample_time(record.t_s, record.time_boot_ms)
                if self.bias is not None:
                    self.bias.update(record.time_boot_ms / 1000.0, record.pos_enu, record.vel_enu)
            else:  # a failing sensor: drop what we had too, do not fly on it
                self.position = None
                self._reject("non-finite LOCAL_POSITION_NED")
        elif isinstance(record, Attitude):
            if not self._fresh(record, self.attitude):
                return
            if _finite(record.yaw_enu, record.yaw_rate_enu, record.roll_rad, record.pitch_rad):
                self.attitude = record
                self._att_sample_t = self.clock.sample_time(record.t_s, record.time_boot_ms)
            else:
                self.attitude = None
                self._reject("non-finite ATTITUDE")

    def _reject(self, reason: str) -> None:
        self.rejected += 1
        self.last_reject_reason = reason

    def reset(self) -> None:
        """Forget everything (after a link loss: never fly on pre-loss data)."""
        self.position = None
        self.attitude = None
        if self.bias is not None:
            self.bias.reset()

    def estimate(self, now_s: float) -> Estimate:
        pos, att = self.position, self.attitude
        if pos is None:
            return Estimate(None, "no position" + self._why())
        if att is None:
            return Estimate(None, "no attitude" + self._why())
        age = now_s - min(pos.t_s, att.t_s)
        if age > self.timeout_s:
            return Estimate(None, f"stale telemetry ({age:.2f} s)" + self._why())
        b = (0.0, 0.0, 0.0) if self.bias is None else self.bias.bias
        if not self.predict:
            return Estimate(VehicleState(min(pos.t_s, att.t_s), pos.pos_enu, pos.vel_enu,
                                         att.yaw_enu, att.yaw_rate_enu, b))
        dp = min(max(0.0, now_s - self._pos_sample_t), self.timeout_s)
        da = min(max(0.0, now_s - self._att_sample_t), self.timeout_s)
        # the position moves at the velocity less its observed bias (zero when not observed)
        p = tuple(x + (v - bk) * dp for x, v, bk in zip(pos.pos_enu, pos.vel_enu, b))
        return Estimate(VehicleState(min(pos.t_s, att.t_s), p, pos.vel_enu,
                                     att.yaw_enu + att.yaw_rate_enu * da, att.yaw_rate_enu, b))

    def _why(self) -> str:
        return f"; last rejected: {self.last_reject_reason}" if self.last_reject_reason else ""
