"""A finished flight as the replay page gets it: frames and status over time.

Given a run directory, the frames are the rows of its ``cycles.csv`` as
they were logged (h, e, v, q untouched); only the vehicle's pose, which the
cycle log does not hold, comes from its ``flight.tlog``: the autopilot's
LOCAL_POSITION_NED and ATTITUDE, decoded by :mod:`companion.mavlink.codec`
and run through the companion's own :class:`~companion.flight.estimator.Estimator`
at each cycle's time, on what that cycle had received: the messages before its
setpoint in the tlog (:attr:`Timeline.known_at`).

Given a bare ``.tlog`` there is no cycle log, so the states are rebuilt
from the telemetry with the companion's own functions: one frame per
setpoint we sent (each is one control cycle, stamped with the cycle's clock
time), the pose from the estimator, the joint angles from the arm commands
we sent (:func:`companion.flight.servo.angle_for`), h from
:func:`companion.core.kinematics.forward`, v from the setpoint through
:mod:`companion.core.frames`, and h_d from the mission's trajectory from the
start of tracking, found from the land command that ends the hold (:func:`_track_end`, :func:`_track_start`). Joint rates are not in the tlog (null).
"""

from __future__ import annotations

import csv
import math
from bisect import bisect_right
from pathlib import Path

from companion.core import frames, kinematics
from companion.flight import servo
from companion.flight.estimator import Estimator
from companion.flight.profile import ARDUPILOT
from companion.flight.records import CommandKind
from companion.mavlink import codec
from companion.mavlink.tlog import ARMED_FLAG, mode_name, read_tlog
from companion.runtime.rate import percentile
from companion.view.feed import frame_dict, scene_dict

OURS = codec.MAV_COMP_ID_ONBOARD_COMPUTER
CMD_SET_SERVO = codec.COMMAND_IDS[CommandKind.SET_SERVO]
CMD_SET_MODE = codec.COMMAND_IDS[CommandKind.SET_MODE]
#: DO_SET_MODE param2 of ArduCopter's LAND and RTL (the end of the mission's hold).
END_MODES = tuple(ARDUPILOT.modes[k] for k in ("land", "rtl"))


