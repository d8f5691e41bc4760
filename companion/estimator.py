"""The vehicle state estimate: latest valid telemetry, or a reason to hold.

Pure: records in, an :class:`Estimate` out, with the time as an argument.
A record with a non-finite number is rejected (counted, never stored,
and the previous one of its kind dropped: the sensor is failing); a
stored record older than ``timeout_s`` is stale, and so is one that keeps arriving with the same autopilot
timestamp (a frozen estimator). Either way the estimate
has ``state=None`` and a ``reason`` the runner logs with its hold command.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from companion.bridge import Attitude, LocalPosition

Vec3 = tuple[float, float, float]


@dataclass(frozen=True)
class VehicleState:
    t_s: float                   # time of the older of the two records used
    pos_enu: Vec3
    vel_enu: Vec3
    yaw_enu: float
    yaw_rate_enu: float


@dataclass(frozen=True)
class Estimate:
    state: VehicleState | None
    reason: str = ""             # why there is no state


def _finite(*values: float) -> bool:
    return all(math.isfinite(v) for v in values)


class Estimator:
    def __init__(self, timeout_s: float) -> None:
        self.timeout_s = timeout_s
        self.position: LocalPosition | None = None
        self.attitude: Attitude | None = None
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
            else:  # a failing sensor: drop what we had too, do not fly on it
                self.position = None
                self._reject("non-finite LOCAL_POSITION_NED")
        elif isinstance(record, Attitude):
            if not self._fresh(record, self.attitude):
                return
            if _finite(record.yaw_enu, record.yaw_rate_enu, record.roll_rad, record.pitch_rad):
                self.attitude = record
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

    def estimate(self, now_s: float) -> Estimate:
        pos, att = self.position, self.attitude
        if pos is None:
            return Estimate(None, "no position" + self._why())
        if att is None:
            return Estimate(None, "no attitude" + self._why())
        age = now_s - min(pos.t_s, att.t_s)
        if age > self.timeout_s:
            return Estimate(None, f"stale telemetry ({age:.2f} s)" + self._why())
        return Estimate(VehicleState(min(pos.t_s, att.t_s), pos.pos_enu, pos.vel_enu,
                                     att.yaw_enu, att.yaw_rate_enu))

    def _why(self) -> str:
        return f"; last rejected: {self.last_reject_reason}" if self.last_reject_reason else ""
