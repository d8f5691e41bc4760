"""The plant's state layout and the two values that cross the dynamics' boundary.

:class:`Demand` is what the autopilot logic asks of the inner loop;
:class:`VehicleTruth` is the true (noise-free) state, SI units, NED earth
frame, FRD body rates.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["Vec3", "Demand", "VehicleTruth", "wrap_pi", "N_STATE", "PN", "PE", "PD", "VN", "VE", "VD",
           "ROLL", "PITCH", "ROLL_RATE", "PITCH_RATE", "YAW", "YAW_RATE", "THRUST", "YAW_ACC"]

Vec3 = tuple[float, float, float]

# Plant state indices.
PN, PE, PD, VN, VE, VD, ROLL, PITCH, ROLL_RATE, PITCH_RATE, YAW, YAW_RATE, THRUST, YAW_ACC = range(14)
N_STATE = 14


@dataclass(frozen=True)
class Demand:
    """What the autopilot logic asks of the inner loop this instant.

    ``kind``: ``"off"`` motors stopped (disarmed), ``"ground"`` armed on the
    ground (idle spin, no lift), ``"vel"`` a velocity (``vel_ned``), ``"pos"``
    a position (``pos_ned``, with ``vel_ned`` as feed-forward), ``"accel"``
    an acceleration (``accel_ned``); ``"vel"`` takes ``accel_ned`` too, as
    ArduPilot's guided velocity-and-acceleration controller does (the
    acceleration feeds the shaper forward and advances the velocity input
    between setpoints; ``stamp`` tells a new setpoint from the same one). Yaw: ``yaw_ned`` an angle when not None,
    else ``yaw_rate_ned``. ``climb_max``/``descent_max`` optionally tighten
    the vertical speed limits (take-off, landing). ``vel_est_err``: the velocity
    estimate's error (estimate - truth), which the autopilot's velocity loop
    regulates along with the truth (ArduPilot's EKF: a slow error of about
    1 cm/s that its position loop then holds as an offset).
    """
    kind: str = "off"
    vel_ned: Vec3 = (0.0, 0.0, 0.0)
    pos_ned: Vec3 | None = None
    accel_ned: Vec3 = (0.0, 0.0, 0.0)
    yaw_ned: float | None = None
    yaw_rate_ned: float = 0.0
    climb_max: float | None = None
    descent_max: float | None = None
    stamp: float | None = None     # when the setpoint behind it arrived: a new one restarts the input
    vel_est_err: Vec3 = (0.0, 0.0, 0.0)   # the velocity estimate's error the velocity loop feeds back


@dataclass(frozen=True)
class VehicleTruth:
    """The true state, SI units, NED earth frame, FRD body rates."""
    t_s: float
    pos_ned: Vec3
    vel_ned: Vec3
    accel_ned: Vec3
    roll: float
    pitch: float
    yaw: float
    rates_frd: Vec3
    thrust_ratio: float     # thrust / max thrust, 0..1
    landed: bool


def wrap_pi(a: float) -> float:
    """The angle ``a`` in [-pi, pi)."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi
