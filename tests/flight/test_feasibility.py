"""``amm check``: the mission against the vehicle and the arm (companion/flight/feasibility.py),
and ``amm fly`` (every mode) and ``amm serve`` refusing an infeasible mission before anything is sent."""

from __future__ import annotations

import json
import socket
import time
from pathlib import Path

import pytest

from companion import cli
from companion.flight import feasibility
from companion.runtime import app
from companion.settings.config import load_config
from companion.settings.params import ConfigError

CONFIG = Path(__file__).resolve().parents[2] / "config"
SHIPPED = sorted(str(p.relative_to(CONFIG)) for p in list((CONFIG / "missions").glob("*.toml"))
                 + list((CONFIG / "sweeps" / "missions").glob("*.toml")))
FAST = {"trajectory": {"name": "circle", "circle": {"radius": 5.0, "period_s": 0.5}}}       # 63 m/s
ABSURD = {"trajectory": {"name": "circle", "circle": {"radius": 5.0, "period_s": 1e-9}}}


def verdict(mission="missions/saddle.toml", over=None, service=False):
    cfg = load_config(mission, over)
    core = app.make_core(cfg)
    return feasibility.check(cfg, core, app.track_duration(cfg, core),
                             service or cfg.mission.shift_to_start, service)


@pytest.mark.parametrize("mission", SHIPPED + ["default.toml"])
def test_every_shipped_mission_is_feasible(mission):
    over = {"mission": {"duration_s": 60.0}} if mission == "default.toml" else None
    v = verdict(mission, over)
    assert v.feasible, (mission, v.problem)
    assert verdict(mission, over, service=True).feasible          # as amm serve checks it


def test_the_63_mps_circle_is_refused_on_speed_at_its_start():
    v = verdict(over=FAST)
    assert not v.feasible and v.first.check == "vehicle speed, horizontal"
    assert v.first.key == "limits.vel_max_flu[0:2]"
    assert "t = 0.00 s" in v.problem and "exceeds limits.vel_max_flu[0:2] = 2 m/s" in v.problem
    speed = float(v.problem.split("horizontal ")[1].split(" m/s")[0])
    assert 20.0 < speed < 63.0                      # the vehicle's share; the arm takes the rest
    rows = {r.check: r for r in v.rows}
    assert rows["vehicle speed, horizontal"].value == pytest.approx(2 * 3.14159 * 5 / 0.5, rel=0.02)


def test_a_period_of_1e_9_s_is_refused():
    v = verdict(over=ABSURD)
    assert not v.feasible and v.first.check == "vehicle speed, horizontal" and "t = 0.00 s" in v.problem


def test_an_acceleration_the_inner_loop_cannot_follow():
    # 1 m/s on a 0.2 m circle: 5 m/s^2 of centripetal acceleration, inside the speed limits
    v = verdict(over={"trajectory": {"name": "circle", "circle": {"radius": 0.2, "period_s": 1.2566}},
                      "limits": {"yaw_rate_max": 6.0, "joint_rate_max": [20.0, 20.0, 20.0]}})
    rows = {r.check: r for r in v.rows}
    assert rows["vehicle speed, horizontal"].ok
    assert not rows["vehicle acceleration"].ok and rows["vehicle acceleration"].value > 2.5
    assert not v.feasible


def test_a_joint_the_law_stops_at_its_limit():
    # q1 may move 0.02 rad: the 1 m/s circle's tangential share runs it into its limit
    v = verdict("sweeps/missions/circle_1mps.toml",
                {"arm": {"joint_min": [-0.01, -1.57, 0.0], "joint_max": [0.01, 0.5, 2.5]},
                 "gains": {"nullspace": {"enabled": False}}})
    rows = {r.check: r for r in v.rows}
    assert not rows["joint margin to its limits"].ok
    assert "joint q1 stopped at its limit" in rows["joint margin to its limits"].broken[2]


def test_a_trajectory_leaving_the_fence_names_where():
    v = verdict(over={"geofence": {"max_enu_m": [2.0, 10.0, 8.0]}})
    assert not v.feasible and v.first.key == "geofence"
    assert "the trajectory leaves the fence at t = " in v.problem and "x=" in v.problem
    t = float(v.problem.split("at t = ")[1].split(" s")[0])
    assert 18.0 < t < 29.0          # the end effector reaches 2 m at 28.6 s, the vehicle behind it earlier


def test_the_go_to_start_through_the_fence_and_too_long():
    v = verdict(over={"geofence": {"min_enu_m": [-10.0, -10.0, 2.9]}})
    assert not v.feasible and "the go-to-start leaves the fence at t = " in v.problem
    far = {"trajectory": {"name": "hover", "hover": {"point": [45.0, 45.0, 3.0]}},
           "geofence": {"min_enu_m": [-50.0, -50.0, 0.0], "max_enu_m": [50.0, 50.0, 20.0]}}
    v = verdict(over=far)
    assert not v.feasible and v.first.check == "go-to-start time" and "failsafe.phase_timeout_s" in v.problem


