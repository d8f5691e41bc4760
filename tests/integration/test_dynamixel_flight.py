"""A Dynamixel arm (protocol 2.0) with feedback, against an emulated bus on a pty.

The driver (companion/runtime/dynamixel.py, on ROBOTIS' SDK) talks to
tests/support/dxl_emulator.py, a device written from the protocol with its own
CRC and parsing. Lockstep flights against the mock: the arm's goals are sync
written and its present positions sync read every cycle, the law and the
error use the measured angles, and a joint that stops following (a stall, an
error bit, no answer: bad CRCs, the device unplugged) is a failsafe after
which the arm holds where it is (or goes limp), never jumping.
"""

from __future__ import annotations

import csv
import math

import pytest

from companion import cli
from companion.cli.lockstep import fly_lockstep
from companion.runtime import servobus
from companion.runtime.flightlog import CycleCsv
from companion.settings.config import load_config
from companion.settings.params import ConfigError
from tests.support import dxl_emulator as dx
from tests.support.helpers import one_json, proc  # noqa: F401 (fixture)

pytestmark = pytest.mark.timeout(120)
LIMITS = [(-1.57, 1.57), (-1.57, 0.5), (0.0, 2.5)]
#: The servos' answers are awaited 0.25 s, not the SDK's 34 ms: the emulator is a thread of this
#: process, and with both cores saturated it may not run for tens of milliseconds.
PATIENT = 0.25
JOINTS = [{"id": i + 1, "channel": 9 + i, "min_rad": lo, "max_rad": hi} for i, (lo, hi) in enumerate(LIMITS)]
RAD = dx.UNITS_PER_TURN / (2 * math.pi)


@pytest.fixture
def emu():
    e = dx.DynamixelEmulator()
    yield e
    e.close()


def config(emu, **servos):
    return load_config("missions/short.toml", {"servos": {"bus": f"dynamixel:{emu.device},1000000",
                                                          "joints": JOINTS, "answer_timeout_s": PATIENT,
                                                          **servos}})


class Records:
    def __init__(self) -> None:
        self.rows = []

    def write(self, log) -> None:
        self.rows.append((log.t_s, log.phase, tuple(log.q_arm), tuple(log.q_cmd)))


def fly(emu, cfg, fault=None, after_s=2.0, logs=None):
    """Fly ``cfg`` with its bus opened; ``fault(emu)`` ``after_s`` into the tracking."""
    bus = servobus.make_bus(cfg)
    bus.open()
    state = {"t0": None, "done": False}

    def each(runner, _lk):
        if fault is None or state["done"] or runner.phase.value != "track":
            return
        now = runner.clock.now()
        state["t0"] = state["t0"] if state["t0"] is not None else now
        if now - state["t0"] >= after_s:
            state["done"] = True
            fault(emu)
    notes = []
    try:
        runner = fly_lockstep(cfg, bus=bus, each=each, logs=logs, until_s=300.0,
                              on_note=lambda t, text: notes.append(text))
    finally:
        bus.close()
    return runner, runner.summary(), notes


def test_a_flight_syncs_goals_and_positions_every_cycle_and_flies_on_the_measured_angles(emu, tmp_path):
    emu.servos[3].set(dx.GOAL, 4, 3500)        # an old goal left in the servo: engaging must not go there
    rec = Records()
    csv_path = tmp_path / "cycles.csv"
    sink = CycleCsv(csv_path)
    runner, s, _notes = fly(emu, config(emu), logs=[rec, sink])
    sink.close()
    assert s["completed"] and s["landed"] and s["failsafes"] == [], s
    rep = runner.bus.report()
    cycles = len(rec.rows)
    assert rep["reads"] == emu.counts[dx.SYNC_READ] and rep["reads"] >= cycles       # a sync read every cycle
    commanded = sum(1 for r in rec.rows if r[1] in ("takeoff", "goto_start", "track", "hold"))
    assert emu.counts[dx.SYNC_WRITE] == rep["writes"] >= commanded - 2 > 500         # ... a sync write too
    # engaging: the first goal of each servo was its present position (2048), not the old 3500
    first = {}
    for _reads, dxl_id, goal in emu.goals:
        first.setdefault(dxl_id, goal)
    assert first[3] == 2048, emu.goals[:6]
    # the law used the measured angles: they lag the commanded ones (first-order servo), close to them
    track = [r for r in rec.rows if r[1] == "track"]
    lag = [max(abs(a - b) for a, b in zip(q, c)) for _t, _p, q, c in track]
    assert 0.0 < max(lag) < 0.05 and sum(1 for x in lag if x > 0.0) > len(lag) // 2
    present = [emu.angle(i) for i in (1, 2, 3)]
    final_q = rec.rows[-1][2]
    assert all(abs(p - q) < 1.0 / RAD + 1e-9 for p, q in zip(present, final_q))
    with csv_path.open() as fh:
        row = next(r for r in csv.DictReader(fh) if r["phase"] == "track")
    assert {"q1", "q2", "q3", "q1_cmd", "q2_cmd", "q3_cmd"} <= set(row)
    assert float(row["q3_cmd"]) != float(row["q3"])          # commanded and measured, both logged
    # at exit the arm holds where it is (safe_action = hold): goal = present position, torque on
    for servo in emu.servos.values():
        assert servo.get(dx.GOAL, 4) == servo.get(dx.PRESENT, 4) and servo.get(dx.TORQUE, 1) == 1
        assert servo.get(dx.PROFILE_VELOCITY, 4) == 42          # 1 rad/s in 0.229 rev/min units


