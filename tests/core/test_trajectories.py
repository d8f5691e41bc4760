import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from companion.settings.config import BUILTIN_TRAJECTORIES, TrajectoryConfig, WaypointsParams
from companion.core.trajectories import Waypoints, make_trajectory, min_jerk

times = st.floats(0.0, 200.0, allow_nan=False)


EPS = 1e-5


def central_difference(f, t: float) -> np.ndarray:
    return (np.array(f(t + EPS)) - np.array(f(t - EPS))) / (2 * EPS)


@pytest.mark.parametrize("name", BUILTIN_TRAJECTORIES)
@given(t=times)
def test_velocity_is_the_derivative_of_position(name, t):
    traj = make_trajectory(TrajectoryConfig(), name)
    t = max(t, EPS)
    assert np.allclose(traj.at(t)[1], central_difference(lambda s: traj.at(s)[0], t), atol=1e-6)


@pytest.mark.parametrize("name", BUILTIN_TRAJECTORIES)
@given(t=times)
def test_acceleration_is_the_derivative_of_velocity(name, t):
    traj = make_trajectory(TrajectoryConfig(), name)
    t = max(t, EPS)
    # the waypoints' acceleration is continuous (zero at the joints): central differences hold
    assert np.allclose(traj.accel(t), central_difference(lambda s: traj.at(s)[1], t), atol=1e-5)
    assert np.allclose(traj.shifted((1.0, 2.0, 3.0)).accel(t), traj.accel(t))


def test_saddle_is_the_papers():
    traj = make_trajectory(TrajectoryConfig(), "saddle")
    t = 12.3
    h, hd = traj.at(t)
    assert h == pytest.approx((0.07 * t, 0.2 + 0.7 * math.sin(0.2 * t), 3 + 0.2 * math.sin(0.4 * t)))
    assert hd == pytest.approx((0.07, 0.14 * math.cos(0.2 * t), 0.08 * math.cos(0.4 * t)))
    assert traj.start() == pytest.approx((0.0, 0.2, 3.0))


def test_waypoints_pass_through_every_point_with_zero_velocity():
    traj = Waypoints.from_params(WaypointsParams())
    for pt, t in zip(traj.points, traj.times):
        h, hd = traj.at(t)
        assert h == pytest.approx(pt)
        assert np.allclose(hd, 0.0)
    assert traj.at(traj.duration_s + 10.0) == (traj.points[-1], (0.0, 0.0, 0.0))


def test_min_jerk_ends():
    assert min_jerk(0.0) == (0.0, 0.0) and min_jerk(1.0) == (1.0, 0.0)
    assert min_jerk(0.5)[0] == pytest.approx(0.5)


def test_shifted_translates_position_only():
    traj = make_trajectory(TrajectoryConfig(), "circle")
    moved = traj.shifted((1.0, -2.0, 0.5))
    h, hd = traj.at(3.0)
    h2, hd2 = moved.at(3.0)
    assert np.allclose(np.array(h2) - np.array(h), (1.0, -2.0, 0.5)) and hd2 == hd


def test_unknown_name():
    with pytest.raises(ValueError, match="unknown trajectory"):
        make_trajectory(TrajectoryConfig(), "spiral")
