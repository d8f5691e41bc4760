"""The first-order-plus-dead-time fit behind :mod:`companion.flight.ident` (plain Python).

``y[k] ~ G x_tau[k - d] + c a^(k - d)``: ``x_tau`` the unit-gain first-order
response (``a = exp(-h / tau)``, exact for a command held over each grid step)
to the commands from rest, ``d`` the dead time in grid steps, ``c a^k`` the
free response of the model's unknown state at the window's start. ``G`` and
``c`` are linear: a 2x2 least squares per (tau, d). Each tau's response is one
recursion over the grid, and a dead time of ``d`` steps is that response
shifted by ``d``, so the sums over all shifts come from prefix sums, a closed
form and one dot product per shift. :func:`fit_fopdt` searches (tau, d);
:func:`along` checks the split between tau and dead time along the lag found.

No numpy: the fit runs once, after the flight, in the flight's process, and
numpy's import alone is 15 MB of resident memory (a third of the process) and
about 0.15 s of CPU. The dot products run in C (``math.fsum(map(mul, ...))``):
an excited axis of a 30 s window at 50 Hz fits in about 55 ms on the 2-core
test machine (the FFT version with numpy took 11 ms, after its import), an
axis without excitation is refused before any fit.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from itertools import accumulate, repeat
from operator import mul

COARSE_TAUS = tuple(0.04 * 100.0 ** (i / 15) for i in range(16))  # s: ratio 1.36; refined 7-fold around the best


@dataclass(frozen=True)
class AxisFit:
    gain: float
    tau_s: float
    dead_s: float
    fit_nrmse: float        # RMS(measured - model) / std(measured) over the fitted grid
    samples: int            # grid samples fitted
    command_std: float      # the command's standard deviation over them (m/s or rad/s)
    dead_range_s: tuple = (math.nan, math.nan)  # dead times that fit as well on the same lag (along)

    @property
    def lag_s(self) -> float:
        """tau + dead: the delay of a slow sinusoid, the part best identified by slow tracking."""
        return self.tau_s + self.dead_s

    def as_dict(self) -> dict:
        d = {k: (round(v, 4) if isinstance(v, float) else v) for k, v in asdict(self).items()}
        d["dead_range_s"] = [round(v, 4) for v in self.dead_range_s]
        d["lag_s"] = round(self.lag_s, 4)
        return d


def std(xs) -> float:
    """The population standard deviation (0 for an empty sequence)."""
    n = len(xs)
    if n == 0:
        return 0.0
    mean = math.fsum(xs) / n
    return math.sqrt(math.fsum((x - mean) ** 2 for x in xs) / n)


def _fine_taus(taus, i: int, n: int = 7) -> list:
    lo, hi = taus[max(i - 1, 0)], taus[min(i + 1, len(taus) - 1)]
    return [lo * (hi / lo) ** (j / (n - 1)) for j in range(n)]


def _tau_fit(u: list, y: list, yy: float, h: float, tau: float, ds, k0: int) -> tuple[list, list]:
    """SSE and G of y[k] ~ G x_tau[k - d] + c a^(k - d) for k >= k0, for one tau and each d of ``ds``.

    ``x_tau`` is the unit-gain discrete first-order response (exact for a
    command held over each step) of the commands from rest at index 0:
    ``x[0] = 0``, ``x[k] = a x[k-1] + (1 - a) u[k-1]``; ``c a^(k-d)`` is the free
    response of the model's unknown state at 0. The sums over each shifted
    window are prefix sums (x x, x a^j), a closed form (a^2j) and two dot
    products (x y, a^j y); ``yy`` is the sum of y[k]^2 over k >= k0.
    """
    n, m = len(u), len(u) - k0
    a = math.exp(-h / tau)
    b = 1.0 - a
    x = [0.0] * n
    xk = 0.0
    for k in range(1, n):
        xk = a * xk + b * u[k - 1]
        x[k] = xk
    powers = list(accumulate(repeat(a, n - 1), mul, initial=1.0))   # a^j, j = 0..n-1
    cxx = list(accumulate(map(mul, x, x), initial=0.0))
    cxf = list(accumulate(map(mul, x, powers), initial=0.0))
    tail = y[k0:]
    fy = math.fsum(map(mul, tail, powers[:m]))                       # sum_i y[k0+i] a^i
    a2 = a * a
    geo = (1.0 - a2 ** m) / (1.0 - a2)
    sses, gains = [], []
    for d in ds:
        lo = k0 - d                                                  # window j in [lo, lo + m)
        sxx = cxx[lo + m] - cxx[lo]
        sxf = cxf[lo + m] - cxf[lo]
        sff = powers[lo] * powers[lo] * geo
        sfy = powers[lo] * fy
        sxy = math.fsum(map(mul, tail, x[lo:lo + m]))
        det = sxx * sff - sxf * sxf
        if det > 1e-9 * max(sxx * sff, 1e-300):
            g = (sxy * sff - sfy * sxf) / det
            c = (sfy * sxx - sxy * sxf) / det
        else:
            g, c = sxy / max(sxx, 1e-300), 0.0
        sses.append(max(yy - g * sxy - c * sfy, 0.0))
        gains.append(g)
    return sses, gains


def _vertex(xs, ys) -> float | None:
    """The abscissa of the parabola's vertex through three points (None if not a minimum)."""
    (x0, x1, x2), (y0, y1, y2) = xs, ys
    den = (x0 - x1) * (x0 - x2) * (x1 - x2)
    a = (x2 * (y1 - y0) + x1 * (y0 - y2) + x0 * (y2 - y1)) / den
    if not a > 0.0:
        return None
    b = (x2 * x2 * (y0 - y1) + x1 * x1 * (y2 - y0) + x0 * x0 * (y1 - y2)) / den
    v = -b / (2.0 * a)
    return float(min(max(v, x0), x2))


