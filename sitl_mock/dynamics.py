"""Vehicle dynamics: a quadcopter and its autopilot's inner loops, pure and repeatable.

Theory of operation
-------------------
Two parts run at the physics rate (default 400 Hz, step ``h``), like the real
autopilot's fast loop running against the physical vehicle:

1. The *inner loop* (:class:`InnerLoop`, discrete, ArduCopter-like), once per step:

   * Setpoint shaping. The demanded velocity ``v_d`` (or a position demand
     turned into one by a square-root controller) is shaped into a kinematic
     target ``(p_t, v_t, a_t)`` with an acceleration limit ``A`` and a jerk
     limit ``J`` (ArduPilot ``shape_vel_accel``)::

         a_des = clamp(sqrt_ctrl(v_d - v_t; k=J/A, J), |.| <= A)
         a_t  += clamp(a_des - a_t, |.| <= J h)
         v_t  += a_t h ;   p_t += v_t h

     Velocity control is position-stabilised: ``p_t`` is the integral of the
     shaped velocity, so a held (zero) velocity holds the position reached.
   * Position/velocity PID to an acceleration command (NED)::

         v_c = v_t + Kp_p (p_t - p)
         a_c = a_t + Kp_v (v_c - v) + Ki_v integral(v_c - v)

   * Lean angles and thrust (``g' = g - a_c,d``; the horizontal command is
     limited to ``g' tan(tilt_max)``, so the commanded tilt never exceeds it)::

         pitch_c = atan(-a_fwd / g') ;  roll_c = atan(a_right cos(pitch_c) / g')
         T_c     = g' / (cos roll cos pitch)                  (specific thrust)

2. The *plant* ``f(t, x, u, c)`` integrated with classic RK4 (fixed step, plain
   floats, so runs are bit-for-bit repeatable). State ``x``: position and
   velocity NED, roll, pitch and their rates, yaw, yaw rate, specific thrust::

       p'     = v
       v'     = T * (-R e_z) + g e_z - (c_l/m) v_a - (c_q/m) |v_a| v_a ,  v_a = v - wind
       phi''  = wn^2 (phi_c - phi) - 2 zeta wn phi'        (same for theta)
       psi'   = r ;   r'' = wy^2 (r_c - r) - 2 zeta_y wy r'   (yaw-rate lag)
       T'     = (T_c - T) / tau_motor

   with ``-R e_z`` the thrust direction of the ZYX Euler attitude. The ground
   (d >= 0, NED, home at 0) stops the fall and, while the thrust cannot lift
   the vehicle, holds it still and level.

Wind is steady plus first-order Gauss-Markov gusts, sensor noise is Gaussian;
both use their own seeded ``random.Random``, so they too repeat exactly.
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass

from sitl_mock.config import DynamicsParams, NoiseParams, WindParams

__all__ = ["Demand", "VehicleTruth", "Coeffs", "coeffs", "f", "rk4_step", "InnerLoop",
           "Wind", "Sensors", "Vehicle", "sqrt_controller"]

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
    an acceleration (``accel_ned``). Yaw: ``yaw_ned`` an angle when not None,
    else ``yaw_rate_ned``. ``climb_max``/``descent_max`` optionally tighten
    the vertical speed limits (take-off, landing).
    """
    kind: str = "off"
    vel_ned: Vec3 = (0.0, 0.0, 0.0)
    pos_ned: Vec3 | None = None
    accel_ned: Vec3 = (0.0, 0.0, 0.0)
    yaw_ned: float | None = None
    yaw_rate_ned: float = 0.0
    climb_max: float | None = None
    descent_max: float | None = None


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


@dataclass(frozen=True)
class Coeffs:
    """Plant constants precomputed from DynamicsParams (plain floats for the hot path)."""
    g: float
    wn2: float
    two_zeta_wn: float
    inv_tau_motor: float
    wy2: float
    two_zeta_wy: float
    cl_m: float
    cq_m: float
    thrust_max: float


def coeffs(p: DynamicsParams) -> Coeffs:
    wn = p.att_omega_rad_s
    return Coeffs(p.gravity, wn * wn, 2.0 * p.att_zeta * wn, 1.0 / p.motor_tau_s,
                  p.yaw_omega_rad_s ** 2, 2.0 * p.yaw_zeta * p.yaw_omega_rad_s, p.drag_lin / p.mass_kg, p.drag_quad / p.mass_kg,
                  p.thrust_to_weight * p.gravity)