def test_a_shifted_trajectory_is_checked_by_its_extent():
    over = {"geofence": {"max_enu_m": [2.0, 10.0, 8.0]}, "mission": {"shift_to_start": True}}
    v = verdict(over=over)                           # 4.2 m of x in a 12 m box: fits wherever it starts
    assert v.feasible, v.problem
    v = verdict(over={"geofence": {"min_enu_m": [-1.0, -10.0, 0.0], "max_enu_m": [2.0, 10.0, 8.0]}},
                service=True)                        # as amm serve: no take-off, no go-to-start of ours
    assert not v.feasible and "spans 4.20 m in x, more than the fence's 3.00 m" in v.problem


def test_a_python_trajectory_that_fails_on_the_way_is_found_before_the_flight(tmp_path):
    (tmp_path / "paths.py").write_text("def f(t):\n    if t > 3.0:\n        raise RuntimeError('boom')\n"
                                       "    return (0.0, 0.0, 3.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)\n")
    m = tmp_path / "p.toml"
    m.write_text('base = "missions/saddle.toml"\n[trajectory]\nname = "python"\n'
                 '[trajectory.python]\ntarget = "paths.py:f"\n')
    v = verdict(str(m))
    assert not v.feasible and "the law holds at t = 3.02 s" in v.problem and "non-finite" in v.problem


def test_the_table_and_the_json(capsys):
    assert cli.main(["check", "saddle"]) == 0
    out = capsys.readouterr()
    assert "vehicle speed, horizontal" in out.out and "feasible" in out.out and out.err == ""
    assert cli.main(["check", "saddle", "--json"]) == 0
    s = json.loads(capsys.readouterr().out)
    assert s["feasible"] is True and s["first"] is None and len(s["rows"]) == 10


def test_check_exits_2_naming_the_first_limit(tmp_path, capsys):
    m = tmp_path / "fast.toml"
    m.write_text('base = "missions/saddle.toml"\n[trajectory]\nname = "circle"\n'
                 '[trajectory.circle]\nradius = 5.0\nperiod_s = 0.5\n')
    assert cli.main(["check", str(m), "--json"]) == 2
    out = capsys.readouterr()
    assert json.loads(out.out)["feasible"] is False
    lines = out.err.strip().splitlines()
    assert len(lines) == 1 and str(m) in lines[0] and "limits.vel_max_flu" in lines[0] and "t = 0.00 s" in lines[0]
    assert cli.main(["check", str(tmp_path / "nothing.toml")]) == 2      # a bad file: one line too
    assert len(capsys.readouterr().err.strip().splitlines()) == 1


class Listener:
    """A UDP socket on 127.0.0.1 standing for the vehicle: it must receive nothing."""

    def __init__(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.setblocking(False)
        self.port = self.sock.getsockname()[1]

    def received(self) -> int:
        time.sleep(0.05)
        n = 0
        while True:
            try:
                n += len(self.sock.recv(65536))
            except BlockingIOError:
                return n


@pytest.fixture
def listener():
    lst = Listener()
    yield lst
    lst.sock.close()


@pytest.mark.parametrize("over", ["fast", "absurd"])
@pytest.mark.parametrize("mode", ["connect", "sim", "lockstep", "serve"])
def test_fly_in_every_mode_and_serve_refuse_an_infeasible_mission(tmp_path, capsys, listener, mode, over):
    m = tmp_path / "bad.toml"
    period = "0.5" if over == "fast" else "1e-9"
    m.write_text(f'base = "missions/short.toml"\n[trajectory]\nname = "circle"\n'
                 f'[trajectory.circle]\nradius = 5.0\nperiod_s = {period}\n')
    out_dir = tmp_path / "out"
    argv = {"connect": ["fly", "--connect", f"udpout:127.0.0.1:{listener.port}", "--mission", str(m)],
            "sim": ["fly", "--sim", "--mission", str(m)],
            "lockstep": ["fly", "--sim", "--lockstep", "--mission", str(m)],
            "serve": ["serve", "--connect", f"udpout:127.0.0.1:{listener.port}", "--config", str(m)]}[mode]
    if mode != "serve":
        argv += ["--out", str(out_dir), "--json"]
    assert cli.main(argv) == 2
    out = capsys.readouterr()
    lines = [ln for ln in out.err.splitlines() if ln.strip()]
    assert out.out == "" and len(lines) == 1, out
    assert str(m) in lines[0] and "infeasible mission (amm check)" in lines[0] and "limits.vel_max_flu" in lines[0]
    assert listener.received() == 0 and not out_dir.exists()       # nothing sent, no mock, no logs


def test_a_refused_config_error_is_the_first_limit():
    cfg = load_config("missions/saddle.toml", FAST)
    core = app.make_core(cfg)
    with pytest.raises(ConfigError) as err:
        app.check_feasible(cfg, core, 60.0, False)
    assert err.value.key == "limits.vel_max_flu[0:2]"
