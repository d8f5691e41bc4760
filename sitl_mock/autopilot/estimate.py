"""What the autopilot's estimator reports: the truth plus sensor noise, or a failed estimate.

Position telemetry exists only once the estimator has an origin. A failed
estimate is either "stale" (position frozen at the moment of failure, same
values and timestamp) or "nan"; :meth:`Estimator.fail` with None heals it.
The noise generator is consumed once per message built, in build order,
so runs repeat exactly.
"""

from __future__ import annotations

import dataclasses

from sitl_mock.config import NoiseParams
from sitl_mock.dynamics import Demand, Sensors, VehicleTruth

__all__ = ["Estimator"]


class Estimator:
    def __init__(self, p: NoiseParams, px4: bool = False) -> None:
        self.sensors = Sensors(p, estimate_error=px4)
        self.fault: str | None = None          # None, "stale" or "nan"
        self.frozen: VehicleTruth | None = None

    def set_params(self, p: NoiseParams) -> None:
        self.sensors.p = p

    def flown(self, demand: Demand, t: float) -> Demand:
        """The demand as the inner loop flies it. ArduPilot's velocity loop regulates its EKF's
        velocity, the truth plus a slow error (:meth:`Sensors.ap_velocity_error`). With PX4's estimate error its
        velocity loop holds the *estimated* velocity, so the vehicle drifts by the
        estimate's slow velocity error, which the estimated velocity does not show
        (the sensors add it back to the reported velocity while it is flown)."""
        s = self.sensors
        if s.ardupilot_error and demand.kind in ("vel", "pos", "accel"):
            return dataclasses.replace(demand, vel_est_err=s.ap_velocity_error(t))
        if not s.px4_error or demand.kind != "vel":
            return demand
        drift = s.fly(t)
        return dataclasses.replace(demand, vel_ned=tuple(v - d for v, d in zip(demand.vel_ned, drift)))

    def measured(self, truth: VehicleTruth) -> VehicleTruth:
        """The truth as the sensors report it (one draw of the noise)."""
        return self.sensors.measure(truth)

    def position(self, truth: VehicleTruth, origin: bool) -> VehicleTruth | None:
        """The state position telemetry reports; None before the origin is set."""
        if not origin:
            return None
        if self.fault == "stale" and self.frozen is not None:
            return self.frozen
        return self.measured(truth)

    def fail(self, kind: str | None, truth: VehicleTruth) -> None:
        """'stale', 'nan', or None to heal."""
        self.fault = kind
        self.frozen = self.measured(truth) if kind == "stale" else None
