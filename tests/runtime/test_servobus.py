"""The direct servo bus (servos.bus): the Maestro's bytes, the registry, the setting, the router."""

import os
import select

import pytest
from hypothesis import given, settings, strategies as st

from companion.flight.intents import ActuatorCommand, OurHeartbeat, ServoCommand
from companion.runtime import app, servobus
from companion.runtime.servobus import BusRouter, Maestro, MicroMaestro, ServoBusError
from companion.settings.config import load_config
from companion.settings.params import ConfigError
from companion.settings.sections import BusSpec, parse_bus


def decode(data: bytes) -> list:
    """Maestro compact-protocol frames back as ("one", channel, target) / ("multi", first, [targets])."""
    out, i = [], 0
    while i < len(data):
        if data[i] == 0x84:
            out.append(("one", data[i + 1], data[i + 2] | data[i + 3] << 7))
            i += 4
        elif data[i] == 0x9F:
            n, first = data[i + 1], data[i + 2]
            out.append(("multi", first, [data[i + 3 + 2 * k] | data[i + 4 + 2 * k] << 7 for k in range(n)]))
            i += 3 + 2 * n
        else:
            raise AssertionError(f"not a command byte at {i}: {data.hex()}")
    return out


def test_set_target_bytes_as_the_guide_gives_them():
    # The user's guide's example: channel 2 to 1500 us (6000 quarter-us) is 0x84 0x02 0x70 0x2E.
    assert Maestro("loop://").frame({2: 1500.0}) == bytes((0x84, 0x02, 0x70, 0x2E))


def test_consecutive_joints_go_in_one_set_multiple_targets_frame():
    m = Maestro("loop://")
    # 1500 us -> 6000 = 0x2E70; 1000 us -> 4000 = 0x1FA0; 1999.75 us -> 7999 = 0x3E3F
    assert m.frame({9: 1500.0, 10: 1000.0, 11: 1999.75}) == bytes(
        (0x9F, 3, 9, 0x70, 0x2E, 0x20, 0x1F, 0x3F, 0x3E))


def test_a_gap_is_filled_with_the_last_targets_else_separate_frames():
    m = Maestro("loop://")
    assert decode(m.frame({9: 1500.0, 11: 1600.0})) == [("one", 9, 6000), ("one", 11, 6400)]  # 10 unknown
    m.frame({10: 1200.0})
    assert decode(m.frame({9: 1510.0, 11: 1610.0})) == [("multi", 9, [6040, 4800, 6440])]
    assert decode(m.frame({3: 1500.0, 9: 1400.0})) == [("one", 3, 6000), ("one", 9, 5600)]


def test_micro_maestro_has_no_multiple_targets():
    m = MicroMaestro("loop://")
    assert decode(m.frame({0: 1500.0, 1: 1500.0, 2: 1700.0})) == [
        ("one", 0, 6000), ("one", 1, 6000), ("one", 2, 6800)]


def test_targets_are_clamped_to_the_protocols_range_and_nan_is_left_out():
    m = Maestro("loop://")
    # 14 bits of quarter-us at most; never 0 (that would switch the pulses off)
    assert decode(m.frame({0: 5000.0, 1: -20.0, 2: 0.0})) == [("multi", 0, [16383, 1, 1])]
    assert m.frame({4: float("nan")}) == b""
    assert decode(m.frame({4: float("nan"), 5: 1500.1})) == [("one", 5, 6000)]


@settings(max_examples=200, deadline=None)
@given(st.dictionaries(st.integers(0, 23), st.floats(-1e4, 1e4, allow_nan=False), min_size=1, max_size=24))
def test_every_target_arrives_once_with_data_bytes_below_0x80(channel_pwm):
    data = Maestro("loop://").frame(channel_pwm)
    got = {}
    for kind, ch, t in decode(data):
        for k, target in enumerate([t] if kind == "one" else t):
            assert ch + k not in got
            got[ch + k] = target
    assert got == {ch: min(max(round(p * 4), 1), 16383) for ch, p in channel_pwm.items()}
    commands = [i for i, b in enumerate(data) if b & 0x80]
    assert all(data[i] in (0x84, 0x9F) for i in commands)


def test_the_bytes_reach_a_serial_device_a_pty():
    master, slave = os.openpty()
    bus = Maestro(os.ttyname(slave), 115200)
    try:
        bus.open()
        assert bus.write({9: 1500.0, 10: 1250.0, 11: 1750.0}) == 9
        assert bus.write({10: 1251.0}) == 4
        data = b""
        while len(data) < 13 and select.select([master], [], [], 5.0)[0]:   # bounded wait
            data += os.read(master, 64)
        assert decode(data) == [("multi", 9, [6000, 5000, 7000]), ("one", 10, 5004)]
    finally:
        bus.close()
        bus.close()                                   # idempotent
        os.close(master)
        os.close(slave)


def test_loop_url_and_a_write_after_close():
    bus = Maestro("loop://")
    bus.open()
    try:
        bus.write({0: 1500.0})
        assert bus.port.read(4) == bytes((0x84, 0, 0x70, 0x2E))
    finally:
        bus.close()
    with pytest.raises(ServoBusError, match="not open"):
        bus.write({0: 1500.0})


def test_a_bad_device_is_a_clear_error_naming_it():
    with pytest.raises(ServoBusError, match="/nonexistent/servo-tty"):
        Maestro("/nonexistent/servo-tty").open()


