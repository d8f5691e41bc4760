"""The autopilot's velocity-estimate bias, observed from its own position estimate (pure).

PX4 SIH's estimator reports a velocity that disagrees with the rate of its
own position estimate by up to 0.5-0.9 m/s for seconds at a time (EKF
velocity minus SIH's truth: 0.2-0.3 m/s std in flight, read from the flight
logs' ``vehicle_local_position_groundtruth``). PX4's velocity loop regulates
that velocity estimate, so a velocity setpoint ``v`` moves the position
estimate, the one the law closes on and the error is scored by, at ``v - b``
with ``b = v_est - dp_est/dt``: a slow disturbance the law's bounded
correction (``L``) cannot always cover.

:class:`VelocityBias` estimates ``b`` per axis with a second-order
complementary filter: a model position ``p_hat`` integrates ``v_est - b_hat``,
and the residual ``r = p_est - p_hat`` corrects both,

    p_hat' = v_est - b_hat + 2 zeta omega r,    b_hat' = -omega^2 r

so ``b_hat`` follows a constant bias with the error dynamics
``s^2 + 2 zeta omega s + omega^2`` and ignores what is faster than ``omega``
(the estimate's jumps and fast noise). The track and hold phases add
``b_hat`` to the velocity they ask for (``gains.velocity_bias``): the
autopilot then flies its velocity estimate to ``v + b_hat`` and the position
estimate moves at ``v``. Time comes in as the sample's own time (the
autopilot's ``time_boot_ms``); a gap or a step back restarts the filter.
"""

from __future__ import annotations

import math

Vec3 = tuple[float, float, float]
ZERO3: Vec3 = (0.0, 0.0, 0.0)


class VelocityBias:
    """``b_hat``: the reported velocity minus the rate of the reported position (ENU, m/s)."""

    def __init__(self, omega: float, zeta: float = 1.0, max_mps: float = 1.0, gap_s: float = 0.5) -> None:
        self.k1 = 2.0 * zeta * omega
        self.k2 = omega * omega
        self.max_mps = max_mps
        self.gap_s = gap_s
        self.reset()

    def reset(self) -> None:
        self.t: float | None = None
        self.p_hat: list[float] = [0.0, 0.0, 0.0]
        self.v_prev: Vec3 = ZERO3
        self.b: list[float] = [0.0, 0.0, 0.0]

    @property
    def bias(self) -> Vec3:
        return (self.b[0], self.b[1], self.b[2])

    def update(self, t_s: float, pos: Vec3, vel: Vec3) -> Vec3:
        """Take one position/velocity sample taken at ``t_s``; the bias after it."""
        if not all(math.isfinite(x) for x in (t_s, *pos, *vel)):
            return self.bias
        if self.t is None or abs(t_s - self.t) > self.gap_s:     # the first, after a gap, a reboot
            self.reset()
            self.t, self.p_hat, self.v_prev = t_s, list(pos), vel
            return self.bias
        if t_s <= self.t:
            return self.bias        # a repeated or reordered sample changes nothing
        dt = t_s - self.t
        for k in range(3):
            self.p_hat[k] += (0.5 * (vel[k] + self.v_prev[k]) - self.b[k]) * dt
            r = pos[k] - self.p_hat[k]
            self.p_hat[k] += self.k1 * r * dt
            self.b[k] = min(self.max_mps, max(-self.max_mps, self.b[k] - self.k2 * r * dt))
        self.t, self.v_prev = t_s, vel
        return self.bias
