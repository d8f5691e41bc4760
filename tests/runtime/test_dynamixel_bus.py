"""The emulated protocol-2.0 device (tests/support/dxl_emulator.py) and the driver's SDK agree:
the CRC, byte stuffing and the five instructions, over a pty."""

from __future__ import annotations

import math

import dynamixel_sdk as sdk
import pytest

from companion.runtime.dynamixel import DynamixelBus, Port
from companion.runtime.servobus import ServoBusError
from companion.settings.sections import JointCalibration
from tests.support import dxl_emulator as dx

pytestmark = pytest.mark.timeout(30)
#: answers awaited 0.25 s (the SDK's PortHandler with our timeout): the emulator is a thread of this
#: process, which may not run for tens of milliseconds with both cores saturated
PATIENT = 0.25


def test_the_crc_of_the_protocols_ping_example():
    # ping to id 1: FF FF FD 00 01 03 00 01, CRC 0x4E19 sent low byte first (19 4E)
    assert dx.packet(1, bytes((dx.PING,))) == bytes.fromhex("FFFFFD0001030001194E")
    assert dx.crc16(bytes.fromhex("FFFFFD0001030001")) == 0x4E19


def test_stuffing_round_trips_and_a_bad_crc_is_seen():
    body = bytes((dx.WRITE, 0x74, 0x00, 0xFF, 0xFF, 0xFD, 0x00))
    raw = dx.packet(1, body)
    assert b"\xff\xff\xfd\xfd" in raw[7:]                       # stuffed
    (pid, inst, params, ok), = dx.parse(bytearray(raw))[0]
    assert (pid, inst, params, ok) == (1, dx.WRITE, body[1:], True)
    bad = bytearray(raw)
    bad[-1] ^= 1
    assert dx.parse(bad)[0][0][3] is False


@pytest.fixture
def emu():
    e = dx.DynamixelEmulator(tau_s=0.05)
    yield e
    e.close()


@pytest.fixture
def sdk_port(emu):
    port = Port(emu.device, PATIENT)
    assert port.openPort() and port.setBaudRate(1000000)
    yield port, sdk.PacketHandler(2.0)
    port.closePort()


def test_the_sdk_pings_reads_writes_and_syncs_the_emulated_servos(emu, sdk_port):
    port, ph = sdk_port
    assert ph.ping(port, 2) == (dx.MODEL_XM430_W350, sdk.COMM_SUCCESS, 0)
    assert ph.ping(port, 9)[1] == sdk.COMM_RX_TIMEOUT                 # no such servo
    assert ph.read4ByteTxRx(port, 3, dx.PRESENT) == (2048, sdk.COMM_SUCCESS, 0)
    assert ph.write1ByteTxRx(port, 3, dx.TORQUE, 1) == (sdk.COMM_SUCCESS, 0)
    writer = sdk.GroupSyncWrite(port, ph, dx.GOAL, 4)
    for i, goal in ((1, 1000), (2, 0x00FDFFFF), (3, 3000)):           # id 2's goal needs stuffing
        assert writer.addParam(i, list(goal.to_bytes(4, "little")))
    assert writer.txPacket() == sdk.COMM_SUCCESS
    reader = sdk.GroupSyncRead(port, ph, dx.PRESENT, 4)
    for i in (1, 2, 3):
        reader.addParam(i)
    for _ in range(40):
        assert reader.txRxPacket() == sdk.COMM_SUCCESS
    assert emu.servos[2].get(dx.GOAL, 4) == 0x00FDFFFF
    assert reader.getData(1, dx.PRESENT, 4) == 2048                    # torque off: it stays
    assert abs(reader.getData(3, dx.PRESENT, 4) - 3000) <= 1           # first order: there after 40 cycles
    emu.corrupt = True
    assert reader.txRxPacket() == sdk.COMM_RX_CORRUPT


def joints():
    return tuple(JointCalibration(channel=9 + i, id=i + 1) for i in range(3))


def test_the_driver_converts_units_reads_and_refuses_a_missing_servo(emu):
    bus = DynamixelBus(emu.device, 1000000, joints(), answer_timeout_s=PATIENT)
    bus.open()
    try:
        angles, errors, detail = bus.read()
        assert angles == (0.0, 0.0, 0.0) and errors == (0, 0, 0) and detail == ("", "", "")
        assert bus.units(0, 1.0) == 2048 + 652 and bus.angle(0, 2048 + 652) == pytest.approx(1.0, abs=1e-3)
        assert bus.write_angles((0.1, -0.2, 0.3)) > 0 and bus.engaged
        assert [emu.servos[i].get(dx.TORQUE, 1) for i in (1, 2, 3)] == [1, 1, 1]
        for _ in range(30):
            angles, _e, _d = bus.read()
        assert angles == pytest.approx((0.1, -0.2, 0.3), abs=2e-3)
    finally:
        bus.close()
    emu.servos[3].silent = True
    with pytest.raises(ServoBusError, match=r"no answer from Dynamixel id 3 \(servos.joints\[2\].id\)"):
        DynamixelBus(emu.device, 1000000, joints()).open()
    with pytest.raises(ServoBusError, match="baud rate 1234"):
        DynamixelBus(emu.device, 1234, joints()).open()
    assert not math.isnan(emu.angle(1))


def test_a_late_status_of_another_instruction_is_a_bad_answer_not_a_crash(emu):
    """A status with no data where a position was awaited (a write's answer that came late): the
    SDK takes it as the servo's answer; the driver refuses it for that cycle."""
    bus = DynamixelBus(emu.device, 1000000, joints(), answer_timeout_s=PATIENT)
    bus.open()
    try:
        emu.stray = True
        angles, _errors, detail = bus.read()
        assert math.isnan(angles[0]) and "Incorrect status packet" in detail[0]
        assert bus.read()[0] == (0.0, 0.0, 0.0) and not bus.gone      # the next cycle reads again
    finally:
        bus.close()
