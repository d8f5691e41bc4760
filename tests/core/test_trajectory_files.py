"""Trajectories from outside: a CSV of samples (a quintic spline) and a Python function."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from companion.core.trajectories import make_trajectory, spline_through
from companion.settings.config import load_config
from companion.settings.params import ConfigError

SADDLE = make_trajectory(load_config("missions/saddle.toml").trajectory)


def write_csv(path, rows, header="t,x,y,z"):
    path.write_text(header + "\n" + "\n".join(",".join(f"{v:.12g}" if isinstance(v, float) else str(v)
                                                       for v in row) for row in rows) + "\n")
    return path


def saddle_rows(rate_hz=20.0, duration_s=60.0):
    n = int(round(duration_s * rate_hz))
    return [(k / rate_hz, *SADDLE.at(k / rate_hz)[0]) for k in range(n + 1)]


def mission(tmp_path, body: str, name="m.toml"):
    m = tmp_path / name
    m.write_text('base = "missions/saddle.toml"\n' + body)
    return m


def csv_mission(tmp_path, rows, header="t,x,y,z"):
    write_csv(tmp_path / "path.csv", rows, header)
    return mission(tmp_path, '[trajectory]\nname = "csv"\n[trajectory.csv]\nfile = "path.csv"\n')


def test_a_csv_of_the_saddle_at_20_hz_is_the_saddle(tmp_path):
    traj = make_trajectory(load_config(csv_mission(tmp_path, saddle_rows())).trajectory)
    assert traj.duration_s == pytest.approx(60.0)
    worst = np.zeros(3)
    for t in np.linspace(0.001, 59.999, 4001):
        (p, v), a = traj.at(t), traj.accel(t)
        (p0, v0), a0 = SADDLE.at(t), SADDLE.accel(t)
        worst = np.maximum(worst, [max(map(abs, np.subtract(p, p0))), max(map(abs, np.subtract(v, v0))),
                                   max(map(abs, np.subtract(a, a0)))])
    # measured 1e-11 m, 1e-9 m/s, 1e-7 m/s^2 (12 digits in the file): the spline is O(h^6)
    assert worst[0] < 1e-8 and worst[1] < 1e-6 and worst[2] < 1e-4, worst


@settings(max_examples=30, deadline=None)
@given(st.lists(st.floats(0.05, 2.0), min_size=7, max_size=25), st.integers(0, 2 ** 31))
def test_position_velocity_and_acceleration_are_continuous_at_every_sample(gaps, seed):
    """Any spacing: at each interior sample the left and right limits agree."""
    rng = np.random.default_rng(seed)
    t = np.concatenate([[0.0], np.cumsum(gaps)])
    xyz = rng.uniform(-1.0, 1.0, (t.size, 3))
    s = spline_through(tuple(t), tuple(map(tuple, xyz)))
    for i, ti in enumerate(t[1:-1], start=1):
        eps = 1e-9 * max(1.0, ti)
        lo, hi = ti - eps, ti + eps
        assert np.allclose(s.at(ti)[0], xyz[i], atol=1e-9)           # through the samples
        for f, tol in ((lambda x: s.at(x)[0], 1e-6), (lambda x: s.at(x)[1], 1e-5), (s.accel, 1e-3)):
            left, right = np.array(f(lo)), np.array(f(hi))
            scale = 1.0 + np.max(np.abs(left))
            assert np.allclose(left, right, atol=tol * scale), (i, left, right)


def test_velocity_and_acceleration_are_the_derivatives():
    t = (0.0, 0.3, 1.0, 1.4, 2.5, 3.0, 3.2, 4.0)
    xyz = tuple((math.sin(x), x * x, math.cos(2 * x)) for x in t)
    s, eps = spline_through(t, xyz), 1e-6
    for x in np.linspace(0.01, 3.99, 57):
        dp = (np.array(s.at(x + eps)[0]) - np.array(s.at(x - eps)[0])) / (2 * eps)
        dv = (np.array(s.at(x + eps)[1]) - np.array(s.at(x - eps)[1])) / (2 * eps)
        assert np.allclose(s.at(x)[1], dp, atol=1e-5) and np.allclose(s.accel(x), dv, atol=1e-3)


def test_times_start_anywhere_and_the_ends_hold(tmp_path):
    rows = [(100.0 + r[0], *r[1:]) for r in saddle_rows(20.0, 5.0)]
    traj = make_trajectory(load_config(csv_mission(tmp_path, rows)).trajectory)
    assert traj.duration_s == pytest.approx(5.0)
    assert traj.start() == pytest.approx(SADDLE.start())
    assert traj.at(-1.0) == (traj.start(), (0.0, 0.0, 0.0))
    assert traj.at(99.0)[1] == (0.0, 0.0, 0.0) and traj.accel(99.0) == (0.0, 0.0, 0.0)
    assert traj.at(99.0)[0] == pytest.approx(SADDLE.at(5.0)[0])


def test_a_yaw_column_is_read_and_carried(tmp_path):
    rows = [(*r, 0.1 * k) for k, r in enumerate(saddle_rows(20.0, 2.0))]
    traj = make_trajectory(load_config(csv_mission(tmp_path, rows, "t,x,y,z,yaw")).trajectory)
    assert traj.yaw[3] == pytest.approx(0.3) and len(traj.yaw) == len(rows)


def test_the_file_is_relative_to_the_toml_that_names_it(tmp_path):
    sub = tmp_path / "paths"
    sub.mkdir()
    write_csv(sub / "p.csv", saddle_rows(20.0, 3.0))
    base = mission(sub, '[trajectory]\nname = "csv"\n[trajectory.csv]\nfile = "p.csv"\n', "base.toml")
    top = tmp_path / "top.toml"
    top.write_text(f'base = "{base.relative_to(tmp_path)}"\n[mission]\nduration_s = 3.0\n')
    assert load_config(top).trajectory.csv.file == str(sub / "p.csv")


BAD = {
    "time not increasing": ([(0.0, 0, 0, 3), (0.1, 0, 0, 3), (0.1, 0, 0, 3)], "row 3 (line 4): t = 0.1 s does not increase"),
    "time going back": ([(0.0, 0, 0, 3), (0.2, 0, 0, 3), (0.1, 0, 0, 3)], "row 3 (line 4): t = 0.1 s does not increase"),
    "nan": ([(0.0, 0, 0, 3), (0.1, "nan", 0, 3)], "row 2 (line 3): x = nan is not finite"),
    "inf": ([(0.0, 0, 0, 3), (0.1, 0, 0, "inf")], "row 2 (line 3): z = inf is not finite"),
    "text": ([(0.0, 0, 0, 3), (0.1, 0, "a", 3)], "row 2 (line 3): y = 'a' is not a number"),
    "short row": ([(0.0, 0, 0, 3), (0.1, 0, 0)], "row 2 (line 3): 3 values, expected 4"),
    "too few rows": ([(0.1 * k, 0, 0, 3) for k in range(5)], "5 rows; the quintic spline needs at least 6"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_rows_are_refused_by_their_row_number(tmp_path, case):
    rows, text = BAD[case]
    rows = rows + [(10.0 + k, 0, 0, 3) for k in range(6)] if case != "too few rows" else rows
    m = csv_mission(tmp_path, rows)
    with pytest.raises(ConfigError) as err:
        load_config(m)
    msg = str(err.value)
    assert msg.startswith(f"{m}: trajectory.csv.file: {tmp_path / 'path.csv'}: ") and text in msg, msg
    assert "\n" not in msg


@pytest.mark.parametrize("header,text", [("t,x,y", "the header must name"), ("t,x,y,z,w", "the header must name"),
                                         ("t,x,x,z", "the header must name")])
def test_a_bad_header_is_refused(tmp_path, header, text):
    with pytest.raises(ConfigError, match=text):
        load_config(csv_mission(tmp_path, [(0.1 * k, 0, 0, 3) for k in range(8)], header))


def test_a_missing_file_and_a_missing_key(tmp_path):
    with pytest.raises(ConfigError, match="path.csv: no such file"):
        load_config(mission(tmp_path, '[trajectory]\nname = "csv"\n[trajectory.csv]\nfile = "path.csv"\n'))
    with pytest.raises(ConfigError, match="trajectory.csv.file: name = 'csv' needs the file"):
        load_config(mission(tmp_path, '[trajectory]\nname = "csv"\n'))


FUNCS = '''
import math

def saddle(t):
    return ((0.07 * t, 0.2 + 0.7 * math.sin(0.2 * t), 3 + 0.2 * math.sin(0.4 * t)),
            (0.07, 0.14 * math.cos(0.2 * t), 0.08 * math.cos(0.4 * t)),
            (0.0, -0.028 * math.sin(0.2 * t), -0.032 * math.sin(0.4 * t)))

def breaks_later(t):
    if t > 1.0:
        raise RuntimeError("boom")
    return saddle(t)

def wrong(t):
    return (1.0, 2.0)
'''


def python_mission(tmp_path, target):
    (tmp_path / "funcs.py").write_text(FUNCS)
    return mission(tmp_path, f'[trajectory]\nname = "python"\n[trajectory.python]\ntarget = "{target}"\n')


def test_a_python_function_from_a_file_next_to_the_mission(tmp_path):
    traj = make_trajectory(load_config(python_mission(tmp_path, "funcs.py:saddle")).trajectory)
    for t in (0.0, 3.3, 41.0):
        assert traj.at(t)[0] == pytest.approx(SADDLE.at(t)[0]) and traj.at(t)[1] == pytest.approx(SADDLE.at(t)[1])
        assert traj.accel(t) == pytest.approx(SADDLE.accel(t))
    assert traj.duration_s is None                      # endless: the mission's duration_s says how long


def test_a_python_function_from_an_importable_module(tmp_path, monkeypatch):
    (tmp_path / "amm_test_paths.py").write_text(FUNCS)
    monkeypatch.syspath_prepend(str(tmp_path))
    cfg = load_config("missions/saddle.toml", {"trajectory": {"name": "python",
                                                              "python": {"target": "amm_test_paths:saddle"}}})
    assert make_trajectory(cfg.trajectory).at(2.0)[0] == pytest.approx(SADDLE.at(2.0)[0])
    with pytest.raises(ConfigError, match="must return"):
        load_config("missions/saddle.toml", {"trajectory": {"name": "python", "python": {"target": "math:cos"}}})


def test_a_function_that_fails_in_flight_gives_nan_not_an_exception(tmp_path):
    traj = make_trajectory(load_config(python_mission(tmp_path, "funcs.py:breaks_later")).trajectory)
    assert all(math.isnan(x) for x in traj.at(2.0)[0] + traj.accel(2.0))


@pytest.mark.parametrize("target,text", [("funcs.py:wrong", "must return"), ("funcs.py:nothing", "has no function"),
                                         ("nosuchmodule_xyz:f", "cannot import nosuchmodule_xyz"),
                                         ("nocolon", "expected 'module:function'"),
                                         ("gone.py:f", "gone.py: no such file")])
def test_bad_python_targets_are_refused(tmp_path, target, text):
    with pytest.raises(ConfigError, match=text) as err:
        load_config(python_mission(tmp_path, target))
    assert "trajectory.python.target" in str(err.value)
