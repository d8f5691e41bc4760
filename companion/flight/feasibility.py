"""Can this mission be flown? The trajectory against the vehicle and the arm (``amm check``), pure.

The law is flown step by step at the control rate under perfect velocity
tracking (the paper's assumption: the vehicle and the joints move exactly
as commanded), from the trajectory's start with the arm in its mission
posture, so the redundancy (W, W_corr, the null space, the joint-rate cut at
the limits) is resolved as in flight. The vehicle's heading when tracking
starts is not known before it is connected, so the law is flown from four
headings 90 degrees apart and each row keeps its worst. The lead
(``gains.t_lead_s``) is left out: it offsets an inner loop's lag, which
perfect tracking does not have. Along the way each row keeps its peak:

* ``take-off``: the take-off altitude inside the fence;
* ``go-to-start``: the straight flight from the take-off point to the
  trajectory's start (vehicle and end effector inside the fence, the
  lookahead included) and its time against ``failsafe.phase_timeout_s``;
* ``speed``: the vehicle's horizontal and vertical speed (the law's
  command before the limiter) against ``limits.vel_max_flu`` (horizontal:
  the smaller of its two, so at any heading);
* ``yaw rate`` and ``joint rates`` against their limits;
* ``acceleration``: the vehicle's (the change of its velocity command)
  against ``limits.accel_ff_max``, what the inner loop follows (ArduCopter's
  WPNAV_ACCEL default; the feedforward is cut there);
* ``joints``: the arm's margin to its joint limits (``arm`` and
  ``servos.joints``); a joint the law had to stop at a limit fails;
* ``error``: the end effector's error under perfect tracking (the reach:
  a path the arm and vehicle cannot follow within their limits shows here);
* ``fence``: the vehicle and the end effector along the path, the lookahead
  included (a trajectory shifted to where it is handed over: its extent).

The verdict's ``first`` is the first limit broken in the flight's order
(take-off, go-to-start, then tracking by time), with where and the value.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from companion.core import geofence
from companion.core.control import reference
from companion.core.frames import flu_to_enu
from companion.core.kinematics import configuration_rate
from companion.flight import servo

HEADINGS_DEG = (0.0, 90.0, 180.0, 270.0)
#: The end effector's error under perfect tracking beyond which the path is not followed (m).
ERROR_TOL_M = 0.02
PHASE_ORDER = {"take-off": 0, "go-to-start": 1, "tracking": 2}


@dataclass
class Row:
    """One line of the table: the worst value of a quantity against its limit."""
    check: str
    key: str                       # the configuration key of the limit
    unit: str
    limit: float
    value: float = 0.0
    at: str = ""                   # where the worst is ("t = 12.30 s", "heading 90 deg")
    higher_is_worse: bool = True
    broken: tuple | None = None    # (phase, t, text) of the first violation
    note: str = ""

    @property
    def ok(self) -> bool:
        return self.broken is None

    def see(self, value: float, at, phase: str = "tracking", t: float = 0.0, text=None) -> None:
        """A sample: ``at`` the place (text, or (t, heading) formatted only when kept),
        ``text`` the violation's sentence (or a function of the place making it)."""
        worse = value > self.value if self.higher_is_worse else value < self.value
        if worse or not self.at:
            self.value, self.at = value, _where(at)
        bad = (value > self.limit or not math.isfinite(value)) if self.higher_is_worse else value < self.limit
        if bad and (self.broken is None or (PHASE_ORDER[phase], t) < (PHASE_ORDER[self.broken[0]], self.broken[1])):
            where = _where(at)
            text = text(where) if callable(text) else text
            self.broken = (phase, t, text or f"{self.check} {value:.4g} {self.unit} at {where} "
                                             f"exceeds {self.key} = {self.limit:g} {self.unit}")

    def fail(self, phase: str, t: float, text: str, at: str) -> None:
        if self.broken is None or (PHASE_ORDER[phase], t) < (PHASE_ORDER[self.broken[0]], self.broken[1]):
            self.broken = (phase, t, text)
            self.at = self.at or at

    def as_dict(self) -> dict:
        return {"check": self.check, "key": self.key, "unit": self.unit, "limit": self.limit,
                "value": self.value, "at": self.at, "ok": self.ok, "note": self.note,
                "problem": self.broken[2] if self.broken else ""}


