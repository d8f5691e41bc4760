"""Soak: ``MISSIONS`` short missions in lockstep, each with a random fault from
a seeded RNG: the same 62 missions (30 simulated minutes) on every run and
every machine, however loaded (the count, not the wall clock, ends it).

Per mission: no exception; every setpoint finite; after the first failsafe
no setpoint that moves; a fault injected while we command motion is always
caught (a failsafe recorded within its detection bound). Over the run: the
process's RSS grows less than ``RSS_BOUND_MB`` after the warm-up missions.
"""

from __future__ import annotations

import math
import random
import resource
import time

import pytest

from tests.support.relhelpers import fast_mock, fly, mission, moving

MISSIONS = 62                  # one random fault each; >= 30 simulated minutes
SEED = 20261213
SIM_MIN_S = 30 * 60.0          # docs/results.md: 30 simulated minutes, seeded
RSS_BOUND_MB = 20.0
WARMUP = 3

#: fault -> detection bound (clock s from the injection to the failsafe record)
DETECT_S = {
    "cut": 2 * 0.5 + 0.1,          # telemetry stale (0.5 s), failsafe after another timeout
    "reboot": 2 * 0.5 + 0.1,
    "pilot": 1.0 + 0.1,            # the next 1 Hz heartbeat shows the mode
    "stale": 2 * 0.5 + 0.1,
    "nan": 0.5 + 0.1,
}
LINK_ONLY = ("none", "loss", "dup_corrupt")
PILOT_MODES = {"ardupilot": ("LOITER", "LAND"), "px4": ("POSCTL", "AUTO.LAND")}


def rss_mb() -> float:
    with open("/proc/self/statm") as fh:
        return int(fh.read().split()[1]) * resource.getpagesize() / 2 ** 20


def plan(rng: random.Random) -> dict:
    kind = rng.choice(["none", "loss", "dup_corrupt", "cut", "reboot", "pilot", "stale", "nan"])
    link = {}
    if kind == "loss":
        link = dict(loss=rng.uniform(0.05, 0.3), delay_s=rng.uniform(0.0, 0.1), jitter_s=rng.uniform(0, 0.05))
    elif kind == "dup_corrupt":
        link = dict(duplicate=rng.uniform(0.0, 0.3), corrupt=rng.uniform(0.0, 0.1))
    return {"kind": kind, "link": dict(link, seed=rng.randrange(1 << 20)),
            "profile": rng.choice(["ardupilot", "ardupilot", "px4"]),
            "phase": rng.choice(["goto_start", "track", "track", "track", "hold"]),
            "offset": rng.uniform(0.0, 0.8), "cut_s": rng.uniform(1.0, 8.0)}


def inject(p: dict, state: dict):
    """``each`` callback: inject the planned fault in the planned phase."""
    def each(f):
        r, lk, now = f.runner, f.lk, f.runner.clock.now()
        if "t" not in state:
            if r.phase.value == p["phase"] and r.flight.in_phase(now) >= p["offset"]:
                state["t"] = now
                kind = p["kind"]
                if kind == "cut":
                    lk.up.cut()
                    lk.down.cut()
                elif kind == "reboot":
                    lk.autopilot.reboot(lk.t)
                elif kind == "pilot":
                    lk.autopilot.pilot_mode(PILOT_MODES[p["profile"]][0], lk.t)
                elif kind in ("stale", "nan"):
                    lk.autopilot.fail_estimate(kind, lk.t)
            return
        t = state["t"]
        if p["kind"] == "cut" and now >= t + p["cut_s"] and not state.get("restored"):
            state["restored"] = True
            lk.up.restore()
            lk.down.restore()
        if p["kind"] == "pilot" and now >= t + 3.0 and not state.get("landing"):
            state["landing"] = True                    # the pilot then lands it
            lk.autopilot.pilot_mode(PILOT_MODES[p["profile"]][1], lk.t)
    return each


@pytest.mark.slow
@pytest.mark.timeout(400)       # ~30 s idle; generous for two loaded cores
def test_soak_random_faults_no_crash_no_growth_no_missed_failsafe():
    rng = random.Random(SEED)
    # hold 3 s: a fault injected in the hold (<= 0.8 s in) is detected before landing starts
    cfgs = {name: mission(path, failsafe={"phase_timeout_s": 20.0},
                          mission={"hold_s": 3.0, "duration_s": 15.0, "settle_s": 5.0})
            for name, path in (("ardupilot", "missions/short.toml"), ("px4", "missions/saddle_px4.toml"))}
    t_wall = time.monotonic()
    sim_s = 0.0
    counts: dict = {}
    profiles: dict = {}
    caught = 0
    rss0 = None
    n = 0
    for _ in range(MISSIONS):
        p = plan(rng)
        state: dict = {}
        f = fly(cfgs[p["profile"]], fast_mock(p["profile"], **p["link"]), faults=True,
                each=inject(p, state), until_s=400.0)
        n += 1
        s = f.summary
        sim_s += f.runner.clock.now()
        counts[p["kind"]] = counts.get(p["kind"], 0) + 1
        profiles[p["profile"]] = profiles.get(p["profile"], 0) + 1
        where = f"mission {n}: {p} -> {s['phases']} {s['failsafes']}"
        assert f.runner.finished, where
        for _t, m in f.setpoints():
            assert all(math.isfinite(v) for v in (m.vx, m.vy, m.vz, m.yaw_rate, m.yaw)), where
        if s["failsafes"]:
            t_fs = s["failsafes"][0]["time"] + f.runner.t_start
            assert not any(moving(m) for _t, m in f.setpoints(after=t_fs + 1e-9)), where
        if p["kind"] in LINK_ONLY:
            assert s["completed"] and s["landed"] and s["failsafes"] == [], where
        else:
            assert "t" in state, where                           # the fault was injected
            t_fault = state["t"]
            after = [x for x in s["failsafes"] if x["time"] + f.runner.t_start >= t_fault - 1e-9]
            assert after, where                                  # never missed
            assert after[0]["time"] + f.runner.t_start - t_fault <= DETECT_S[p["kind"]], where
            assert not s["completed"], where
            caught += 1
        if n == WARMUP:
            rss0 = rss_mb()
    growth = rss_mb() - rss0 if rss0 is not None else 0.0
    wall = time.monotonic() - t_wall
    print(f"\nsoak: {n} missions, {sim_s / 60:.1f} simulated min in {wall:.1f} s wall; faults {counts}; "
          f"profiles {profiles}; {caught} failsafes caught, 0 missed; RSS growth after warm-up {growth:.1f} MB "
          f"(bound {RSS_BOUND_MB} MB)")
    assert n == MISSIONS and sim_s >= SIM_MIN_S
    assert caught == sum(counts.get(k, 0) for k in DETECT_S)     # every injected fault caught
    assert set(counts) == {"none", "loss", "dup_corrupt", *DETECT_S}  # every kind flown
    assert growth < RSS_BOUND_MB
