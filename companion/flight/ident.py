"""Online identification of the autopilot's velocity loop, per axis (pure: time is an argument).

The model, per axis (north, east, down velocity; yaw rate), is first order
plus dead time::

    v_meas(s) / v_cmd(s) = G exp(-s D) / (1 + s tau)

fitted from the flight's own setpoints and the autopilot's velocity
estimate. :class:`LagIdentifier` takes the setpoints (:meth:`~LagIdentifier.command`,
NED m/s and rad/s, as they leave) and the telemetry
(:meth:`~LagIdentifier.measure`, :meth:`~LagIdentifier.measure_yaw_rate`),
each with its time on one clock; :meth:`~LagIdentifier.estimate` fits.

Why this design:

- **Bounded memory, next to nothing per cycle.** Each stream is a
  preallocated ring buffer of its last ``capacity`` samples (96 kB for a
  velocity stream by default), so the intake is a few item stores per
  sample (see tests/flight/test_ident.py for the cost); nothing is
  computed until a fit is asked for. ``capacity`` covers ``window_s`` at up
  to ``capacity / window_s`` samples a second (100 Hz by default); at
  higher rates the window is shorter.
- **An output-error fit, not a recursive ARX.** An equation-error (ARX)
  fit of ``y[k+1] = a y[k] + b u[k-d]`` at 50 Hz is biased by telemetry
  noise (``a`` is pulled towards 0, tau comes out short); the output-error
  fit simulates the model from the commands alone and compares it with the
  measurement, so measurement noise averages out. It costs tens of
  milliseconds per axis (plain Python, no numpy: see
  :mod:`companion.flight.lagfit`), so it runs only when asked: the shell
  asks once, after the flight loop (:meth:`LagIdentifier.estimate`).
- **How it is fitted** (:func:`companion.flight.lagfit.fit_fopdt`). Both
  streams are resampled on a uniform grid of step ``h_s`` (the command on
  its nearest grid point and held, the measurement interpolated) over the
  last ``window_s`` after the last gap longer than ``max_gap_s``; then a
  grid search over tau and the dead time, refined.
- **Enough excitation.** An axis is fitted only when its grid holds at
  least ``min_fit_s`` seconds and the command's standard deviation over it
  is at least ``min_command_std`` (m/s or rad/s), and its fit is kept only
  when it explains the telemetry (``fit_nrmse`` at most ``max_nrmse``, 0.3:
  the ArduPilot mock's flights fit to 0.09, the PX4 mock's estimate noise,
  as large as the saddle's commands, leaves 0.5-0.8); otherwise its
  estimate is None, and ``why`` says which. Slow commands identify the sum ``tau + dead`` (the phase lag at low
  frequency) better than the split: ``lag_s`` reports the sum, and
  ``dead_range_s`` the dead times that fit as well on the same lag (wide:
  the split is not identified).

Non-finite or out-of-order samples are ignored (a NaN in any component
drops that sample).
"""

from __future__ import annotations

import math
from array import array
from bisect import bisect_left, bisect_right

from companion.core import frames
from companion.flight.lagfit import AxisFit, fit_fopdt, std
from companion.flight.mission import Phase

__all__ = ["AXES", "PHASES", "AxisFit", "LagIdentifier", "describe", "feed_setpoint", "feed_telemetry",
           "fit_fopdt", "summary"]

AXES = ("n", "e", "d", "yaw")
PHASES = (Phase.GOTO_START, Phase.TRACK)       # the flight feeds the identifier in these


class Ring:
    """The last ``capacity`` rows of ``width`` floats (time first), preallocated.

    An ``array('d')`` (8 bytes a value): a push is one slice store; the fit
    reads its columns (:meth:`columns`)."""

    __slots__ = ("buf", "width", "capacity", "i", "n", "last_t")

    def __init__(self, capacity: int, width: int) -> None:
        self.buf = array("d", bytes(8 * capacity * width))
        self.width, self.capacity = width, capacity
        self.i = self.n = 0
        self.last_t = -math.inf

    def __len__(self) -> int:
        return self.n

    def push(self, row: tuple) -> None:
        j = self.i * self.width
        self.buf[j:j + self.width] = array("d", row)
        self.i = self.i + 1 if self.i + 1 < self.capacity else 0
        if self.n < self.capacity:
            self.n += 1
        self.last_t = row[0]

    def rows(self) -> list[tuple]:
        """The rows, oldest first (copies)."""
        w, buf = self.width, self.buf
        order = range(self.n) if self.n < self.capacity else \
            [*range(self.i, self.capacity), *range(self.i)]
        return [tuple(buf[k * w:(k + 1) * w]) for k in order]

    def columns(self) -> list[list]:
        """Column ``c`` of every row, oldest first, for each ``c`` (time first)."""
        w, buf = self.width, self.buf
        if self.n < self.capacity:
            flat = buf[:self.n * w]
        else:
            flat = buf[self.i * w:] + buf[:self.i * w]
        return [list(flat[c::w]) for c in range(w)]

    def clear(self) -> None:
        self.i = self.n = 0
        self.last_t = -math.inf


