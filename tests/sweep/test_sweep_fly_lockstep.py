"""``amm fly --sim --lockstep``: the same report, logs and plots as a socket flight, the same
figures on every run; ``--set`` / ``--mock-set`` / ``--seed`` checked like the config files."""

from __future__ import annotations

import json

import pytest

from companion.cli.sweep_flight import fly_point
from tests.support.sweephelpers import amm

pytestmark = pytest.mark.timeout(180)
FAST = ["--mission", "short", "--set", "mission.duration_s=3.0", "--set", "mission.settle_s=1.0",
        "--mock-set", "autopilot.origin_delay_s=0.5", "--mock-set", "autopilot.prearm_delay_s=1.0"]


def test_lockstep_flight_is_the_same_on_every_run(tmp_path):
    runs = []
    for name in ("a", "b"):
        run = amm("fly", "--sim", "--lockstep", *FAST, "--seed", "3", "--mock-set", "noise.pos_std=0.01",
                  "--json", "--out", tmp_path / name)
        assert run.returncode == 0, run.stderr
        runs.append(json.loads(run.stdout))
    a, b = runs
    assert a["completed"] and a["landed"] and 0 < a["rms_error_m"] < 0.1
    assert {k: v for k, v in a.items() if k not in ("out", "files")} == \
           {k: v for k, v in b.items() if k not in ("out", "files")}
    names = sorted(f.rsplit("/", 1)[1] for f in a["files"])
    assert names == ["cycles.csv", "fig6_path.png", "fig7_error.png", "flight.tlog"]
    for n in names:
        assert (tmp_path / "a" / n).read_bytes() == (tmp_path / "b" / n).read_bytes(), n


def test_sweep_flight_matches_the_command_line_flight(tmp_path):
    comp = {"mission": {"duration_s": 3.0, "settle_s": 1.0}, "gains": {"t_lead_s": 0.2}}
    mock = {"autopilot": {"origin_delay_s": 0.5, "prearm_delay_s": 1.0}, "faults": {"loss": 0.1}}
    from companion.settings.tomlfile import resolve
    row = fly_point(str(resolve("missions/short.toml")), comp, mock, 7, 60.0)
    assert row["error"] == "" and row["completed"]
    run = amm("fly", "--sim", "--lockstep", *FAST, "--set", "gains.t_lead_s=0.2", "--mock-set", "faults.loss=0.1",
              "--seed", "7", "--json", "--out", tmp_path)
    assert json.loads(run.stdout)["rms_error_m"] == row["rms_error_m"]
    # the seed reaches the mock: another seed, other losses, other numbers
    assert fly_point(str(resolve("missions/short.toml")), comp, mock, 8, 60.0)["rms_error_m"] != row["rms_error_m"]


def test_a_flight_over_its_wall_time_is_recorded_not_raised():
    from companion.settings.tomlfile import resolve
    row = fly_point(str(resolve("missions/short.toml")), {}, {}, 1, 0.05)
    assert row["error"].startswith("FlightTimeout") and row["rms_error_m"] is None and row["compute_s"] < 10


@pytest.mark.parametrize("args, words", [
    (["--set", "gains.kk=1"], "--set: gains.kk: unknown key"),
    (["--mock-set", "faults.los=0.1"], "--mock-set: faults.los: unknown key"),
    (["--mock-set", "faults.loss=2"], "faults.loss: must be <= 1.0"),
    (["--set", "gains.t_lead_s"], "expected KEY=VALUE"),
    (["--seed", "-1"], "--seed must be >= 0"),
])
def test_bad_settings_exit_2_naming_the_key(args, words, tmp_path):
    run = amm("fly", "--sim", "--lockstep", "--mission", "short", *args, "--out", tmp_path)
    assert run.returncode == 2 and words in run.stderr, run.stderr


def test_mock_settings_need_lockstep(tmp_path):
    run = amm("fly", "--sim", "--mock-set", "faults.loss=0.1", "--out", tmp_path)
    assert run.returncode == 2 and "--mock-set and --seed need --sim --lockstep" in run.stderr
    run = amm("fly", "--lockstep", "--out", tmp_path)
    assert run.returncode == 2 and "--lockstep needs --sim" in run.stderr


def test_endless_trajectory_gives_the_socket_flights_error(tmp_path):
    mission = tmp_path / "endless.toml"
    mission.write_text('base = "default.toml"\n')
    lock = amm("fly", "--sim", "--lockstep", "--mission", mission, "--out", tmp_path)
    sock = amm("fly", "--sim", "--mission", mission, "--out", tmp_path)
    assert lock.returncode == sock.returncode == 2
    assert "mission.duration_s: the saddle trajectory is endless" in lock.stderr
    assert lock.stderr == sock.stderr


def test_an_infeasible_point_is_not_flown_and_says_why():
    """As amm fly would refuse it (amm check): the 63 m/s circle is recorded as the point's error."""
    import time
    from companion.settings.tomlfile import resolve
    fast = {"trajectory": {"name": "circle", "circle": {"radius": 5.0, "period_s": 0.5}}}
    t0 = time.perf_counter()
    row = fly_point(str(resolve("missions/short.toml")), fast, {}, 1, 60.0)
    assert row["error"].startswith("ConfigError: ") and "infeasible mission (amm check)" in row["error"]
    assert "limits.vel_max_flu" in row["error"] and row["rms_error_m"] is None
    assert time.perf_counter() - t0 < 10.0          # not flown (a flight takes several seconds)