def _where(at) -> str:
    return at if isinstance(at, str) else f"t = {at[0]:.2f} s, heading {at[1]:g} deg"


@dataclass
class Verdict:
    rows: list
    duration_s: float
    steps: int
    shifted: bool
    first: Row | None = field(default=None)

    @property
    def feasible(self) -> bool:
        return self.first is None

    @property
    def problem(self) -> str:
        return "" if self.first is None else self.first.broken[2]

    def as_dict(self) -> dict:
        return {"feasible": self.feasible, "duration_s": self.duration_s, "steps": self.steps,
                "shifted": self.shifted, "headings_deg": list(HEADINGS_DEG),
                "first": None if self.first is None else {"check": self.first.check, "key": self.first.key,
                                                          "problem": self.problem},
                "rows": [r.as_dict() for r in self.rows]}


def _joint_range(cfg) -> tuple[tuple, tuple]:
    lo, hi = list(cfg.arm.joint_min), list(cfg.arm.joint_max)
    for j, cal in enumerate(cfg.servos.joints[:3]):
        lo[j], hi[j] = max(lo[j], cal.min_rad), min(hi[j], cal.max_rad)
    return tuple(lo), tuple(hi)


def _start_q(core, h_start, psi: float, posture) -> tuple:
    """The configuration with the arm in ``posture``, heading ``psi``, the end effector at ``h_start``."""
    h0 = core.forward((0.0, 0.0, 0.0, psi, *posture))
    return (h_start[0] - h0[0], h_start[1] - h0[1], h_start[2] - h0[2], psi, *posture)


def _inside(fence_cfg, vehicle, vel, tip) -> str:
    """'' when the vehicle and the end effector are inside the fence, now and ahead along
    the velocity (the runtime fence's lookahead point), else what leaves it."""
    ahead = geofence.ahead(vehicle, vel, fence_cfg)
    tip_ahead = tuple(a + (b - c) for a, b, c in zip(tip, ahead, vehicle))
    later = f" {fence_cfg.lookahead_s:g} s ahead"
    for what, point in (("vehicle", vehicle), ("end effector", tip), ("vehicle" + later, ahead),
                        ("end effector" + later, tip_ahead)):
        why = geofence.outside(point, fence_cfg)
        if why:
            return f"{what} {why}"
    return ""


def goto_time_s(distance: float, ms) -> float:
    """The go-to-start's time: speed-capped approach, the proportional tail to the
    tolerance, and the settling window (the phase's own rule)."""
    v, g, tol = ms.goto_speed_mps, ms.goto_gain, ms.goto_tolerance_m
    knee = v / g                        # beyond this distance the speed is capped
    tail = (1.0 / g) * math.log(max(min(distance, knee), tol) / tol)
    return max(distance - knee, 0.0) / v + tail + ms.goto_settle_s


def check(cfg, core, duration_s: float, shifted: bool, service: bool = False) -> Verdict:
    """The table for ``cfg``'s mission (``core``: the flight's core; ``shifted``: the trajectory
    starts where the end effector is when tracking starts; ``service``: amm serve, no take-off)."""
    lim, ms, fence = cfg.limits, cfg.mission, cfg.geofence
    dt = 1.0 / cfg.rate.control_hz
    n = max(1, int(math.ceil(duration_s / dt - 1e-9)))
    lo, hi = _joint_range(cfg)
    posture = servo.clamp_posture(ms.arm_posture_rad, cfg.servos.joints)
    traj = core.trajectory
    h_start = traj.at(0.0)[0]
    vh_max = min(lim.vel_max_flu[0], lim.vel_max_flu[1])
    rows = {
        "take-off": Row("take-off altitude", "mission.takeoff_alt_m", "m",
                        fence.max_enu_m[2] if fence.enabled else math.inf),
        "go-to-start": Row("go-to-start time", "failsafe.phase_timeout_s", "s", cfg.failsafe.phase_timeout_s),
        "speed_h": Row("vehicle speed, horizontal", "limits.vel_max_flu[0:2]", "m/s", vh_max),
        "speed_v": Row("vehicle speed, vertical", "limits.vel_max_flu[2]", "m/s", lim.vel_max_flu[2]),
        "yaw": Row("yaw rate", "limits.yaw_rate_max", "rad/s", lim.yaw_rate_max),
        "joint_rate": Row("joint rate / its limit", "limits.joint_rate_max", "", 1.0),
        "accel": Row("vehicle acceleration", "limits.accel_ff_max", "m/s^2", lim.accel_ff_max),
        "joints": Row("joint margin to its limits", "arm.joint_min/joint_max", "rad", 0.0, higher_is_worse=False),
        "error": Row("error under perfect tracking", "(reach)", "m", ERROR_TOL_M),
        "fence": Row("fence", "geofence", "", 0.0),
    }
    if not math.isfinite(sum(h_start)):
        rows["error"].fail("tracking", 0.0, "the trajectory's start is not finite", "t = 0.00 s")
    _check_takeoff_and_goto(cfg, core, rows, h_start, posture, shifted, service)
    for deg in HEADINGS_DEG:
        _fly(cfg, core, rows, _start_q(core, h_start, math.radians(deg), posture), dt, n, lo, hi, deg, shifted)
    if shifted:
        _check_extent(cfg, traj, rows["fence"], duration_s)
    out = list(rows.values())
    broken = [r for r in out if not r.ok]
    first = min(broken, key=lambda r: (PHASE_ORDER[r.broken[0]], r.broken[1])) if broken else None
    return Verdict(out, duration_s, n + 1, shifted, first)