def _interp(xs: list, xp: list, fp: list) -> list:
    """Linear interpolation of ``fp(xp)`` at each of ``xs`` (both increasing), held at the ends."""
    out, j, last = [], 0, len(xp) - 1
    for x in xs:
        while j < last and xp[j + 1] <= x:
            j += 1
        if j >= last or x <= xp[0]:
            out.append(fp[last] if j >= last else fp[0])
        else:
            x0, x1 = xp[j], xp[j + 1]
            out.append(fp[j] + (fp[j + 1] - fp[j]) * (x - x0) / (x1 - x0))
    return out


def _uniform(cmd: Ring, meas: Ring, col: int, h: float, window_s: float, max_gap_s: float):
    """Both streams on one grid (command held, measurement interpolated), or None."""
    if len(cmd) < 2 or len(meas) < 2:
        return None
    c, ms = cmd.columns(), meas.columns()
    tc, tm = c[0], ms[0]
    begin = max(tm[-1] - window_s, tc[0], tm[0])
    for ts in (tc, tm):
        for k in range(len(ts) - 1, 0, -1):           # the last gap longer than max_gap_s
            if ts[k] - ts[k - 1] > max_gap_s:
                begin = max(begin, ts[k])
                break
    end = min(tm[-1], tc[-1] + max_gap_s)
    first = bisect_left(tc, begin)                    # the grid starts on a command: the hold is exact
    if first >= len(tc) or end <= tc[first]:
        return None
    begin = tc[first]
    grid = [begin + h * k for k in range(int((end - begin) / h) + 1)]
    uc, ym = c[col], ms[col]
    # each command on its nearest grid point (commands come every cycle, about h apart)
    u = [uc[bisect_right(tc, g + 0.5 * h) - 1] for g in grid]
    return u, _interp(grid, tm, ym)


class LagIdentifier:
    """The streams of one flight and the fit on demand (see the module's docstring)."""

    def __init__(self, h_s: float = 0.02, *, window_s: float = 30.0, capacity: int | None = None,
                 min_command_std: float = 0.05, min_fit_s: float = 5.0, dead_max_s: float = 0.6,
                 max_gap_s: float = 0.25, max_nrmse: float = 0.3) -> None:
        if not (h_s > 0.0 and window_s > 0.0 and min_fit_s > 0.0 and dead_max_s > 0.0):
            raise ValueError("h_s, window_s, min_fit_s and dead_max_s must be > 0")
        self.h_s, self.window_s, self.min_command_std = h_s, window_s, min_command_std
        self.min_fit_s, self.dead_max_s, self.max_gap_s = min_fit_s, dead_max_s, max_gap_s
        self.max_nrmse = max_nrmse
        self.why: dict = {}                           # axis -> why its estimate is None
        cap = capacity if capacity is not None else int(window_s * 100) + 1
        self._cmd_v, self._meas_v = Ring(cap, 4), Ring(cap, 4)      # (t, vn, ve, vd)
        self._cmd_r, self._meas_r = Ring(cap, 2), Ring(cap, 2)      # (t, yaw rate)
        self._count = 0                               # samples taken
        self._fitted = 0                              # ... when the last estimate was made
        self._last: dict | None = None

    # --- intake (every cycle: appends only) --------------------------------------------

    def _add(self, stream: Ring, t: float, values: tuple) -> None:
        if not t > stream.last_t or not math.isfinite(t):
            return
        for v in values:
            if not math.isfinite(v):
                return
        stream.push((t, *values))
        self._count += 1

    def command(self, t: float, vel_ned, yaw_rate_ned: float | None = None) -> None:
        """The setpoint that left at ``t``: NED velocity (m/s), NED yaw rate (rad/s) if any."""
        self._add(self._cmd_v, t, tuple(vel_ned))
        if yaw_rate_ned is not None:
            self._add(self._cmd_r, t, (yaw_rate_ned,))

    def measure(self, t: float, vel_ned) -> None:
        """The autopilot's velocity estimate (NED, m/s) received at ``t``."""
        self._add(self._meas_v, t, tuple(vel_ned))

    def measure_yaw_rate(self, t: float, yaw_rate_ned: float) -> None:
        """The autopilot's yaw rate (NED, rad/s) received at ``t``."""
        self._add(self._meas_r, t, (yaw_rate_ned,))

    @property
    def fed(self) -> bool:
        """Samples arrived since the last :meth:`estimate`."""
        return self._count != self._fitted

    def clear(self) -> None:
        for s in (self._cmd_v, self._cmd_r, self._meas_v, self._meas_r):
            s.clear()
        self._count, self._fitted, self._last = 0, 0, None

    # --- the fit (on demand) ---------------------------------------------------------------

    def axis(self, name: str) -> AxisFit | None:
        """One axis's fit, or None (``why[name]`` says why: see the module docstring)."""
        col = AXES.index(name)
        cmd, meas = (self._cmd_r, self._meas_r) if name == "yaw" else (self._cmd_v, self._meas_v)
        grid = _uniform(cmd, meas, 1 if name == "yaw" else col + 1, self.h_s, self.window_s,
                        self.max_gap_s)
        u, y = grid if grid is not None else ((), ())
        spread = std(u)
        if len(u) * self.h_s < self.min_fit_s or spread < self.min_command_std:
            self.why[name] = (f"not excited ({len(u) * self.h_s:.0f} s, command std {spread:.3f} "
                              f"< {self.min_command_std:g})" if len(u) * self.h_s >= self.min_fit_s
                              else f"not excited ({len(u) * self.h_s:.1f} s < {self.min_fit_s:g} s)")
            return None
        fit = fit_fopdt(u, y, self.h_s, dead_max_s=self.dead_max_s)
        if not fit.fit_nrmse <= self.max_nrmse:
            self.why[name] = f"not identified (nrmse {fit.fit_nrmse:.2f} > {self.max_nrmse:g})"
            return None
        self.why.pop(name, None)
        return fit

    def estimate(self) -> dict:
        """``{"n": AxisFit | None, "e": ..., "d": ..., "yaw": ...}`` (cached until new samples)."""
        if self.fed or self._last is None:
            self._last, self._fitted = {name: self.axis(name) for name in AXES}, self._count
        return self._last


