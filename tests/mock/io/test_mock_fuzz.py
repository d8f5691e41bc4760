"""Odd input never stops the mock: random bytes and commands with any floats."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import ardupilotmega as M

from tests.support.mockhelpers import fast_config, setpoint
from sitl_mock.io.lockstep import GroundStation, Lockstep

pytestmark = pytest.mark.timeout(60)
anyfloat = st.one_of(st.floats(allow_nan=True, allow_infinity=True, width=32),
                     st.integers(-70000, 70000).map(float))
COMMANDS = [M.MAV_CMD_COMPONENT_ARM_DISARM, M.MAV_CMD_DO_SET_MODE, M.MAV_CMD_NAV_TAKEOFF,
            M.MAV_CMD_NAV_LAND, M.MAV_CMD_DO_SET_SERVO, M.MAV_CMD_DO_SET_ACTUATOR,
            M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAV_CMD_GET_MESSAGE_INTERVAL,
            M.MAV_CMD_REQUEST_MESSAGE, M.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, 12345]


@settings(max_examples=60, deadline=None)
@given(st.sampled_from(["ardupilot", "px4"]), st.sampled_from(COMMANDS), st.lists(anyfloat, min_size=7, max_size=7))
def test_every_command_acked_whatever_the_params(profile, command, params):
    gcs = GroundStation(Lockstep(fast_config(profile)))
    gcs.run(2.2)
    gcs.command(command, *params)
    got = gcs.run(0.05)
    twice = profile == "px4" and command == M.MAV_CMD_DO_SET_MODE      # as PX4 acks it
    assert [m.command for m in got if m.get_type() == "COMMAND_ACK"] == [command] * (2 if twice else 1)
    assert gcs.link.vehicle.handler_errors == 0


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 0xFFFF), st.integers(0, 25), st.lists(anyfloat, min_size=11, max_size=11))
def test_any_setpoint_is_safe(mask, frame, f):
    gcs = GroundStation(Lockstep(fast_config()))
    gcs.run(2.2)
    gcs.send(M.MAVLink_set_mode_message(1, 1, 4))
    gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    gcs.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 3.0)
    gcs.run(4.0)
    sp = setpoint(pos=tuple(f[0:3]), vel=tuple(f[3:6]), acc=tuple(f[6:9]), yaw=f[9], yaw_rate=f[10],
                  mask=mask, frame=frame)
    gcs.run(1.0, 0.05, each=lambda t: gcs.send(sp))
    tr = gcs.link.autopilot.truth()
    assert gcs.link.vehicle.handler_errors == 0
    assert all(abs(x) < 1e4 for x in tr.pos_ned + tr.vel_ned)     # finite, bounded


@settings(max_examples=30, deadline=None)
@given(st.binary(min_size=0, max_size=600))
def test_random_bytes_are_rejected_quietly(data):
    link = Lockstep(fast_config())
    link.send(data)
    link.step(0.05)
    assert link.vehicle.handler_errors == 0