def f(t: float, x: list[float], u: tuple, c: Coeffs) -> list[float]:
    """Plant derivative. ``u = (roll_c, pitch_c, yaw_rate_c, thrust_c, wind_n, wind_e, wind_d)``."""
    roll, pitch, yaw, thrust = x[6], x[7], x[10], x[12]
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    van, vae, vad = x[3] - u[4], x[4] - u[5], x[5] - u[6]
    speed = math.sqrt(van * van + vae * vae + vad * vad)
    k = c.cl_m + c.cq_m * speed
    an = -thrust * (cr * sp * cy + sr * sy) - k * van
    ae = -thrust * (cr * sp * sy - sr * cy) - k * vae
    ad = c.g - thrust * cr * cp - k * vad
    return [x[3], x[4], x[5], an, ae, ad,
            x[8], x[9],
            c.wn2 * (u[0] - roll) - c.two_zeta_wn * x[8],
            c.wn2 * (u[1] - pitch) - c.two_zeta_wn * x[9],
            x[11], x[13],
            (u[3] - thrust) * c.inv_tau_motor,
            c.wy2 * (u[2] - x[11]) - c.two_zeta_wy * x[13]]


def rk4_step(t: float, x: list[float], u: tuple, c: Coeffs, h: float) -> list[float]:
    """One classic Runge-Kutta 4 step of ``f`` with ``u`` held (zero-order hold)."""
    k1 = f(t, x, u, c)
    hh = 0.5 * h
    k2 = f(t + hh, [a + hh * b for a, b in zip(x, k1)], u, c)
    k3 = f(t + hh, [a + hh * b for a, b in zip(x, k2)], u, c)
    k4 = f(t + h, [a + h * b for a, b in zip(x, k3)], u, c)
    h6 = h / 6.0
    return [a + h6 * (b1 + 2.0 * (b2 + b3) + b4) for a, b1, b2, b3, b4 in zip(x, k1, k2, k3, k4)]


def sqrt_controller(error: float, k: float, second_ord_lim: float) -> float:
    """ArduPilot's square-root controller: linear near zero, sqrt beyond (limited decel)."""
    if second_ord_lim <= 0.0 or k == 0.0:
        return error * k
    linear_dist = second_ord_lim / (k * k)
    if error > linear_dist:
        return math.sqrt(2.0 * second_ord_lim * (error - 0.5 * linear_dist))
    if error < -linear_dist:
        return -math.sqrt(2.0 * second_ord_lim * (-error - 0.5 * linear_dist))
    return error * k


