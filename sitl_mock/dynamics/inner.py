"""The autopilot's inner loops: setpoint shaping, position/velocity PID, lean angles, yaw."""

from __future__ import annotations

import math

from sitl_mock.config import DynamicsParams
from sitl_mock.dynamics.state import Demand, Vec3, wrap_pi

__all__ = ["sqrt_controller", "lean_angles", "InnerLoop"]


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


def lean_angles(an: float, ae: float, yaw: float, gz: float) -> tuple[float, float]:
    """(roll, pitch) that tilt a thrust of vertical part ``gz`` (m/s^2) to give the
    horizontal acceleration (an, ae) NED at heading ``yaw`` (accel_to_lean_angles)."""
    cy, sy = math.cos(yaw), math.sin(yaw)
    a_fwd = cy * an + sy * ae
    a_right = -sy * an + cy * ae
    pitch = math.atan(-a_fwd / gz)
    return math.atan(a_right * math.cos(pitch) / gz), pitch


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
        self.vin = [0.0, 0.0, 0.0]        # the velocity input, advanced by its acceleration
        self.stamp = None

    def target(self) -> tuple[Vec3, Vec3, Vec3]:
        return tuple(self.pt), tuple(self.vt), tuple(self.at)

    def _shape_xy(self, vdn: float, vde: float, h: float, an: float = 0.0, ae: float = 0.0) -> None:
        """ArduPilot's shape_vel_accel_xy: the acceleration that closes the
        velocity error (sqrt controller, at most accel_max), plus the input's
        acceleration (feedforward), reached at most at jerk_max."""
        p, vt, at = self.p, self.vt, self.at
        amax, jmax = p.accel_xy_max, p.jerk_xy_max
        en, ee = vdn - vt[0], vde - vt[1]
        err = math.hypot(en, ee)
        if err > 0.0:
            mag = min(sqrt_controller(err, jmax / amax, jmax), amax)
            dn, de = en / err * mag, ee / err * mag
        else:
            dn = de = 0.0
        dn, de = dn + an, de + ae
        jn, je = dn - at[0], de - at[1]
        jm = math.hypot(jn, je)
        lim = jmax * h
        if jm > lim:
            jn, je = jn / jm * lim, je / jm * lim
        at[0] += jn
        at[1] += je
        vt[0] += at[0] * h
        vt[1] += at[1] * h

    def _shape_z(self, vdd: float, h: float, ad: float = 0.0) -> None:
        p, vt, at = self.p, self.vt, self.at
        amax, jmax = p.accel_z_max, p.jerk_z_max
        d = min(max(sqrt_controller(vdd - vt[2], jmax / amax, jmax), -amax), amax) + ad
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
            acc = (0.0, 0.0, 0.0)
            if d.kind == "vel":
                # input_vel_accel: the input velocity moves on by its acceleration
                # every loop until the next setpoint replaces it.
                if d.stamp is None or d.stamp != self.stamp:
                    self.stamp, self.vin = d.stamp, list(d.vel_ned)
                acc = d.accel_ned
                vdn, vde, vdd = self.vin
                self.vin = [self.vin[0] + acc[0] * h, self.vin[1] + acc[1] * h, self.vin[2] + acc[2] * h]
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
            self._shape_xy(vdn, vde, h, acc[0], acc[1])
            self._shape_z(vdd, h, acc[2])
        pt[0] += vt[0] * h
        pt[1] += vt[1] * h
        pt[2] += vt[2] * h
        # Position -> velocity -> acceleration.
        vcn = vt[0] + p.kp_pos_xy * (pt[0] - x[0])
        vce = vt[1] + p.kp_pos_xy * (pt[1] - x[1])
        vcd = vt[2] + p.kp_pos_z * (pt[2] - x[2])
        ve_err = d.vel_est_err                # the loop regulates the estimated velocity
        evn, eve, evd = vcn - x[3] - ve_err[0], vce - x[4] - ve_err[1], vcd - x[5] - ve_err[2]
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
        roll_c, pitch_c = lean_angles(acn, ace, x[10], gz)
        thrust_c = gz / (math.cos(roll_c) * math.cos(pitch_c))
        thrust_c = min(thrust_c, p.thrust_to_weight * g)
        # Yaw.
        rmax = p.yaw_rate_max
        if d.yaw_ned is not None:
            self.yaw_t = d.yaw_ned
            rate_c = min(max(4.5 * wrap_pi(d.yaw_ned - x[10]), -1.05), 1.05)
        else:
            rate_c = min(max(d.yaw_rate_ned, -rmax), rmax)
            self.yaw_t = x[10]
        # The rate target slews at ATC_ACCEL_Y_MAX (attitude input shaping).
        lim = p.yaw_accel_max * h
        rate_c = self.rate_t + min(max(rate_c - self.rate_t, -lim), lim)
        self.rate_t = rate_c
        return roll_c, pitch_c, rate_c, thrust_c
