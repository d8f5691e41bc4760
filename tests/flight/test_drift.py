"""The velocity-estimate bias observer (companion/flight/drift.py) and how the flight uses it."""

import math
import random

import pytest
from hypothesis import given, settings, strategies as st

from companion.flight.drift import VelocityBias
from companion.flight.estimator import Estimator, VehicleState
from companion.flight.phases import with_bias
from companion.mavlink.codec import Attitude, LocalPosition

DT = 0.02


def feed(obs, bias, seconds, t0=0.0, p0=(0.0, 0.0, 0.0), true_vel=(0.0, 0.0, 0.0), noise=0.0, rng=None):
    """Samples of a vehicle whose position moves at true_vel and whose velocity reads true_vel + bias."""
    p = list(p0)
    n = int(round(seconds / DT))
    for k in range(n + 1):
        t = t0 + k * DT
        jitter = [rng.gauss(0.0, noise) if rng else 0.0 for _ in range(3)]
        obs.update(t, tuple(a + j for a, j in zip(p, jitter)), tuple(v + b for v, b in zip(true_vel, bias)))
        p = [a + v * DT for a, v in zip(p, true_vel)]
    return obs.bias


def test_a_steady_bias_is_found():
    obs = VelocityBias(0.5)
    b = feed(obs, (0.4, -0.3, 0.1), 30.0, true_vel=(0.2, 0.1, 0.0))
    assert b == pytest.approx((0.4, -0.3, 0.1), abs=0.01)


def test_no_bias_reads_zero_while_moving():
    obs = VelocityBias(0.5)
    b = feed(obs, (0.0, 0.0, 0.0), 20.0, true_vel=(0.5, -0.7, 0.2))
    assert max(map(abs, b)) < 1e-9


def test_its_time_constant_is_the_bandwidth():
    """Critically damped at omega: a step of the bias is ~26 % found after 1/omega (1 - 2/e)
    and more than 90 % after 8/omega (step response 1 - (1 + w t) e^-wt)."""
    for omega in (0.5, 1.0):
        obs = VelocityBias(omega)
        b1 = feed(obs, (1.0, 0.0, 0.0), 1.0 / omega)[0]
        b8 = feed(obs, (1.0, 0.0, 0.0), 7.0 / omega, t0=1.0 / omega + DT)[0]
        assert 0.15 < b1 < 0.4 and b8 > 0.9, (omega, b1, b8)


def test_fast_position_noise_is_not_followed():
    """5 cm of white noise on the position (faster than omega): the bias stays small."""
    obs = VelocityBias(0.5)
    rng = random.Random(3)
    b = feed(obs, (0.0, 0.0, 0.0), 60.0, noise=0.05, rng=rng)
    assert max(map(abs, b)) < 0.05


def test_bounded_and_restarted_after_a_gap():
    obs = VelocityBias(2.0, max_mps=0.5)
    assert feed(obs, (3.0, 0.0, 0.0), 20.0)[0] == pytest.approx(0.5)
    obs.update(25.0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))          # 5 s of silence: start again
    assert obs.bias == (0.0, 0.0, 0.0)
    before = obs.bias
    obs.update(25.0, (9.0, 9.0, 9.0), (0.0, 0.0, 0.0))          # the same sample time again: ignored
    obs.update(24.99, (9.0, 9.0, 9.0), (0.0, 0.0, 0.0))         # reordered: ignored
    obs.update(25.0, (math.nan, 0.0, 0.0), (0.0, 0.0, 0.0))     # non-finite: ignored
    assert obs.bias == before


@settings(max_examples=60, deadline=None)
@given(st.tuples(*[st.floats(-0.8, 0.8)] * 3), st.tuples(*[st.floats(-1.0, 1.0)] * 3),
       st.floats(0.3, 2.0))
def test_any_constant_bias_is_found_at_any_speed(bias, vel, omega):
    obs = VelocityBias(omega)
    b = feed(obs, bias, 12.0 / omega + 5.0, true_vel=vel)
    assert b == pytest.approx(bias, abs=0.02)


def test_the_estimator_reports_it_and_predicts_with_the_rate():
    """Estimator(bias=...): the state carries the bias; the position is extrapolated at v - b."""
    e = Estimator(0.5, bias=VelocityBias(1.0))
    for k in range(1500):                           # 30 s: velocity reads 0.5 m/s, position still
        t = k * DT
        e.update(LocalPosition(t, int(round(t * 1000)), (1.0, 2.0, 3.0), (0.5, 0.0, 0.0)))
        e.update(Attitude(t, int(round(t * 1000)), 0.0, 0.0, 0.0, 0.0))
    s = e.estimate(29.98 + 0.015).state
    assert s.vel_bias_enu[0] == pytest.approx(0.5, abs=0.01)
    assert s.pos_enu[0] == pytest.approx(1.0, abs=0.001)          # not 1.0075: v - b is ~0
    off = Estimator(0.5)
    off.update(LocalPosition(0.0, 0, (1.0, 2.0, 3.0), (0.5, 0.0, 0.0)))
    off.update(Attitude(0.0, 0, 0.0, 0.0, 0.0, 0.0))
    assert off.estimate(0.0).state.vel_bias_enu == (0.0, 0.0, 0.0)
    e.reset()
    assert e.bias.bias == (0.0, 0.0, 0.0)


def test_the_setpoint_gets_the_bias_in_the_body_frame():
    """The vehicle heads north (ENU yaw pi/2): an eastward bias is to its right (FLU -y)."""
    s = VehicleState(0.0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), math.pi / 2, 0.0, (0.3, 0.0, -0.1))
    v = with_bias((1.0, 0.0, 0.0), s)
    assert v == pytest.approx((1.0, -0.3, -0.1), abs=1e-12)
    zero = VehicleState(0.0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 1.0, 0.0)
    assert with_bias((1.0, 2.0, 3.0), zero) == (1.0, 2.0, 3.0)