def only_servo_failsafe(s, words):
    assert not s["completed"] and s["landed"], s
    fs = s["failsafes"][0]
    assert fs["phase"] == "track" and all(w in fs["reason"] for w in words), fs
    return fs


def test_a_stalled_joint_is_a_failsafe_and_the_arm_holds_without_a_jump(emu):
    def stall(e):
        e.servos[2].stalled = True
    rec = Records()
    cfg = config(emu, follow_tolerance_rad=0.01, follow_timeout_s=0.3)
    # the null space pulls q2 from -0.5 towards -0.2: the stalled joint falls behind its command
    cfg = load_config("missions/short.toml", {"servos": {"bus": f"dynamixel:{emu.device},1000000", "joints": JOINTS,
                                                         "follow_tolerance_rad": 0.01, "follow_timeout_s": 0.3,
                                                         "answer_timeout_s": PATIENT},
                                              "gains": {"nullspace": {"posture": [0.0, -0.2, 1.2]}}})
    _runner, s, notes = fly(emu, cfg, stall, after_s=0.2, logs=rec)
    only_servo_failsafe(s, ["joint q2 (id 2) stalled", "commanded"])
    assert any("hold: goal = present position" in n for n in notes), notes
    for servo in emu.servos.values():       # held where it is, never sent back to an old target
        assert servo.get(dx.GOAL, 4) == servo.get(dx.PRESENT, 4)


def test_a_hardware_error_bit_is_a_failsafe_naming_the_joint(emu):
    def overload(e):
        e.servos[3].set(dx.HW_ERROR, 1, 0x20)        # overload error
    _runner, s, _notes = fly(emu, config(emu), overload)
    only_servo_failsafe(s, ["joint q3 (id 3) reports a hardware error (status 0x20)"])


def test_bad_crcs_are_no_answer_and_a_failsafe(emu):
    def corrupt(e):
        e.corrupt = True
    runner, s, _notes = fly(emu, config(emu), corrupt)
    only_servo_failsafe(s, ["no answer from joint q1 (id 1)", "Incorrect status packet"])
    assert runner.bus.report()["bad_crc"] > 0


def test_one_bad_answer_now_and_then_is_not_a_failsafe(emu):
    """A corrupt answer every 20th cycle: the joint answered within follow_timeout_s."""
    count = {"n": 0}
    real = emu._send

    def flaky(dxl_id, error, params=b""):
        count["n"] += 1
        emu.corrupt = count["n"] % 60 == 0
        real(dxl_id, error, params)
    emu._send = flaky
    runner, s, _notes = fly(emu, config(emu))
    assert s["completed"] and s["failsafes"] == [], s
    assert runner.bus.report()["bad_crc"] > 10


def test_an_unplugged_device_is_a_failsafe_and_the_flight_lands(emu):
    runner, s, notes = fly(emu, config(emu), lambda e: e.unplug())
    only_servo_failsafe(s, ["no answer from joint q1 (id 1)"])
    assert runner.bus.report()["read_failures"] > 0
    assert any("servo bus" in n and "not possible" in n for n in notes)     # the safe action said why not


def test_limp_turns_the_torque_off_on_the_failsafe(emu):
    def overload(e):
        e.servos[1].set(dx.HW_ERROR, 1, 0x04)
    _runner, s, notes = fly(emu, config(emu, safe_action="limp"), overload)
    only_servo_failsafe(s, ["joint q1 (id 1) reports a hardware error"])
    assert any("limp: torque off" in n for n in notes)
    assert all(servo.get(dx.TORQUE, 1) == 0 for servo in emu.servos.values())


