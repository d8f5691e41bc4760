"""The arm's reaction on the body: momentum conservation, and the closed loop rejects it."""

from __future__ import annotations

import math

import pytest
from pymavlink.dialects.v20 import ardupilotmega as M

from tests.support.mockhelpers import fast_config, fly_to
from sitl_mock.dynamics.arm import ArmReaction, link_moment_frd
from sitl_mock.config import ArmParams, ServoParams, with_changes
from sitl_mock.io.lockstep import GroundStation, Lockstep
from sitl_mock.dynamics.servos import Servos

pytestmark = pytest.mark.timeout(60)


def test_reaction_integrates_to_minus_moment_over_mass():
    """Double integral of the reaction = -(change of m2 p2 + m3 p3) / M (momentum conservation)."""
    p, mass, dt = ArmParams(), 2.5, 0.01
    arm = ArmReaction(p, mass)
    servos = Servos(ServoParams(slew_pwm_s=1000.0))
    for n in (9, 10, 11):
        servos.set(n, 1500.0)
    v = [0.0, 0.0, 0.0]
    x = [0.0, 0.0, 0.0]
    yaw = math.pi / 2                          # facing east: "forward" is +e
    for _ in range(5):                         # first commands snap (no impulse), then rest
        servos.step(dt)
        assert arm.step(servos.value, yaw, dt) == (0.0, 0.0, 0.0)
    servos.set(10, 1000.0)                     # shoulder swings
    for _ in range(200):
        servos.step(dt)
        a = arm.step(servos.value, yaw, dt)
        for i in range(3):
            v[i] += a[i] * dt
            x[i] += v[i] * dt
    s0 = link_moment_frd(p, 0.0, 0.0, 0.0)
    s1 = link_moment_frd(p, 0.0, -500 * p.rad_per_us[1], 0.0)
    d_fwd, d_down = (s1[0] - s0[0]) / mass, (s1[2] - s0[2]) / mass
    assert max(abs(c) for c in v) < 1e-3                        # at rest again
    assert x[1] == pytest.approx(-d_fwd, rel=0.05, abs=1e-4)    # east = forward
    assert x[2] == pytest.approx(-d_down, rel=0.05, abs=1e-4)   # body down = NED down
    assert abs(x[0]) < 1e-6


def test_closed_loop_rejects_the_arm_swing():
    # the estimate's velocity error off: it moves the truth by itself (error / PSC_POSXY_P)
    gcs = GroundStation(Lockstep(with_changes(fast_config(), "noise", estimate="off")))
    fly_to(gcs, 5.0)
    ap = gcs.link.autopilot
    for n in (9, 10, 11):
        gcs.command(M.MAV_CMD_DO_SET_SERVO, n, 1500)
    gcs.run(2.0)
    p0 = ap.truth().pos_ned
    gcs.command(M.MAV_CMD_DO_SET_SERVO, 10, 2000)          # swing the shoulder up fast
    worst = 0.0
    for _ in range(150):
        gcs.run(0.02)
        worst = max(worst, abs(ap.truth().pos_ned[0] - p0[0]))
    assert 0.002 < worst < 0.05                             # felt, and held
    assert abs(ap.truth().pos_ned[0] - p0[0]) < 0.01


def test_disabled_arm_has_no_effect():
    arm = ArmReaction(ArmParams(enabled=False), 2.5)
    outs = [0.0] * 16
    for k in range(20):
        outs[9] = 1000.0 + 50 * k
        assert arm.step(outs, 0.0, 0.01) == (0.0, 0.0, 0.0)
