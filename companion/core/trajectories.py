"""Desired end-effector trajectories: h_d(t), hdot_d(t) and hddot_d(t), all analytic.

Each trajectory is a small frozen object with ``at(t) -> (h_d, hdot_d)``
(ENU, m and m/s), ``accel(t) -> hddot_d`` (m/s^2, the acceleration
feedforward's source) and ``start()`` (= h_d(0)). ``shifted(offset)`` translates
any of them, which is how the service runs a trajectory from wherever the
end effector is when control is handed over. ``duration_s`` is the natural
length (the waypoint list's), or ``None`` for an endless pattern. Their
parameters are the ``[trajectory]`` section's objects (any object with
those fields: the core does not import the settings).
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass


Vec3 = tuple[float, float, float]
Sample = tuple[Vec3, Vec3]


class _Base:
    duration_s: float | None = None

    def at(self, t: float) -> Sample:  # pragma: no cover - interface
        raise NotImplementedError

    def accel(self, t: float) -> Vec3:  # pragma: no cover - interface
        raise NotImplementedError

    def start(self) -> Vec3:
        return self.at(0.0)[0]

    def shifted(self, offset: Vec3) -> "Shifted":
        return Shifted(self, tuple(float(o) for o in offset))


@dataclass(frozen=True)
class Shifted(_Base):
    base: _Base
    offset: Vec3

    @property
    def duration_s(self) -> float | None:  # type: ignore[override]
        return self.base.duration_s

    def at(self, t: float) -> Sample:
        h, hd = self.base.at(t)
        o = self.offset
        return (h[0] + o[0], h[1] + o[1], h[2] + o[2]), hd

    def accel(self, t: float) -> Vec3:
        return self.base.accel(t)


@dataclass(frozen=True)
class Saddle(_Base):
    p: object            # the [trajectory.saddle] parameters (settings' SaddleParams)

    def at(self, t: float) -> Sample:
        p = self.p
        sy, cy = math.sin(p.y_omega * t), math.cos(p.y_omega * t)
        sz, cz = math.sin(p.z_omega * t), math.cos(p.z_omega * t)
        h = (p.x0 + p.x_rate * t, p.y0 + p.y_amp * sy, p.z0 + p.z_amp * sz)
        hd = (p.x_rate, p.y_amp * p.y_omega * cy, p.z_amp * p.z_omega * cz)
        return h, hd

    def accel(self, t: float) -> Vec3:
        p = self.p
        return (0.0, -p.y_amp * p.y_omega ** 2 * math.sin(p.y_omega * t),
                -p.z_amp * p.z_omega ** 2 * math.sin(p.z_omega * t))


@dataclass(frozen=True)
class Hover(_Base):
    p: object            # the [trajectory.hover] parameters (settings' HoverParams)

    def at(self, t: float) -> Sample:
        x, y, z = self.p.point
        return (x, y, z), (0.0, 0.0, 0.0)

    def accel(self, t: float) -> Vec3:
        return (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class Circle(_Base):
    """Starts at centre + (radius, 0, 0); counter-clockwise seen from above unless clockwise."""
    p: object            # the [trajectory.circle] parameters (settings' CircleParams)

    def at(self, t: float) -> Sample:
        p = self.p
        w = (-1.0 if p.clockwise else 1.0) * 2.0 * math.pi / p.period_s
        c, s = math.cos(w * t), math.sin(w * t)
        cx, cy, cz = p.center
        return (cx + p.radius * c, cy + p.radius * s, cz), (-p.radius * w * s, p.radius * w * c, 0.0)

    def accel(self, t: float) -> Vec3:
        p = self.p
        w = (-1.0 if p.clockwise else 1.0) * 2.0 * math.pi / p.period_s
        k = -p.radius * w * w
        return (k * math.cos(w * t), k * math.sin(w * t), 0.0)


@dataclass(frozen=True)
class Lemniscate(_Base):
    p: object            # the [trajectory.lemniscate] parameters (settings' LemniscateParams)

    def at(self, t: float) -> Sample:
        p = self.p
        w = 2.0 * math.pi / p.period_s
        a = p.half_width
        s, c = math.sin(w * t), math.cos(w * t)
        s2, c2 = math.sin(2.0 * w * t), math.cos(2.0 * w * t)
        cx, cy, cz = p.center
        # sin(wt) cos(wt) = sin(2wt) / 2
        return (cx + a * s, cy + 0.5 * a * s2, cz), (a * w * c, a * w * c2, 0.0)

    def accel(self, t: float) -> Vec3:
        w = 2.0 * math.pi / self.p.period_s
        a = self.p.half_width
        return (-a * w * w * math.sin(w * t), -2.0 * a * w * w * math.sin(2.0 * w * t), 0.0)


def min_jerk(tau: float) -> tuple[float, float]:
    """Minimum-jerk blend s(tau) and ds/dtau on [0, 1] (zero velocity and acceleration at both ends)."""
    tau = min(max(tau, 0.0), 1.0)
    t2 = tau * tau
    return t2 * tau * (10.0 - 15.0 * tau + 6.0 * t2), 30.0 * t2 * (1.0 - tau) * (1.0 - tau)


def min_jerk_dd(tau: float) -> float:
    """d2s/dtau2 of :func:`min_jerk` (zero at both ends)."""
    tau = min(max(tau, 0.0), 1.0)
    return 60.0 * tau * (1.0 - tau) * (1.0 - 2.0 * tau)


@dataclass(frozen=True)
class Waypoints(_Base):
    """Minimum-jerk segments between consecutive points; holds the last one."""
    points: tuple[Vec3, ...]
    times: tuple[float, ...]  # start time of each point, times[0] = 0

    @classmethod
    def from_params(cls, p) -> "Waypoints":
        pts = tuple(tuple(float(c) for c in pt) for pt in p.points)
        times = [0.0]
        for a, b in zip(pts, pts[1:]):
            times.append(times[-1] + max(math.dist(a, b) / p.mean_speed, p.min_segment_s))
        return cls(pts, tuple(times))

    @property
    def duration_s(self) -> float:  # type: ignore[override]
        return self.times[-1]

    def _segment(self, t: float) -> int:
        times, i = self.times, 0
        while i + 2 < len(times) and t >= times[i + 1]:
            i += 1
        return i

    def accel(self, t: float) -> Vec3:
        if t >= self.times[-1] or t < 0.0:
            return (0.0, 0.0, 0.0)
        i = self._segment(t)
        t0, t1 = self.times[i], self.times[i + 1]
        k = min_jerk_dd((t - t0) / (t1 - t0)) / (t1 - t0) ** 2
        a, b = self.points[i], self.points[i + 1]
        return tuple(k * (pb - pa) for pa, pb in zip(a, b))

    def at(self, t: float) -> Sample:
        times, pts = self.times, self.points
        if t >= times[-1]:
            return pts[-1], (0.0, 0.0, 0.0)
        i = self._segment(t)
        t0, t1 = times[i], times[i + 1]
        a, b = pts[i], pts[i + 1]
        s, ds = min_jerk((t - t0) / (t1 - t0))
        ds /= (t1 - t0)
        return (tuple(pa + s * (pb - pa) for pa, pb in zip(a, b)),
                tuple(ds * (pb - pa) for pa, pb in zip(a, b)))


#: The spline's degree: 5 (quintic), so position, velocity, acceleration, jerk and snap are
#: continuous (docs/missions.md: why not a cubic).
SPLINE_DEGREE = 5


def _horner(coeffs: tuple, s: float) -> float:
    acc = 0.0
    for c in coeffs:
        acc = acc * s + c
    return acc


def _derivative(coeffs: tuple) -> tuple:
    """Coefficients (highest power first) of the derivative of a polynomial."""
    n = len(coeffs) - 1
    return tuple(c * (n - i) for i, c in enumerate(coeffs[:-1]))


@dataclass(frozen=True)
class Spline(_Base):
    """A piecewise polynomial through samples, held at its first and last points
    outside them (zero velocity and acceleration there, as the waypoints).

    ``breaks`` the segments' start times (from 0) and the end, ``pieces[i][axis]``
    the position polynomial of segment i (highest power first, in t - breaks[i]).
    Made by :func:`spline_through`; evaluated in plain floats (a bisection and three
    Horner sums per call: no numpy in a cycle)."""
    breaks: tuple[float, ...]
    pieces: tuple[tuple[tuple[float, ...], ...], ...]
    yaw: tuple[float, ...] | None = None     # the samples' yaw column, if any (not flown: docs/missions.md)

    def __post_init__(self) -> None:
        vel = tuple(tuple(_derivative(c) for c in p) for p in self.pieces)
        object.__setattr__(self, "_vel", vel)
        object.__setattr__(self, "_acc", tuple(tuple(_derivative(c) for c in p) for p in vel))

    @property
    def duration_s(self) -> float:  # type: ignore[override]
        return self.breaks[-1]

    def _locate(self, t: float) -> tuple[int, float] | None:
        b = self.breaks
        if not t > 0.0:
            return None if t < 0.0 else (0, 0.0)
        if t >= b[-1]:
            return None
        i = min(bisect.bisect_right(b, t) - 1, len(self.pieces) - 1)
        return i, t - b[i]

    def _end(self, t: float) -> Vec3:
        piece = self.pieces[0] if t <= 0.0 else self.pieces[-1]
        s = 0.0 if t <= 0.0 else self.breaks[-1] - self.breaks[-2]
        return tuple(_horner(c, s) for c in piece)

    def at(self, t: float) -> Sample:
        where = self._locate(t)
        if where is None:
            return self._end(t), (0.0, 0.0, 0.0)
        i, s = where
        return (tuple(_horner(c, s) for c in self.pieces[i]),
                tuple(_horner(c, s) for c in self._vel[i]))

    def accel(self, t: float) -> Vec3:
        where = self._locate(t)
        if where is None:
            return (0.0, 0.0, 0.0)
        i, s = where
        return tuple(_horner(c, s) for c in self._acc[i])


def spline_through(t: tuple[float, ...], xyz: tuple[Vec3, ...], yaw: tuple[float, ...] | None = None,
                   degree: int = SPLINE_DEGREE) -> Spline:
    """The interpolating spline of ``degree`` through ``xyz`` at the increasing times ``t``
    (shifted to start at 0): scipy's ``make_interp_spline`` (not-a-knot ends), converted
    once to per-segment polynomials. Needs at least ``degree + 1`` samples."""
    from scipy.interpolate import PPoly, make_interp_spline   # only for a trajectory from samples
    t0 = t[0]
    times = [ti - t0 for ti in t]
    axes = []
    for axis in range(3):
        pp = PPoly.from_spline(make_interp_spline(times, [p[axis] for p in xyz], k=degree))
        axes.append(pp)
    x = axes[0].x
    keep = [i for i in range(len(x) - 1) if x[i + 1] > x[i]]      # drop the end knots' empty intervals
    breaks = tuple(float(x[i]) for i in keep) + (float(times[-1]),)
    pieces = tuple(tuple(tuple(float(c) for c in pp.c[:, i]) for pp in axes) for i in keep)
    return Spline(breaks, pieces, None if yaw is None else tuple(float(y) for y in yaw))


@dataclass(frozen=True)
class FromCallable(_Base):
    """A trajectory given by a function ``f(t) -> (position, velocity, acceleration)``
    (three 3-sequences, ENU m, m/s, m/s^2). Nothing raises here: a call that raises
    or returns something else gives NaN, which the law turns into a hold with its reason."""
    function: object
    name: str = ""
    duration: float | None = None

    @property
    def duration_s(self) -> float | None:  # type: ignore[override]
        return self.duration

    def sample(self, t: float) -> tuple[Vec3, Vec3, Vec3]:
        try:
            p, v, a = self.function(t)
            out = tuple(tuple(float(c) for c in vec) for vec in (p, v, a))
            if all(len(vec) == 3 for vec in out):
                return out
        except Exception:       # a user's function: any failure is a non-finite sample
            pass
        return (NAN3, NAN3, NAN3)

    def at(self, t: float) -> Sample:
        p, v, _a = self.sample(t)
        return p, v

    def accel(self, t: float) -> Vec3:
        return self.sample(t)[2]


NAN3: Vec3 = (math.nan, math.nan, math.nan)
NAMES = ("saddle", "hover", "circle", "lemniscate", "waypoints", "csv", "python")


def make_trajectory(cfg, name: str | None = None) -> _Base:
    """The trajectory named in the config (or ``name``), with its parameters."""
    name = name or cfg.name
    if name == "saddle":
        return Saddle(cfg.saddle)
    if name == "hover":
        return Hover(cfg.hover)
    if name == "circle":
        return Circle(cfg.circle)
    if name == "lemniscate":
        return Lemniscate(cfg.lemniscate)
    if name == "waypoints":
        return Waypoints.from_params(cfg.waypoints)
    if name == "csv":
        if cfg.csv.spline is None:
            raise ValueError("the csv trajectory has no samples (the settings read trajectory.csv.file)")
        return cfg.csv.spline
    if name == "python":
        if cfg.python.function is None:
            raise ValueError("the python trajectory has no function (the settings import trajectory.python.target)")
        return FromCallable(cfg.python.function, cfg.python.target)
    raise ValueError(f"unknown trajectory {name!r}; expected one of {', '.join(NAMES)}")