class Timeline:
    """What a tlog says, in the companion's clock (seconds)."""

    def __init__(self, path: Path, our_component: int = OURS) -> None:
        raw = read_tlog(path)
        # The order of the file is the order of the cycle: what a cycle drained is written
        # before the setpoint it sent. So the autopilot's messages before a setpoint are
        # exactly what the cycle that sent it knew (times alone cannot say: the setpoint's
        # clock is in ms, and a cycle late under load drains its backlog just before it).
        sp, self.known_at, n = [], [], 0   # known_at: per setpoint, how many of ``autopilot`` came before it
        for ts, m in raw:
            if m.get_srcComponent() != our_component:
                n += 1
            elif m.get_type() == "SET_POSITION_TARGET_LOCAL_NED":
                sp.append((ts, m))
                self.known_at.append(n)
        offsets = sorted(ts - m.time_boot_ms / 1000.0 for ts, m in sp[:200])
        # the tlog's stamp is unix0 + clock time; a setpoint carries the clock in ms
        self.unix0 = offsets[len(offsets) // 2] if offsets else (raw[0][0] if raw else 0.0)
        self.setpoints = [(m.time_boot_ms / 1000.0, m) for _ts, m in sp]
        self.autopilot = [(ts - self.unix0, m) for ts, m in raw if m.get_srcComponent() != our_component]
        self.ours = [(ts - self.unix0, m) for ts, m in raw if m.get_srcComponent() == our_component]


class Poses:
    """The companion's estimator run over the autopilot's telemetry, queried in time order."""

    def __init__(self, tl: Timeline, timeout_s: float) -> None:
        self.est = Estimator(timeout_s)
        self.records = [(t, m, k) for k, (t, m) in enumerate(tl.autopilot)
                        if m.get_type() in ("LOCAL_POSITION_NED", "ATTITUDE")]
        self.i = 0

    def at(self, t: float, known: int | None = None):
        """The pose at ``t`` from the records received by ``t`` or, given ``known``, from
        the first ``known`` of the autopilot's messages (:attr:`Timeline.known_at`)."""
        while self.i < len(self.records) and (self.records[self.i][0] <= t if known is None
                                              else self.records[self.i][2] < known):
            ts, m, _k = self.records[self.i]
            rec = codec.decode(m, ts)
            if rec is not None:
                self.est.update(rec)
            self.i += 1
        s = self.est.estimate(t).state
        return None if s is None else (*s.pos_enu, s.yaw_enu)


class Heartbeats:
    """Mode and armed state of the autopilot over time, plus its message rate."""

    def __init__(self, tl: Timeline, profile: str) -> None:
        self.hb = [(t, m) for t, m in tl.autopilot if m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1]
        self.times = [t for t, _m in self.hb]
        self.all_t = [t for t, _m in tl.autopilot]
        self.telemetry_t = [t for t, m in tl.autopilot if m.get_type() in ("LOCAL_POSITION_NED", "ATTITUDE")]
        self.profile = profile

    def at(self, t: float):
        k = bisect_right(self.times, t) - 1
        if k < 0:
            return "-", False
        m = self.hb[k][1]
        return mode_name(self.profile, m.custom_mode), bool(m.base_mode & ARMED_FLAG)

    def rate(self, t: float, times=None) -> float:
        """Messages in the second before ``t`` (all of them, or those of ``times``)."""
        times = self.all_t if times is None else times
        return float(bisect_right(times, t) - bisect_right(times, t - 1.0))


def statuses(frames_: list, hb: Heartbeats | None, cfg, every_s: float = 0.2) -> list:
    """The status bar over time (5 per second), from the frames and the autopilot's heartbeats."""
    out, periods, fs, overruns, last = [], [], [], 0, -math.inf
    expected = 2 * cfg.rate.telemetry_hz
    period = 1.0 / cfg.rate.control_hz
    prev_phase = None
    for k, f in enumerate(frames_):
        if f["period_ms"] is not None:
            periods.append(f["period_ms"])
            overruns += max(0, round(f["period_ms"] / 1e3 / period) - 1)
        if f["phase"] == "failsafe" and prev_phase != "failsafe":
            fs.append({"t": f["t"], "reason": f["reason"], "phase": prev_phase})
        prev_phase = f["phase"]
        if f["t"] - last < every_s and k != len(frames_) - 1:
            continue
        last = f["t"]
        mode, armed = hb.at(f["clock"]) if hb else ("-", False)
        rate = hb.rate(f["clock"]) if hb else None
        tele = hb.rate(f["clock"], hb.telemetry_t) if hb else None
        out.append({"t": f["t"], "phase": f["phase"], "mode": mode, "armed": armed, "msg_rate_hz": rate,
                    "telemetry_hz": tele, "loss": None if tele is None else max(0.0, 1.0 - tele / expected),
                    "bad_frames": None, "link_drops": None, "overruns": overruns, "cycles": k + 1,
                    "period_p99_ms": percentile(periods[-1024:], 99) if periods else None,
                    "stop": "", "failsafes": fs[-20:]})
    return out


def _float(x: str) -> float:
    return float(x) if x not in ("", "nan") else math.nan


#: How far a cycle's logged time and its setpoint's time_boot_ms may differ (s); cycles are 20 ms apart.
MATCH_S = 0.003


class ReplayError(ValueError):
    """A run's files cannot be replayed; the text names the file and the line."""


#: The columns a replay reads from cycles.csv.
NUMBERS = ("t_s", "hd_x", "hd_y", "hd_z", "h_x", "h_y", "h_z", "e_x", "e_y", "e_z", "u_l", "u_m", "u_n",
           "omega", "dq1", "dq2", "dq3", "q1", "q2", "q3", "period_ms")


def read_cycles(path: Path) -> list:
    """The rows of a cycles.csv, checked. A torn last row (a crash or SIGKILL cuts the file
    within its last record, docs/safety.md) is left out; anything else that is not a
    cycle log is a :class:`ReplayError` naming the file and the line."""
    try:
        with path.open(newline="", encoding="utf-8") as fh:
            rows = list(csv.DictReader(fh))
    except UnicodeDecodeError as err:
        raise ReplayError(f"{path}: not a cycles.csv: not UTF-8 text (byte 0x{err.object[err.start]:02x} "
                          f"at offset {err.start})") from None
    except (OSError, csv.Error) as err:
        raise ReplayError(f"{path}: cannot be read: {err}") from None
    missing = [k for k in (*NUMBERS, "phase", "saturated", "reason") if rows and k not in rows[0]]
    if missing or not rows:
        raise ReplayError(f"{path}: not a cycles.csv: " + (f"no column {missing[0]}" if missing else "no rows"))
    good = []
    for n, r in enumerate(rows):
        try:
            if None in r or any(v is None for v in r.values()):
                raise ValueError("the row has a different number of fields than the header")
            for k in NUMBERS:
                _float(r[k])
        except (ValueError, TypeError) as err:
            if n == len(rows) - 1:
                break                       # the torn last record of a cut file
            raise ReplayError(f"{path}: line {n + 2}: {err}") from None
        good.append(r)
    return good


def from_run_dir(run: Path, cfg) -> dict:
    rows = read_cycles(run / "cycles.csv")
    tlog = run / "flight.tlog"
    tl = Timeline(tlog) if tlog.exists() else None
    t_start = 0.0
    if tl is not None and tl.setpoints:
        sent = [float(r["t_s"]) for r in rows if r["reason"]][:200]
        diffs = sorted(c - s for (c, _m), s in zip(tl.setpoints, sent))
        t_start = diffs[len(diffs) // 2] if diffs else 0.0
    poses = Poses(tl, cfg.failsafe.telemetry_timeout_s) if tl else None
    arm = cfg.arm.geometry
    out, nxt = [], 0                             # the next of our setpoints not yet matched
    for r in rows:
        t = float(r["t_s"])
        clock, known = t + t_start, None
        if tl is not None and r["reason"]:         # the setpoint this cycle sent: its time_boot_ms
            # is the cycle's clock cut to the ms, t_s has 6 digits (1 ms past 100 s): MATCH_S
            while nxt < len(tl.setpoints) and tl.setpoints[nxt][0] < clock - MATCH_S:
                nxt += 1
            if nxt < len(tl.setpoints) and abs(tl.setpoints[nxt][0] - clock) < MATCH_S:
                known, nxt = tl.known_at[nxt], nxt + 1
        row = (t, r["phase"], [_float(r[f"hd_{a}"]) for a in "xyz"], [_float(r[f"h_{a}"]) for a in "xyz"],
               [_float(r[f"e_{a}"]) for a in "xyz"],
               [_float(r[k]) for k in ("u_l", "u_m", "u_n", "omega", "dq1", "dq2", "dq3")],
               [_float(r[f"q{j}"]) for j in (1, 2, 3)], r["saturated"] == "1",
               _float(r["period_ms"]) / 1e3, r["reason"])
        f = frame_dict(row, poses.at(clock, known) if poses else None, arm)
        f["clock"] = clock
        out.append(f)
    hb = Heartbeats(tl, cfg.profile.autopilot) if tl else None
    return finish(out, hb, cfg, f"{run}/cycles.csv" + (" + flight.tlog" if tl else ""))


def _is_zero(m) -> bool:
    return (m.vx, m.vy, m.vz, m.yaw_rate) == (0.0, 0.0, 0.0, 0.0)


#: How far a phase's end may drift from its nominal time. The tracking and the hold each
#: end in the first cycle past their time, and on a loaded machine that cycle can be late:
#: with both cores saturated, cycles 0.1-0.27 s apart were seen, the land command 55 ms
#: later than the nominal hold and tracking put it.
DRIFT_S = 0.5


def _nearest_zero(setpoints: list, t: float, period_s: float) -> int | None:
    """The zero setpoint nearest ``t``: within 1.5 cycles if there is one (a stale
    estimate's zero further away does not move it), else within :data:`DRIFT_S`; or None."""
    for window in (1.5 * period_s, DRIFT_S):
        zeros = [k for k, (ts, m) in enumerate(setpoints) if abs(ts - t) <= window and _is_zero(m)]
        if zeros:
            return min(zeros, key=lambda k: abs(setpoints[k][0] - t))
    return None


def _track_start(setpoints: list, end_t: float, duration_s: float, period_s: float) -> int | None:
    """Index of the setpoint of the cycle that started tracking, or None.

    Tracking ended at ``end_t`` and began ``duration_s`` earlier, in the
    cycle that sent the zero "at start" setpoint (:func:`_nearest_zero`:
    zero setpoints inside the tracking, from a stale estimate, do not move
    it). Without such a zero, the setpoint nearest that time within 1.5 cycles.
    """
    if not math.isfinite(end_t):
        return None
    want = end_t - duration_s
    k = _nearest_zero(setpoints, want, period_s)
    if k is not None:
        return k
    near = [k for k, (t, _m) in enumerate(setpoints) if abs(t - want) <= 1.5 * period_s]
    return min(near, key=lambda k: abs(setpoints[k][0] - want)) if near else None


def _track_end(setpoints: list, land_t: float, hold_s: float, period_s: float) -> float:
    """When tracking ended: the "trajectory done" zero nearest the land command less the
    hold, or that time itself (so a late hold does not move the start found from it)."""
    if not math.isfinite(land_t):
        return land_t
    k = _nearest_zero(setpoints, land_t - hold_s, period_s)
    return setpoints[k][0] if k is not None else land_t - hold_s


def from_tlog(path: Path, cfg) -> dict:
    from companion.core.trajectories import make_trajectory
    tl = Timeline(path)
    poses = Poses(tl, cfg.failsafe.telemetry_timeout_s)
    arm, joints = cfg.arm.geometry, cfg.servos.joints
    q_arm = list(servo.clamp_posture(cfg.mission.arm_posture_rad, joints))
    servo_cmds = [(t, m) for t, m in tl.ours if m.get_type() == "COMMAND_LONG" and m.command == CMD_SET_SERVO]
    traj = make_trajectory(cfg.trajectory)
    duration = cfg.mission.duration_s or traj.duration_s or math.inf
    period = 1.0 / cfg.rate.control_hz
    moved_t = next((t for t, m in tl.setpoints if not _is_zero(m)), math.inf)
    land_t = min((t for t, m in tl.ours if m.get_type() == "COMMAND_LONG" and m.command == CMD_SET_MODE
                  and t > moved_t and int(m.param2) in END_MODES), default=math.inf)
    # the cycle-quantised hold and tracking: each ends in the first cycle past its time
    hold = math.ceil(cfg.mission.hold_s / period - 1e-9) * period
    tracked = math.ceil(duration / period - 1e-9) * period
    k0 = _track_start(tl.setpoints, _track_end(tl.setpoints, land_t, hold, period), tracked, period)
    t0 = tl.setpoints[k0][0] if k0 is not None else math.inf
    out, si = [], 0
    half_period = 0.5 / cfg.rate.control_hz   # the cycle at t0 + duration is the one that ends tracking
    first = tl.setpoints[0][0] if tl.setpoints else 0.0
    for (t, m), known in zip(tl.setpoints, tl.known_at):
        while si < len(servo_cmds) and servo_cmds[si][0] <= t:
            ch, pwm = int(servo_cmds[si][1].param1), servo_cmds[si][1].param2
            for j, cal in enumerate(joints):
                if cal.channel == ch:
                    q_arm[j] = servo.angle_for(pwm, cal)
            si += 1
        pose = poses.at(t, known)
        phase = ("goto_start" if t < t0 else "track" if t - t0 < duration - half_period else
                 "hold" if t < land_t else "land")
        h = kinematics.forward((*pose, *q_arm), arm) if pose else (math.nan,) * 3
        if phase == "track" and t0 == t and cfg.mission.shift_to_start and pose:
            traj = traj.shifted(tuple(a - b for a, b in zip(h, traj.at(0.0)[0])))
        hd = traj.at(t - t0)[0] if phase == "track" else (math.nan,) * 3
        e = tuple(a - b for a, b in zip(hd, h))
        v = (math.nan,) * 7
        if pose:
            flu = frames.enu_to_flu(frames.ned_to_enu((m.vx, m.vy, m.vz)), pose[3])
            v = (*flu, frames.yaw_rate_ned_to_enu(m.yaw_rate), math.nan, math.nan, math.nan)
        row = (t - first, phase, hd, h, e, v, tuple(q_arm), False, math.nan, "")
        f = frame_dict(row, pose, arm)
        f["clock"] = t
        out.append(f)
    return finish(out, Heartbeats(tl, cfg.profile.autopilot), cfg, f"{path} (rebuilt from telemetry)")


def finish(frames_: list, hb, cfg, source: str) -> dict:
    scene = scene_dict(cfg, "replay")
    scene["source"] = source
    return {"scene": scene, "frames": frames_, "status": statuses(frames_, hb, cfg)}


def load(path: str | Path, cfg) -> dict:
    """The replay of a run directory (cycles.csv [+ flight.tlog]) or of a bare .tlog
    (:class:`ReplayError` for files that are not what they should be)."""
    p = Path(path)
    if p.is_dir():
        if not (p / "cycles.csv").exists():
            raise FileNotFoundError(f"{p}: no cycles.csv in this run directory")
        return from_run_dir(p, cfg)
    if not p.exists():
        raise FileNotFoundError(f"{p}: no such file or directory")
    return from_tlog(p, cfg)