def test_a_servo_that_does_not_answer_is_refused_before_anything_is_sent(emu, tmp_path, capsys):
    emu.servos[2].silent = True
    mission = tmp_path / "dxl.toml"
    lines = ['base = "missions/short.toml"', "[servos]", f'bus = "dynamixel:{emu.device},1000000"']
    for j in JOINTS:
        lines += ["[[servos.joints]]"] + [f"{k} = {v}" for k, v in j.items()]
    mission.write_text("\n".join(lines) + "\n")
    assert cli.main(["fly", "--sim", "--lockstep", "--mission", str(mission), "--out", str(tmp_path / "o")]) == 2
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    assert len(err) == 1 and "no answer from Dynamixel id 2 (servos.joints[1].id)" in err[0], err
    assert emu.counts[dx.WRITE] == 0 and emu.counts[dx.SYNC_WRITE] == 0      # nothing moved


def test_the_ids_are_required_and_distinct(emu):
    for joints, key in (([{**j, "id": 0} for j in JOINTS], "servos.joints[0].id"),
                        ([JOINTS[0], {**JOINTS[1], "id": 1}, JOINTS[2]], "servos.joints[1].id")):
        cfg = load_config("missions/short.toml", {"servos": {"bus": f"dynamixel:{emu.device}", "joints": joints}})
        with pytest.raises(ConfigError) as err:
            servobus.make_bus(cfg)
        assert err.value.key == key


def dxl_mission(emu, tmp_path):
    mission = tmp_path / "dxl.toml"
    lines = ['base = "missions/short.toml"', "[servos]", f'bus = "dynamixel:{emu.device},1000000"',
             f"answer_timeout_s = {PATIENT}"]
    for j in JOINTS:
        lines += ["[[servos.joints]]"] + [f"{k} = {v}" for k, v in j.items()]
    mission.write_text("\n".join(lines) + "\n")
    return mission


def test_amm_fly_opens_the_bus_reports_it_and_holds_the_arm_at_exit(emu, tmp_path, capsys):
    import json
    mission = dxl_mission(emu, tmp_path)
    code = cli.main(["fly", "--sim", "--lockstep", "--mission", str(mission), "--out", str(tmp_path / "o"),
                     "--plots", "no", "--json"])
    s = json.loads(capsys.readouterr().out)
    assert code == 0 and s["completed"], s
    bus = s["servo_bus"]
    assert bus["bus"].startswith("dynamixel:") and bus["reads"] > 1000 and bus["writes"] > 500 and bus["errors"] == 0
    for servo in emu.servos.values():       # closed with the safe action: held where it is
        assert servo.get(dx.TORQUE, 1) == 1 and servo.get(dx.GOAL, 4) == servo.get(dx.PRESENT, 4)
    with (tmp_path / "o" / "cycles.csv").open() as fh:
        rows = [r for r in csv.DictReader(fh) if r["phase"] == "track"]
    assert rows and all(abs(float(r["q1"]) - float(r["q1_cmd"])) < 0.05 for r in rows)


@pytest.fixture
def wall_emu():
    e = dx.DynamixelEmulator(speedup=2.0)
    yield e
    e.close()


@pytest.mark.timeout(180)
def test_a_real_time_flight_over_udp_with_the_bus(wall_emu, tmp_path, proc):
    """amm fly --sim (the mock in its own process, UDP on 127.0.0.1) at 2x, the bus on the pty:
    the SDK's wall-clock timeouts and the emulator's thread in real time. Nothing about timing is
    asserted (with both cores saturated a cycle may be late and the flight end in an overload
    failsafe): the bus is opened, read and written every cycle, and left holding at exit."""
    emu = wall_emu
    p = proc(["fly", "--sim", "--speedup", "2", "--mission", str(dxl_mission(emu, tmp_path)),
              "--out", str(tmp_path / "o"), "--plots", "no", "--json"])
    rc, out = p.finish(170)
    s = one_json(out)
    assert rc in (0, 1) and s["landed"], "\n".join(p.lines[-30:])
    assert s["servo_bus"]["reads"] > 100 and s["servo_bus"]["errors"] == 0          # read every cycle
    if "takeoff" in s["phases"]:                 # the arm was commanded: written, and held at exit
        assert emu.counts[dx.SYNC_WRITE] > 10
        assert all(servo.get(dx.GOAL, 4) == servo.get(dx.PRESENT, 4) for servo in emu.servos.values())
    if rc == 0:
        assert s["completed"] and not s["failsafes"] and emu.counts[dx.SYNC_WRITE] > 300
