"""Disturbances and measurement: seeded wind gusts and seeded sensor noise (repeatable)."""

from __future__ import annotations

import math
import random

from sitl_mock.config import NoiseParams, WindParams
from sitl_mock.dynamics.state import Vec3, VehicleTruth, wrap_pi

__all__ = ["Wind", "Sensors", "FLOWN_WITHIN_S"]

FLOWN_WITHIN_S = 0.015          # the drift shows in the estimate while flown this recently (10 ms ticks)


class Wind:
    """Steady wind plus seeded first-order Gauss-Markov gusts (per axis)."""

    def __init__(self, p: WindParams) -> None:
        self.p = p
        self.rng = random.Random(p.seed)
        self.gust = [0.0, 0.0, 0.0]

    def step(self, h: float) -> Vec3:
        p = self.p
        s = p.steady_ned
        if p.gust_std == 0.0:
            return (s[0], s[1], s[2])
        a = math.exp(-h / p.gust_tau_s)
        b = p.gust_std * math.sqrt(1.0 - a * a)
        g = self.gust
        for i in range(3):
            g[i] = a * g[i] + b * self.rng.gauss(0.0, 1.0)
        return (s[0] + g[0], s[1] + g[1], s[2] + 0.3 * g[2])


class Sensors:
    """Seeded Gaussian measurement noise on what the autopilot reports; with
    ``estimate_error`` also PX4 SIH's estimate error, advanced by the time
    between measurements: a Gauss-Markov position error per axis (slow: the
    estimate drifts from the truth over seconds), a faster one on the
    velocity (its own correlation time per axis, as SIH's at rest), and a
    slow velocity error ``drift`` that PX4's loops fly on. While the drift is
    flown (:meth:`fly`, the autopilot's OFFBOARD velocity demands) the truth
    follows the demand less the drift, and the reported velocity, the
    estimate the loop regulates, is that truth plus the drift: the estimate
    shows only the loop's residual and the fast error, the vehicle wanders."""

    def __init__(self, p: NoiseParams, estimate_error: bool = False) -> None:
        self.p = p
        self.rng = random.Random(p.seed)
        self.estimate_error = estimate_error
        self.pos_err = [0.0, 0.0, 0.0]
        self.vel_err = [0.0, 0.0, 0.0]
        self.drift = [0.0, 0.0, 0.0]      # estimate - truth velocity PX4's loops fly on
        self.ap_err = [0.0, 0.0, 0.0]     # ArduPilot EKF: estimate - truth velocity
        self.ap_t: float | None = None
        self.last_t: float | None = None
        self.flown_t: float | None = None   # when the drift was last flown (fly)
        # the local frame's height offset: its own generator, so the other draws stay as they were
        self.z_offset = random.Random(p.seed * 7919 + 1).gauss(0.0, 1.0)

    @property
    def offset_ned(self) -> Vec3:
        """What every reported position (and home) carries: PX4's local height offset."""
        return (0.0, 0.0, self.z_offset * self.p.px4_z_offset_std) if self.px4_error else (0.0, 0.0, 0.0)

    def fly(self, t: float) -> tuple[float, float, float]:
        """The drift at ``t``, which the loop flies on from now (until a tick without)."""
        self.advance(t)
        self.flown_t = t
        return (self.drift[0], self.drift[1], self.drift[2])

    def _n(self, std: float) -> float:
        return self.rng.gauss(0.0, std) if std > 0.0 else 0.0

    @property
    def px4_error(self) -> bool:
        e = self.p.estimate
        return e == "px4" or (e == "auto" and self.estimate_error)

    @property
    def ardupilot_error(self) -> bool:
        e = self.p.estimate
        return e == "ardupilot" or (e == "auto" and not self.estimate_error)

    def ap_velocity_error(self, t: float) -> tuple[float, float, float]:
        """ArduPilot's EKF velocity error at ``t`` (Gauss-Markov per axis, seeded): its velocity
        loop regulates truth + this, its telemetry reports truth + this, and its position
        estimate is the truth's, so the vehicle holds an offset of error / PSC_POSXY_P."""
        if not self.ardupilot_error:
            return (0.0, 0.0, 0.0)
        dt = 0.0 if self.ap_t is None else t - self.ap_t
        if self.ap_t is None or dt > 0.0:
            self.ap_t = t
            p, e = self.p, self.ap_err
            for i in range(3):
                std, tau = p.ap_vel_err_std_ned[i], p.ap_vel_err_tau_s[i]
                a = math.exp(-dt / tau) if dt > 0.0 else 0.0
                e[i] = a * e[i] + std * math.sqrt(1.0 - a * a) * self.rng.gauss(0.0, 1.0) if std > 0.0 else 0.0
        return (self.ap_err[0], self.ap_err[1], self.ap_err[2])

    def measure(self, tr: VehicleTruth) -> VehicleTruth:
        p = self.p
        px4 = self.px4_error
        ap = self.ardupilot_error and any(p.ap_vel_err_std_ned)
        if p.pos_std == 0.0 and p.vel_std == 0.0 and p.att_std == 0.0 and not px4 and not ap:
            return tr
        n = self._n
        pos = tuple(a + n(p.pos_std) for a in tr.pos_ned)
        vel = tuple(a + n(p.vel_std) for a in tr.vel_ned)
        if ap:
            vel = tuple(a + e for a, e in zip(vel, self.ap_velocity_error(tr.t_s)))
        if px4:
            self.advance(tr.t_s)
            pos = tuple(a + e + o for a, e, o in zip(pos, self.pos_err, self.offset_ned))
            vel = tuple(a + e for a, e in zip(vel, self.vel_err))
            if self.flown_t is not None and tr.t_s - self.flown_t <= FLOWN_WITHIN_S:
                vel = tuple(a + e for a, e in zip(vel, self.drift))
        return VehicleTruth(
            tr.t_s, pos, vel, tr.accel_ned,
            tr.roll + n(p.att_std), tr.pitch + n(p.att_std), wrap_pi(tr.yaw + n(p.att_std)),
            tr.rates_frd, tr.thrust_ratio, tr.landed)

    def advance(self, t: float) -> None:
        """Step the Gauss-Markov errors to ``t`` (position slow, velocity fast, drift)."""
        dt = 0.0 if self.last_t is None else t - self.last_t
        if self.last_t is not None and dt <= 0.0:
            return
        self.last_t = t
        p = self.p
        for err, stds, taus in ((self.pos_err, (p.px4_pos_std,) * 3, (p.px4_pos_tau_s,) * 3),
                                (self.vel_err, p.px4_vel_std_ned, p.px4_vel_tau_s),
                                (self.drift, (p.px4_drift_std,) * 2 + (0.3 * p.px4_drift_std,),
                                 (p.px4_drift_tau_s,) * 3)):
            for i in range(3):
                a = math.exp(-dt / taus[i]) if dt > 0.0 else 0.0
                err[i] = a * err[i] + stds[i] * math.sqrt(1.0 - a * a) * self.rng.gauss(0.0, 1.0)