def _wrap_pi(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


class InnerLoop:
    """The autopilot's discrete position/velocity/attitude-command loop (see module doc)."""

    def __init__(self, p: DynamicsParams) -> None:
        self.p = p
        self.tan_tilt = math.tan(math.radians(p.tilt_max_deg))
        self.reset((0.0, 0.0, 0.0), 0.0)

    def reset(self, pos_ned: Vec3, yaw: float) -> None:
        """Targets to the current position, at rest (arming, take-off, mode change)."""
        self.pt = list(pos_ned)
        self.vt = [0.0, 0.0, 0.0]
        self.at = [0.0, 0.0, 0.0]
        self.i_xy = [0.0, 0.0]
        self.i_z = 0.0
        self.yaw_t = yaw
        self.rate_t = 0.0

    def target(self) -> tuple[Vec3, Vec3, Vec3]:
        return tuple(self.pt), tuple(self.vt), tuple(self.at)

    def _shape_xy(self, vdn: float, vde: float, h: float) -> None:
        p, vt, at = self.p, self.vt, self.at
        amax, jmax = p.accel_xy_max, p.jerk_xy_max
        en, ee = vdn - vt[0], vde - vt[1]
        err = math.hypot(en, ee)
        if err > 0.0:
            mag = min(sqrt_controller(err, jmax / amax, jmax), amax)
            dn, de = en / err * mag, ee / err * mag
        else:
            dn = de = 0.0
        jn, je = dn - at[0], de - at[1]
        jm = math.hypot(jn, je)
        lim = jmax * h
        if jm > lim:
            jn, je = jn / jm * lim, je / jm * lim
        at[0] += jn
        at[1] += je
        vt[0] += at[0] * h
        vt[1] += at[1] * h

    def _shape_z(self, vdd: float, h: float) -> None:
        p, vt, at = self.p, self.vt, self.at
        amax, jmax = p.accel_z_max, p.jerk_z_max
        d = min(max(sqrt_controller(vdd - vt[2], jmax / amax, jmax), -amax), amax)
        lim = jmax * h
        at[2] += min(max(d - at[2], -lim), lim)
        vt[2] += at[2] * h

    def step(self, d: Demand, x: list[float], h: float) -> tuple[float, float, float, float]:
        """Advance the targets by ``h`` and return ``(roll_c, pitch_c, yaw_rate_c, thrust_c)``."""
        p = self.p
        g = p.gravity
        if d.kind in ("off", "ground"):
            self.reset((x[0], x[1], x[2]), x[10])
            idle = 0.0 if d.kind == "off" else 0.15 * g
            return 0.0, 0.0, 0.0, idle
        up_max = p.speed_up_max if d.climb_max is None else min(p.speed_up_max, d.climb_max)
        dn_max = p.speed_dn_max if d.descent_max is None else min(p.speed_dn_max, d.descent_max)
        pt, vt, at = self.pt, self.vt, self.at
        if d.kind == "accel":
            for i in range(3):
                at[i] = d.accel_ned[i]
                vt[i] += at[i] * h
            vdn, vde, vdd = vt[0], vt[1], vt[2]
        else:
            vdn, vde, vdd = d.vel_ned
            if d.kind == "pos" and d.pos_ned is not None:
                en, ee = d.pos_ned[0] - pt[0], d.pos_ned[1] - pt[1]
                dist = math.hypot(en, ee)
                if dist > 1e-9:
                    s = sqrt_controller(dist, p.kp_pos_xy, p.accel_xy_max) / dist
                    vdn += en * s
                    vde += ee * s
                vdd += sqrt_controller(d.pos_ned[2] - pt[2], p.kp_pos_z, p.accel_z_max)
            sp = math.hypot(vdn, vde)
            if sp > p.speed_xy_max:
                vdn, vde = vdn / sp * p.speed_xy_max, vde / sp * p.speed_xy_max
            vdd = min(max(vdd, -up_max), dn_max)
            self._shape_xy(vdn, vde, h)
            self._shape_z(vdd, h)
        pt[0] += vt[0] * h
        pt[1] += vt[1] * h
        pt[2] += vt[2] * h
        # Position -> velocity -> acceleration.
        vcn = vt[0] + p.kp_pos_xy * (pt[0] - x[0])
        vce = vt[1] + p.kp_pos_xy * (pt[1] - x[1])
        vcd = vt[2] + p.kp_pos_z * (pt[2] - x[2])
        evn, eve, evd = vcn - x[3], vce - x[4], vcd - x[5]
        self.i_xy[0] += p.ki_vel_xy * evn * h
        self.i_xy[1] += p.ki_vel_xy * eve * h
        self.i_z += p.ki_vel_z * evd * h
        ilim = 0.5 * g * self.tan_tilt
        self.i_xy[0] = min(max(self.i_xy[0], -ilim), ilim)
        self.i_xy[1] = min(max(self.i_xy[1], -ilim), ilim)
        self.i_z = min(max(self.i_z, -0.5 * g), 0.5 * g)
        acn = at[0] + p.kp_vel_xy * evn + self.i_xy[0]
        ace = at[1] + p.kp_vel_xy * eve + self.i_xy[1]
        acd = at[2] + p.kp_vel_z * evd + self.i_z
        # Thrust vector and lean angles (ArduPilot accel_to_lean_angles).
        gz = min(max(g - acd, 0.1 * g), 0.9 * p.thrust_to_weight * g)
        lim = gz * self.tan_tilt
        ah = math.hypot(acn, ace)
        if ah > lim:
            acn, ace = acn / ah * lim, ace / ah * lim
        cy, sy = math.cos(x[10]), math.sin(x[10])
        a_fwd = cy * acn + sy * ace
        a_right = -sy * acn + cy * ace
        pitch_c = math.atan(-a_fwd / gz)
        roll_c = math.atan(a_right * math.cos(pitch_c) / gz)
        thrust_c = gz / (math.cos(roll_c) * math.cos(pitch_c))
        thrust_c = min(thrust_c, p.thrust_to_weight * g)
        # Yaw.
        rmax = p.yaw_rate_max
        if d.yaw_ned is not None:
            self.yaw_t = d.yaw_ned
            rate_c = min(max(4.5 * _wrap_pi(d.yaw_ned - x[10]), -1.05), 1.05)
        else:
            rate_c = min(max(d.yaw_rate_ned, -rmax), rmax)
            self.yaw_t = x[10]
        # The rate target slews at ATC_ACCEL_Y_MAX (attitude input shaping).
        lim = p.yaw_accel_max * h
        rate_c = self.rate_t + min(max(rate_c - self.rate_t, -lim), lim)
        self.rate_t = rate_c
        return roll_c, pitch_c, rate_c, thrust_c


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
    """Seeded Gaussian measurement noise on what the autopilot reports."""

    def __init__(self, p: NoiseParams) -> None:
        self.p = p
        self.rng = random.Random(p.seed)

    def _n(self, std: float) -> float:
        return self.rng.gauss(0.0, std) if std > 0.0 else 0.0

    def measure(self, tr: VehicleTruth) -> VehicleTruth:
        p = self.p
        if p.pos_std == 0.0 and p.vel_std == 0.0 and p.att_std == 0.0:
            return tr
        n = self._n
        return VehicleTruth(
            tr.t_s, tuple(a + n(p.pos_std) for a in tr.pos_ned),
            tuple(a + n(p.vel_std) for a in tr.vel_ned), tr.accel_ned,
            tr.roll + n(p.att_std), tr.pitch + n(p.att_std), _wrap_pi(tr.yaw + n(p.att_std)),
            tr.rates_frd, tr.thrust_ratio, tr.landed)


class Vehicle:
    """Inner loop + plant + wind, stepped at the fixed physics rate.

    ``advance_to(t, demand)`` takes whole steps up to ``t``; the time is an
    integer step count times ``h``, so the same inputs give the same floats.
    """

    def __init__(self, p: DynamicsParams, wind: WindParams | None = None,
                 yaw0: float = 0.0) -> None:
        self.p = p
        self.c = coeffs(p)
        self.h = 1.0 / p.physics_rate_hz
        self.steps = 0
        self.x = [0.0] * N_STATE
        self.x[YAW] = yaw0
        self.inner = InnerLoop(p)
        self.inner.reset((0.0, 0.0, 0.0), yaw0)
        self.wind = Wind(wind or WindParams())
        self.landed = True
        self.u = (0.0, 0.0, 0.0, 0.0)
        self._truth: VehicleTruth | None = None
        self._truth_step = -1

    @property
    def t(self) -> float:
        return self.steps * self.h

    def set_params(self, p: DynamicsParams) -> None:
        """Live parameter change (PARAM_SET): keep the state, swap constants."""
        self.p = p
        self.c = coeffs(p)
        self.inner.p = p
        self.inner.tan_tilt = math.tan(math.radians(p.tilt_max_deg))

    def step(self, d: Demand) -> None:
        h = self.h
        x = self.x
        u4 = self.inner.step(d, x, h)
        self.u = u4
        w = self.wind.step(h)
        x = rk4_step(self.steps * h, x, (u4[0], u4[1], u4[2], u4[3], w[0], w[1], w[2]), self.c, h)
        # Ground contact: no penetration; on the ground without lift it sits still, level.
        if x[PD] >= 0.0:
            lift = x[THRUST] * math.cos(x[ROLL]) * math.cos(x[PITCH])
            x[PD] = 0.0
            if x[VD] > 0.0:
                x[VD] = 0.0
            if lift <= self.c.g:
                x[VN] = x[VE] = x[VD] = 0.0
                x[ROLL] = x[PITCH] = x[ROLL_RATE] = x[PITCH_RATE] = 0.0
                self.landed = True
                if d.kind in ("off", "ground"):
                    x[YAW_RATE] = 0.0
            else:
                self.landed = False
        else:
            self.landed = False
        self.x = x
        self.steps += 1
        self._truth = None

    def advance_to(self, t_s: float, d: Demand) -> None:
        target = int(math.floor(t_s / self.h + 1e-9))
        while self.steps < target:
            self.step(d)

    def truth(self) -> VehicleTruth:
        if self._truth is not None and self._truth_step == self.steps:
            return self._truth
        self._truth = tr = self._make_truth()
        self._truth_step = self.steps
        return tr

    def _make_truth(self) -> VehicleTruth:
        x = self.x
        c = self.c
        # Body rates FRD from Euler rates (small-angle-exact enough for telemetry).
        cr, sr = math.cos(x[ROLL]), math.sin(x[ROLL])
        cp = math.cos(x[PITCH])
        rates = (x[ROLL_RATE] - math.sin(x[PITCH]) * x[YAW_RATE],
                 cr * x[PITCH_RATE] + sr * cp * x[YAW_RATE],
                 -sr * x[PITCH_RATE] + cr * cp * x[YAW_RATE])
        acc = f(self.t, x, (*self.u, 0.0, 0.0, 0.0), c)
        return VehicleTruth(self.t, (x[0], x[1], x[2]), (x[3], x[4], x[5]),
                            (acc[3], acc[4], acc[5]), x[ROLL], x[PITCH], _wrap_pi(x[YAW]),
                            rates, min(max(x[THRUST] / c.thrust_max, 0.0), 1.0), self.landed)
