"""Comparing the mock with a recording of the real autopilot (velocity-step replays).

A recording (``arducopter_sitl_steps.csv`` format, see shared/data/README.md)
holds the setpoints sent (``cmd`` rows) and the measured velocities
(``pos`` rows) and yaw rates (``att`` rows). :func:`score` is the figure we
pin: per axis, RMS(mock - real) / RMS(command), sampled at the recording's
telemetry times. :func:`replay_dynamics` drives the pure dynamics directly
(fast, for fitting); the calibration test replays over MAVLink instead.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path

from sitl_mock.config import DynamicsParams
from sitl_mock.dynamics import PD, THRUST, YAW, Demand, Vehicle

AXES = ("vn", "ve", "vd", "yaw_rate")


@dataclass(frozen=True)
class Recording:
    cmd: tuple[tuple[float, float, float, float, float], ...]   # (t, vn, ve, vd, yaw_rate)
    pos: tuple[tuple[float, float, float, float], ...]          # (t, vn, ve, vd)
    att: tuple[tuple[float, float], ...]                        # (t, yaw_rate)
    yaw0: float
    alt0: float


def load_recording(path: str | Path) -> Recording:
    cmd, pos, att = [], [], []
    yaw0, alt0 = 0.0, 5.0
    with open(path, newline="") as fh:
        for r in csv.DictReader(fh):
            t = float(r["t_s"])
            if r["kind"] == "cmd":
                cmd.append((t, float(r["vn"]), float(r["ve"]), float(r["vd"]), float(r["yaw_rate"])))
            elif r["kind"] == "pos":
                if not pos:
                    alt0 = -float(r["d"])
                pos.append((t, float(r["vn"]), float(r["ve"]), float(r["vd"])))
            elif r["kind"] == "att":
                if not att:
                    yaw0 = float(r["yaw"])
                att.append((t, float(r["yaw_rate"])))
    return Recording(tuple(cmd), tuple(pos), tuple(att), yaw0, alt0)


def command_at(rec: Recording, t: float, _cache: dict = {}) -> tuple[float, float, float, float]:
    """The last command sent at or before ``t`` (zero before the first)."""
    import bisect
    key = id(rec)
    times = _cache.get(key)
    if times is None or len(times) != len(rec.cmd):
        times = [c[0] for c in rec.cmd]
        _cache[key] = times
    i = bisect.bisect_right(times, t + 1e-9) - 1
    if i < 0:
        return (0.0, 0.0, 0.0, 0.0)
    return rec.cmd[i][1:]


def hovering_vehicle(p: DynamicsParams, alt: float, yaw: float) -> Vehicle:
    """A vehicle in steady hover at ``alt`` m above home (the recordings start so)."""
    v = Vehicle(p, yaw0=yaw)
    v.x[PD] = -alt
    v.x[THRUST] = p.gravity
    v.x[YAW] = yaw
    v.landed = False
    v.inner.reset((0.0, 0.0, -alt), yaw)
    return v


def score(rec: Recording, mock_vel: dict[str, list[float]]) -> dict[str, float]:
    """RMS(mock - real) / RMS(command) per axis; ``mock_vel`` sampled at the rec's times."""
    out = {}
    for k, axis in enumerate(AXES):
        cmd_rms = math.sqrt(sum(c[1 + k] ** 2 for c in rec.cmd) / len(rec.cmd))
        real = [r[1] for r in rec.att] if axis == "yaw_rate" else [r[1 + k] for r in rec.pos]
        mock = mock_vel[axis]
        n = min(len(real), len(mock))
        err = math.sqrt(sum((a - b) ** 2 for a, b in zip(real[:n], mock[:n])) / n)
        out[axis] = err / cmd_rms if cmd_rms > 0 else float("nan")
    return out


def replay_dynamics(rec: Recording, p: DynamicsParams, latency_s: float = 0.0) -> dict[str, list[float]]:
    """Drive the pure dynamics with the recording's setpoints; sample like the recording."""
    v = hovering_vehicle(p, rec.alt0, rec.yaw0)
    samples = sorted([(t, "pos") for t, *_ in rec.pos] + [(t, "att") for t, _ in rec.att])
    out = {a: [] for a in AXES}
    for t, kind in samples:
        while v.t < t - 1e-9:
            vn, ve, vd, r = command_at(rec, v.t - latency_s)
            v.step(Demand(kind="vel", vel_ned=(vn, ve, vd), yaw_rate_ned=r))
        if kind == "pos":
            out["vn"].append(v.x[3])
            out["ve"].append(v.x[4])
            out["vd"].append(v.x[5])
        else:
            out["yaw_rate"].append(v.x[11])
    return out