# --- the flight's wiring (the flight step feeds these while going to the start and tracking) ---

def feed_setpoint(ident: LagIdentifier, now: float, sp, yaw_enu: float) -> None:
    """A :class:`~companion.flight.records.Setpoint` as it leaves, turned to NED by the heading as
    the encoder turns it (a non-finite setpoint or an unknown heading leaves as zero velocity).
    Only the velocity: with the acceleration feedforward on, the fit describes the velocity
    response to the velocity setpoint with that feedforward acting."""
    if sp.finite and math.isfinite(yaw_enu):
        vn, ve, vd, rate = frames.body_command_to_local_ned(*sp.vel_flu, sp.yaw_rate_enu, yaw_enu)
    else:
        vn = ve = vd = rate = 0.0
    ident.command(now, (vn, ve, vd), rate)


def feed_telemetry(ident: LagIdentifier, record) -> None:
    """LOCAL_POSITION_NED's velocity or ATTITUDE's yaw rate (records in ENU), at their receive time."""
    vel = getattr(record, "vel_enu", None)
    if vel is not None:
        ident.measure(record.t_s, frames.enu_to_ned(vel))
    else:
        ident.measure_yaw_rate(record.t_s, frames.yaw_rate_enu_to_ned(record.yaw_rate_enu))


def summary(fits: dict | None) -> dict:
    """The flight summary's ``identified_lag``: per axis the fit's figures, or None (not identified)."""
    fits = fits or {}
    return {a: (fits[a].as_dict() if fits.get(a) is not None else None) for a in AXES}


def describe(fits: dict, why: dict | None = None) -> str:
    """The note: ``inner loop identified: north G 1.00 tau 0.39 s dead 0.16 s (0-0.36) lag 0.55 s
    (nrmse 0.01), east not excited (...), ...``; the bracket is ``dead_range_s``."""
    names = {"n": "north", "e": "east", "d": "down", "yaw": "yaw rate"}
    why = why or {}
    parts = [f"{names[a]} G {f.gain:.2f} tau {f.tau_s:.2f} s dead {f.dead_s:.2f} s "
             f"({f.dead_range_s[0]:.2f}-{f.dead_range_s[1]:.2f}) lag {f.lag_s:.2f} s (nrmse {f.fit_nrmse:.2f})"
             if f is not None else f"{names[a]} {why.get(a, 'not excited')}" for a, f in fits.items()]
    return "inner loop identified: " + ", ".join(parts)
