"""A trajectory from a file flies as well as the analytic one it samples (lockstep, the mock).

The saddle sampled at 20 Hz into a CSV (t,x,y,z, 9 decimals), flown through the quintic
spline, against the analytic saddle, both with the shipped defaults against the mock's
ArduCopter dynamics in lockstep (``-s`` prints both figures). The issue's bound is 1.5x
the analytic rms; measured: the two agree to under 1 % (docs/missions.md).
"""

from __future__ import annotations

import math

import pytest

from companion.cli.lockstep import fly_lockstep
from companion.core.trajectories import make_trajectory
from companion.settings.config import load_config


def write_saddle_csv(path, rate_hz=20.0, duration_s=60.0):
    saddle = make_trajectory(load_config("missions/saddle.toml").trajectory)
    lines = ["t,x,y,z"]
    for k in range(int(round(duration_s * rate_hz)) + 1):
        t = k / rate_hz
        lines.append(f"{t:.4f}," + ",".join(f"{c:.9f}" for c in saddle.at(t)[0]))
    path.write_text("\n".join(lines) + "\n")


@pytest.mark.timeout(120)
def test_a_csv_of_the_saddle_at_20_hz_tracks_as_well_as_the_analytic_saddle(tmp_path):
    write_saddle_csv(tmp_path / "saddle.csv")
    mission = tmp_path / "saddle_csv.toml"
    mission.write_text('base = "missions/saddle.toml"\n[trajectory]\nname = "csv"\n'
                       '[trajectory.csv]\nfile = "saddle.csv"\n')
    analytic = fly_lockstep(load_config("missions/saddle.toml")).summary()
    sampled = fly_lockstep(load_config(mission)).summary()
    for s in (analytic, sampled):
        assert s["completed"] and s["landed"], s
    ratio = sampled["rms_error_m"] / analytic["rms_error_m"]
    print(f"\nlockstep saddle rms: analytic {analytic['rms_error_m'] * 100:.4f} cm, "
          f"csv at 20 Hz {sampled['rms_error_m'] * 100:.4f} cm, ratio {ratio:.4f}; "
          f"max {analytic['max_error_m'] * 100:.4f} / {sampled['max_error_m'] * 100:.4f} cm")
    assert ratio <= 1.5
    # the spline is the saddle to 1e-9 m: the flights are the same to well under 1 %
    assert math.isclose(sampled["rms_error_m"], analytic["rms_error_m"], rel_tol=0.01)