def _check_takeoff_and_goto(cfg, core, rows, h_start, posture, shifted: bool, service: bool) -> None:
    ms, fence = cfg.mission, cfg.geofence
    take, goto = rows["take-off"], rows["go-to-start"]
    if service:
        take.note = goto.note = "amm serve: the pilot hands over in the air"
        take.value, take.at, goto.at = math.nan, "n/a", "n/a"
        goto.value = math.nan
        return
    alt = ms.takeoff_alt_m
    take.see(alt, "home", "take-off", 0.0,
             f"take-off to {alt:g} m leaves the fence (z from {fence.min_enu_m[2]:g} to {fence.max_enu_m[2]:g} m)")
    if fence.enabled and alt <= fence.min_enu_m[2]:
        take.fail("take-off", 0.0, f"take-off to {alt:g} m is below the fence's {fence.min_enu_m[2]:g} m", "home")
    worst_t = 0.0
    for deg in HEADINGS_DEG:
        psi = math.radians(deg)
        a = (0.0, 0.0, alt, psi, *posture)
        b = _start_q(core, h_start, psi, posture)
        dist = math.dist(core.forward(a), h_start)
        t_goto = goto_time_s(dist, ms)
        worst_t = max(worst_t, t_goto)
        goto.see(t_goto, f"{dist:.2f} m at {ms.goto_speed_mps:g} m/s", "go-to-start", 0.0,
                 f"the go-to-start ({dist:.2f} m at {ms.goto_speed_mps:g} m/s) takes {t_goto:.1f} s, over "
                 f"failsafe.phase_timeout_s = {cfg.failsafe.phase_timeout_s:g} s")
        if not fence.enabled:
            continue
        steps = max(2, int(dist / 0.05))
        vel = tuple((bb - aa) / max(dist, 1e-9) * min(ms.goto_speed_mps, dist) for aa, bb in zip(a[:3], b[:3]))
        for k in range(steps + 1):
            s = k / steps
            q = tuple(aa + s * (bb - aa) for aa, bb in zip(a, b))
            why = _inside(fence, q[:3], vel if k < steps else (0.0, 0.0, 0.0), core.forward(q))
            if why:
                t_at = s * dist / ms.goto_speed_mps
                rows["fence"].fail("go-to-start", t_at, f"the go-to-start leaves the fence at t = {t_at:.1f} s "
                                   f"after take-off (heading {deg:g} deg): {why}", "go-to-start")
                break


