"""PX4 SITL (SIH quadrotor) flies the shipped PX4 saddle; its figures grade the mock's PX4 profile.

Each flight gets its own PX4 instance, started from a new working folder
(fresh parameters), on its own instance ports, ended by its process group.
SIH sends no SIM_STATE, so the figures are by PX4's estimate only, beside the
mock's lockstep prediction of the same mission.
"""

from __future__ import annotations

import os
import signal
import statistics
import time

import pytest

from tests.support.sitl import (Watcher, end_group, fly, fly_until_tracking, free_px4_instance, mock_prediction,
                                px4_paths, start_px4)

FOUND = px4_paths()
if isinstance(FOUND, str):
    pytest.skip(FOUND, allow_module_level=True)

pytestmark = pytest.mark.timeout(1800)

MISSION = "saddle_px4"
RUNS = 5
#: The goal (by PX4's estimate): better than PX4's own position controller flying the same
#: path (36-39 cm rms): median over RUNS flights <= 0.25 m, none above 0.39 m.
MEDIAN_RMS_M, WORST_RMS_M = 0.25, 0.39
#: Parameters the companion changes on PX4 and restores, with PX4's defaults (fresh instance).
DEFAULTS = {"COM_OF_LOSS_T": 1.0, "COM_OBL_RC_ACT": 0.0}


def _px4(tmp_path, name):
    return start_px4(tmp_path / name, free_px4_instance())


def _check_restored(inst, summary) -> None:
    w = Watcher(inst.watch_url)
    try:
        w.heartbeat(30.0)
        for name, p in summary["autopilot_params"].items():
            assert p.get("restored"), (name, p)
            assert w.param(name) == pytest.approx(p["original"], abs=1e-6), (name, p)
        for name, value in DEFAULTS.items():
            assert w.param(name) == pytest.approx(value), f"{name} is not PX4's default after the flight"
    finally:
        w.close()


def test_px4_saddle_runs_beat_px4s_own_position_controller(tmp_path, record):
    mock = mock_prediction(MISSION, "px4", tmp_path / "mock")
    rms = []
    for k in range(RUNS):
        inst = _px4(tmp_path, f"px4-{k}")
        try:
            f = fly(["--connect", inst.url, "--mission", MISSION, "--plots", "no"], 600.0, tmp_path / f"run{k}")
            s = f.summary
            assert f.rc == 0 and s.get("completed") and s.get("landed"), f"run {k}: {f.why(inst)}"
            assert s["failsafes"] == [] and s["conflicts"] == [], (k, s["failsafes"], s["conflicts"])
            _check_restored(inst, s)
        finally:
            inst.stop()
        assert not inst.alive()
        rms.append(s["rms_error_m"])
        record({"autopilot": "PX4 SIH", "mission": f"{MISSION} run {k + 1}", "rms_m": s["rms_error_m"],
                "max_m": s["max_error_m"], "true_rms_m": None, "true_max_m": None,
                "mock_rms_m": mock["rms_error_m"], "mock_max_m": mock["max_error_m"],
                "saturated_fraction": s.get("saturated_fraction"), "overruns": s.get("overruns"),
                "servo_mismatch_noted": any("SERVO_OUTPUT_RAW" in str(n) for n in s.get("notes", []))})
        print(f"figure: PX4 SIH {MISSION} run {k + 1}: rms {100 * s['rms_error_m']:.1f} cm, "
              f"max {100 * s['max_error_m']:.1f} cm")
    med = statistics.median(rms)
    print(f"figure: PX4 SIH {MISSION}: median rms {100 * med:.1f} cm over {RUNS} runs "
          f"({', '.join(f'{100 * r:.1f}' for r in rms)}); mock lockstep {100 * mock['rms_error_m']:.1f} cm")
    assert max(rms) <= WORST_RMS_M, rms
    assert med <= MEDIAN_RMS_M, rms


def test_px4_sigterm_mid_track_holds_and_restores_parameters(tmp_path):
    inst = _px4(tmp_path, "px4")
    proc = None
    try:
        proc, lines = fly_until_tracking(inst.url, MISSION, tmp_path / "run", 400.0)
        time.sleep(10.0)                        # a real process mid-track: 10 s into the saddle
        t0 = time.monotonic()
        os.killpg(proc.pid, signal.SIGTERM)
        _, rest = proc.communicate(timeout=30.0)
        exit_s = time.monotonic() - t0
        lines += rest.splitlines()
        assert exit_s < 5.0, exit_s
        w = Watcher(inst.watch_url)
        try:
            w.heartbeat(30.0)
            w.stream_position(20.0)
            after = w.positions(6.0)
            for name, value in DEFAULTS.items():
                assert w.param(name) == pytest.approx(value), f"{name} not restored after SIGTERM"
        finally:
            w.close()
        assert after, "no LOCAL_POSITION_NED after the signal"
        p0 = after[0][1]
        moved = max(sum((a - b) ** 2 for a, b in zip(x[1], p0)) ** 0.5 for x in after)
        print(f"figure: PX4 SIH SIGTERM mid-saddle: exit {exit_s:.2f} s, moved {moved:.2f} m in the 6 s after; "
              f"last speed {after[-1][2]:.2f} m/s")
        assert after[-1][2] < 0.3 and moved < 1.5, (moved, after[-1], " | ".join(lines[-8:]))
    finally:
        if proc is not None:
            end_group(proc)
        inst.stop()