def _argmin(rows) -> tuple[int, int]:
    """The (row, column) of the least value, the first in row order (as numpy's argmin)."""
    best, at = math.inf, (0, 0)
    for i, row in enumerate(rows):
        for j, v in enumerate(row):
            if v < best:
                best, at = v, (i, j)
    return at


def fit_fopdt(u, y, h: float, taus=None, dead_max_s: float = 0.6) -> AxisFit:
    """Fit G, tau, D to commands ``u`` and measurements ``y`` on one uniform grid of step ``h``:
    a coarse (tau, d) grid; a finer tau grid around its best; the dead times along the lag
    found (:func:`along`, which also moves the fit to the best of them); then the gain and
    the sub-step dead time at that tau."""
    u, y = [float(v) for v in u], [float(v) for v in y]
    taus = [float(t) for t in (COARSE_TAUS if taus is None else taus)]
    dmax = max(1, min(int(round(dead_max_s / h)), len(u) // 4))
    yk = y[dmax:]
    yy = math.fsum(map(mul, yk, yk))

    def grid(tau_list, ds):
        return [_tau_fit(u, y, yy, h, t, ds, dmax) for t in tau_list]

    ds = range(dmax + 1)
    coarse = grid(taus, ds)
    i, j = _argmin([sse for sse, _ in coarse])
    fine = _fine_taus(taus, i)
    near = range(max(j - 1, 0), min(j + 1, dmax) + 1)
    second = [sse for sse, _ in grid(fine, near)]
    i2, j2 = _argmin(second)
    tau, d, best = fine[i2], near[j2], second[i2][j2]
    if 0 < i2 < len(fine) - 1:           # a parabola in log tau through the three errors
        t_star = _vertex([math.log(t) for t in fine[i2 - 1:i2 + 2]], [second[r][j2] for r in (i2 - 1, i2, i2 + 1)])
        tau = tau if t_star is None else math.exp(t_star)
    ridge_d, ridge_tau, ridge_sse = along(u, y, h, tau + d * h, dmax)
    if ridge_sse and min(ridge_sse) < best:      # a better split on the same lag
        k = ridge_sse.index(min(ridge_sse))
        tau, d = ridge_tau[k], ridge_d[k]
    # at that tau: the gain, and the dead time refined by a parabola (sub-step)
    around = range(max(d - 1, 0), min(d + 1, dmax) + 1)
    sse3, gain3 = _tau_fit(u, y, yy, h, tau, around, dmax)
    k = sse3.index(min(sse3))
    g, best, dead = gain3[k], sse3[k], float(around[k])
    if 0 < k < len(around) - 1:
        d_star = _vertex([float(v) for v in around], sse3)
        dead = dead if d_star is None else d_star
    spread = std(yk)
    limit = RIDGE_SSE * best + len(yk) * (RIDGE_NRMSE * spread) ** 2
    as_good = [rd * h for rd, rs in zip(ridge_d, ridge_sse) if rs <= limit] + [dead * h]
    nrmse = math.sqrt(best / len(yk)) / spread if spread > 0.0 else math.inf
    return AxisFit(g, tau, dead * h, nrmse, len(yk), std(u[dmax:]), (min(as_good), max(as_good)))


#: the split's tolerance: another (tau, dead) on the same lag fits as well when it leaves at
#: most RIDGE_SSE x the best squared residual plus RIDGE_NRMSE^2 of the measurement's variance
#: (model error, not noise, dominates a flight's residual: 0.5 % of the signal is within it)
RIDGE_SSE, RIDGE_NRMSE = 1.1, 0.005


def along(u: list, y: list, h: float, lag: float, dmax: int) -> tuple[list, list, list]:
    """Dead times d (every third grid step) with, for each, the best tau near ``lag - d`` and
    its squared residual: flat when the commands tell only the sum tau + dead (one slow
    sinusoid: its phase lag is about w (tau + dead)), steep when they tell the split (steps).

    Per d, three taus (lag - d) x (0.97, 1, 1.03), a parabola through their errors, and the
    error at its vertex (within 6 %). Three lists: the dead times (grid steps), their taus
    and their squared residuals."""
    yk = y[dmax:]
    yy = math.fsum(map(mul, yk, yk))
    steps = (0.97, 1.0, 1.03)
    out_d, out_tau, out_sse = [], [], []
    for d in range(0, dmax + 1, 3):
        base = lag - d * h
        if not base >= 0.5 * h:
            continue
        three = [_tau_fit(u, y, yy, h, base * s, (d,), dmax)[0][0] for s in steps]
        low = min(three)
        best_tau = base * steps[three.index(low)]
        v = _vertex([math.log(base * s) for s in steps], three)
        vert = best_tau if v is None else min(max(math.exp(v), base * 0.94), base * 1.06)
        at_vertex = low if v is None else _tau_fit(u, y, yy, h, vert, (d,), dmax)[0][0]
        out_d.append(d)
        if at_vertex < low:
            out_tau.append(vert)
            out_sse.append(at_vertex)
        else:
            out_tau.append(best_tau)
            out_sse.append(low)
    return out_d, out_tau, out_sse