def _fly(cfg, core, rows, q, dt: float, n: int, lo, hi, deg: float, shifted: bool) -> None:
    """The law step by step under perfect velocity tracking from ``q`` (one heading)."""
    traj, fence = core.trajectory, cfg.geofence
    jr = cfg.limits.joint_rate_max
    prev_vel = None
    fence_done = shifted or not fence.enabled
    cut_seen = False
    for k in range(n + 1):
        t = k * dt
        at = (t, deg)
        h_d, hdot_d = reference(traj, t, 0.0)
        out = core.control(q, h_d, hdot_d, dt)
        if not out.ok:
            rows["error"].fail("tracking", t, f"the law holds at {_where(at)}: {out.reason}", _where(at))
            return
        u = out.v_law
        rows["speed_h"].see(math.hypot(u[0], u[1]), at, t=t)
        rows["speed_v"].see(abs(u[2]), at, t=t)
        rows["yaw"].see(abs(u[3]), at, t=t)
        ratio, j = max((abs(u[4 + i]) / jr[i], i) for i in range(3))
        rows["joint_rate"].see(ratio, at, t=t, text=lambda w: f"joint q{j + 1} rate {abs(u[4 + j]):.4g} rad/s at {w} "
                                                              f"exceeds limits.joint_rate_max[{j}] = {jr[j]:g} rad/s")
        err = math.sqrt(sum(x * x for x in out.e))
        rows["error"].see(err, at, t=t, text=lambda w: f"the end effector falls {err:.3f} m behind the path at {w} "
                                                      "(perfect tracking: beyond the vehicle's and the arm's reach)")
        margin, j = min((min(q[4 + i] - lo[i], hi[i] - q[4 + i]), i) for i in range(3))
        rows["joints"].see(margin, at, t=t, text=lambda w: f"joint q{j + 1} at {q[4 + j]:.3f} rad leaves its "
                                                          f"range [{lo[j]:g}, {hi[j]:g}] rad at {w}")
        if out.joint_cut and not cut_seen:
            cut_seen = True
            j = min(range(3), key=lambda i: min(q[4 + i] - lo[i], hi[i] - q[4 + i]))
            rows["joints"].fail("tracking", t, f"joint q{j + 1} stopped at its limit ({q[4 + j]:.3f} rad, range "
                                f"[{lo[j]:g}, {hi[j]:g}] rad) at {_where(at)}", _where(at))
        vel = flu_to_enu(out.v[0:3], q[3])
        if prev_vel is not None:
            acc = math.sqrt(sum((a - b) ** 2 for a, b in zip(vel, prev_vel))) / dt
            rows["accel"].see(acc, at, t=t)
        prev_vel = vel
        if not fence_done:
            why = _inside(fence, q[:3], vel, out.h)
            if why:
                fence_done = True
                rows["fence"].fail("tracking", t, f"the trajectory leaves the fence at t = {t:.1f} s "
                                   f"(heading {deg:g} deg): {why}", _where(at))
        rate = configuration_rate(q, out.v)
        q = tuple(a + r * dt for a, r in zip(q, rate))
        q = q[:4] + tuple(min(max(x, lo[i]), hi[i]) for i, x in enumerate(q[4:]))


def _check_extent(cfg, traj, row: Row, duration_s: float) -> None:
    """A shifted trajectory starts where it is handed over: only its size can be checked."""
    fence = cfg.geofence
    if not fence.enabled:
        return
    n = max(2, int(duration_s / 0.1))
    pts = [traj.at(k * duration_s / n)[0] for k in range(n + 1)]
    for i, axis in enumerate("xyz"):
        extent = max(p[i] for p in pts) - min(p[i] for p in pts)
        size = fence.max_enu_m[i] - fence.min_enu_m[i]
        if not extent <= size:
            row.fail("tracking", 0.0, f"the trajectory spans {extent:.2f} m in {axis}, more than the fence's "
                                      f"{size:.2f} m: it leaves the fence wherever it starts", "extent")
            return
    row.note = "shifted to the hand-over point: its extent fits the fence"


def table(verdict: Verdict) -> str:
    """The verdict as a text table: one row per check, its worst value (and where), the limit and its key."""
    head = f"{'check':<28} {'worst':>10} {'limit':>8} {'unit':<6} {'ok':<3} {'limit key':<26} worst at"
    lines = [head, "-" * len(head)]
    for r in verdict.rows:
        if r.check == "fence":
            value, limit = ("inside" if r.ok else "leaves"), ""
        else:
            value = "n/a" if r.at == "n/a" else f"{r.value:.4g}"
            limit = f"{r.limit:g}"
        lines.append(f"{r.check:<28} {value:>10} {limit:>8} {r.unit:<6} {'yes' if r.ok else 'NO':<3} "
                     f"{r.key:<26} {r.note or r.at}")
    lines.append("-" * len(head))
    lines.append(f"{verdict.steps} steps of {verdict.duration_s:g} s from {len(HEADINGS_DEG)} headings: "
                 + ("feasible" if verdict.feasible else f"INFEASIBLE: {verdict.problem}"))
    return "\n".join(lines)