def test_parse_bus():
    assert parse_bus("autopilot") is None
    assert parse_bus("maestro:/dev/ttyACM0") == BusSpec("maestro", "/dev/ttyACM0", None)
    assert parse_bus("maestro:/dev/ttyAMA0,57600") == BusSpec("maestro", "/dev/ttyAMA0", 57600)
    assert parse_bus("maestro:loop://") == BusSpec("maestro", "loop://", None)
    for bad in ("", "maestro", "maestro:", "Maestro:/dev/x", "maestro:/dev/x,fast", "maestro:/dev/x,100"):
        with pytest.raises(ValueError):
            parse_bus(bad)


def test_the_setting_is_checked_naming_the_key():
    assert load_config("default.toml").servos.bus == "autopilot"          # the default
    with pytest.raises(ConfigError) as err:
        load_config("default.toml", {"servos": {"bus": "maestro"}})
    assert err.value.key == "servos.bus" and "SCHEME:DEVICE" in str(err.value)
    with pytest.raises(ConfigError) as err:                             # channel 0: only on a bus
        load_config("default.toml", {"servos": {"joints": [{"channel": 0}, {"channel": 10}, {"channel": 11}]}})
    assert err.value.key == "servos.joints[0].channel"
    cfg = load_config("default.toml", {"servos": {"bus": "maestro:/dev/ttyACM0",
                                                  "joints": [{"channel": 0}, {"channel": 10}, {"channel": 11}]}})
    assert cfg.servos.direct and cfg.servos.joints[0].channel == 0


def test_make_bus_knows_its_drivers_and_their_channels():
    assert servobus.make_bus(load_config("default.toml")) is None
    bus = servobus.make_bus(load_config("default.toml", {"servos": {"bus": "maestro:/dev/ttyACM0,57600"}}))
    assert type(bus) is Maestro and bus.device == "/dev/ttyACM0" and bus.baud == 57600 and bus.port is None
    assert servobus.DRIVERS["maestro"] is Maestro and servobus.DRIVERS["micromaestro"] is MicroMaestro
    with pytest.raises(ConfigError) as err:
        servobus.make_bus(load_config("default.toml", {"servos": {"bus": "herkulex:/dev/ttyUSB0"}}))
    assert err.value.key == "servos.bus" and "maestro" in err.value.problem and "dynamixel" in err.value.problem
    with pytest.raises(ConfigError) as err:      # the default channels 9-11 are not on a Micro Maestro
        servobus.make_bus(load_config("default.toml", {"servos": {"bus": "micromaestro:/dev/ttyACM0"}}))
    assert err.value.key == "servos.joints[0].channel" and "0-5" in err.value.problem


def test_px4_with_a_direct_bus_is_not_held_to_actuator_set_1():
    with pytest.raises(ConfigError):
        load_config("default.toml", {"profile": {"autopilot": "px4"}})
    cfg = load_config("default.toml", {"profile": {"autopilot": "px4"}, "servos": {"bus": "maestro:/dev/ttyACM0"}})
    assert [j.channel for j in cfg.servos.joints] == [9, 10, 11]


class Recorder:
    def __init__(self, fail=False):
        self.writes, self.fail = [], fail

    def write(self, channel_pwm):
        if self.fail:
            raise ServoBusError("/dev/ttyACM0: write failed: gone")
        self.writes.append(dict(channel_pwm))
        return 4 * len(channel_pwm)


def test_the_router_takes_the_arm_commands_in_one_write_and_leaves_the_rest():
    rec, notes = Recorder(), []
    r = BusRouter(rec, "maestro:/dev/ttyACM0", notes.append)
    hb = OurHeartbeat()
    rest = r.route([ServoCommand(9, 1500), hb, ServoCommand(10, 1400)], 1.0)
    assert rest == [hb] and rec.writes == [{9: 1500, 10: 1400}]
    assert r.route([ActuatorCommand((0.0, -1.0, float("nan"), 0.0, 0.0, 0.0)), hb], 1.1) == [hb]
    assert rec.writes[-1] == {1: 1500.0, 2: 1000.0, 4: 1500.0, 5: 1500.0, 6: 1500.0}
    assert r.route([hb], 1.2) == [hb] and len(rec.writes) == 2        # no arm command: no write
    assert r.report() == {"bus": "maestro:/dev/ttyACM0", "writes": 2, "targets": 7, "bytes": 28, "errors": 0}
    assert r.last == (1.1, rec.writes[-1]) and notes == []


def test_a_failed_write_is_counted_and_noted_once():
    notes = []
    r = BusRouter(Recorder(fail=True), "maestro:/dev/ttyACM0", notes.append)
    for k in range(3):
        assert r.route([ServoCommand(9, 1500)], float(k)) == []
    assert r.errors == 3 and r.writes == 0 and len(notes) == 1 and "write failed" in notes[0]


def test_the_link_budget_does_not_count_arm_commands_on_a_direct_bus():
    from companion.mavlink.link import parse_url
    serial_link = parse_url("/dev/ttyAMA0,57600")
    cfg = load_config("default.toml")
    via_autopilot = app.check_budget(cfg, serial_link)
    direct = app.check_budget(load_config("default.toml", {"servos": {"bus": "maestro:/dev/ttyACM0"}}),
                              serial_link)
    sizes = app.measured_sizes()
    joint_hz = len(cfg.servos.joints) * cfg.servos.max_rate_hz
    assert via_autopilot.bytes_per_s_out - direct.bytes_per_s_out == pytest.approx(joint_hz * sizes.command_long)
    assert via_autopilot.bytes_per_s_in - direct.bytes_per_s_in == pytest.approx(joint_hz * sizes.command_ack)
