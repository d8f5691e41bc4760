"""A Dynamixel arm (protocol 2.0) on the companion's own bus: ``servos.bus = "dynamixel:DEVICE[,BAUD]"``.

Built on ROBOTIS' ``dynamixel_sdk`` (PyPI ``dynamixel-sdk``): its PortHandler,
its protocol 2.0 PacketHandler, and per cycle one GroupSyncWrite of the goal
positions and one sync read of the present positions (the GroupSyncRead's
instruction, its answers taken with the packet handler's ``readRx`` so each
servo's status byte is kept: GroupSyncRead's own receive drops it, and its
alert bit is how a servo says it has a hardware error). Each joint has an
``id``, ``units_per_rad`` and ``zero_units`` (``[[servos.joints]]``); an angle
is ``zero_units + direction * units_per_rad * q``.

Lifecycle. ``open`` opens the port at the baud rate and pings every id (a
servo that does not answer: ServoBusError naming it, before anything is
sent); it changes nothing on the servos. The first ``write_angles`` engages
the arm: the goal is set to where each servo *is*, the profile velocity to
``limits.joint_rate_max`` (so no later goal can be reached faster), then
torque on; from then on the goals are the law's targets. ``safe`` is the
defined state on a failsafe and at ``close``: ``hold`` (goal = the present
position, torque stays on) or ``limp`` (torque off); the next write engages
again. Nothing here raises on a bad answer or a vanished device: ``read``
says which joint did not answer and why, for the flight step's
:class:`~companion.flight.servo.FollowWatch` to decide.

Control table (X series): torque enable 64 (1 byte), hardware error status
70 (1), profile velocity 112 (4, 0.229 rev/min a unit), goal position 116 (4),
present position 132 (4, signed).
"""

from __future__ import annotations

import math
import termios

import dynamixel_sdk as sdk
import serial

from companion.runtime.servobus import ServoBusError, driver

PROTOCOL = 2.0
DEFAULT_BAUD = 1000000
ADDR_TORQUE_ENABLE, ADDR_HARDWARE_ERROR = 64, 70
ADDR_PROFILE_VELOCITY, ADDR_GOAL_POSITION, ADDR_PRESENT_POSITION = 112, 116, 132
RAD_S_PER_VELOCITY_UNIT = 0.229 * 2.0 * math.pi / 60.0
ALERT = 0x80                    # the status packet's error byte: a hardware error is set
#: what a vanished device raises from the SDK's port calls (termios.error is no OSError)
FAILURES = (OSError, serial.SerialException, termios.error)
#: what a malformed answer can raise inside the SDK: a bad answer this cycle, the device is still there
GARBLED = (ValueError, TypeError, IndexError)


class Port(sdk.PortHandler):
    """The SDK's port with the answer timeout of ``servos.answer_timeout_s`` (the SDK's own is
    twice its 16 ms USB latency allowance plus 2 ms, after the packet's transmission time)."""

    def __init__(self, device: str, answer_timeout_s: float) -> None:
        super().__init__(device)
        self.answer_timeout_ms = answer_timeout_s * 1e3

    def setPacketTimeout(self, packet_length):      # noqa: N802 (the SDK's name)
        self.packet_start_time = self.getCurrentTime()
        self.packet_timeout = self.tx_time_per_byte * packet_length + self.answer_timeout_ms


def signed32(value: int) -> int:
    return value - (1 << 32) if value & 0x80000000 else value


def le32(value: int) -> list[int]:
    v = int(value) & 0xFFFFFFFF
    return [v & 0xFF, (v >> 8) & 0xFF, (v >> 16) & 0xFF, (v >> 24) & 0xFF]


@driver
class DynamixelBus:
    """The arm's servos on one Dynamixel bus (see the module's text)."""
    scheme = "dynamixel"
    channels = range(256)       # the channel is not used; the joints' ``id`` is
    feedback = True

    def __init__(self, device: str, baud: int | None, joints, joint_rate_max=(1.0, 1.0, 1.0),
                 safe_action: str = "hold", answer_timeout_s: float = 0.034) -> None:
        self.device, self.baud = device, baud or DEFAULT_BAUD
        self.answer_timeout_s = answer_timeout_s
        self.joints, self.safe_action = tuple(joints), safe_action
        self.ids = [cal.id for cal in self.joints]
        self.profile_units = [max(1, math.ceil(r / RAD_S_PER_VELOCITY_UNIT)) for r in joint_rate_max]
        self.port = self.ph = self.writer = self.reader = None
        self.engaged = False
        self.gone = ""                       # the device vanished: why (nothing more is tried)
        self.reads = self.read_failures = self.bad_crc = 0

    @classmethod
    def from_config(cls, spec, cfg) -> "DynamixelBus":
        s = cfg.servos
        return cls(spec.device, spec.baud, s.joints, cfg.limits.joint_rate_max, s.safe_action, s.answer_timeout_s)

    # --- units -------------------------------------------------------------------------

    def units(self, j: int, angle: float) -> int:
        cal = self.joints[j]
        return int(round(cal.zero_units + cal.direction * cal.units_per_rad * angle))

    def angle(self, j: int, units: int) -> float:
        cal = self.joints[j]
        return (units - cal.zero_units) / (cal.direction * cal.units_per_rad)

    # --- the bus ---------------------------------------------------------------------------

    def open(self) -> None:
        try:
            self.port = Port(self.device, self.answer_timeout_s)
            if not self.port.openPort():
                raise ServoBusError(f"cannot open {self.device}")
            if not self.port.setBaudRate(self.baud):
                raise ServoBusError(f"{self.device}: baud rate {self.baud} not supported by the Dynamixel SDK")
        except FAILURES + GARBLED as err:
            raise ServoBusError(f"cannot open {self.device}: {err}") from None
        self.ph = sdk.PacketHandler(PROTOCOL)
        for j, dxl_id in enumerate(self.ids):
            try:
                _model, result, _error = self.ph.ping(self.port, dxl_id)
            except FAILURES + GARBLED as err:
                result, text = None, str(err)
            else:
                text = self.ph.getTxRxResult(result)
            if result != sdk.COMM_SUCCESS:
                self.close_port()
                raise ServoBusError(f"{self.device}: no answer from Dynamixel id {dxl_id} "
                                    f"(servos.joints[{j}].id) to a ping: {text}")
        self.writer = sdk.GroupSyncWrite(self.port, self.ph, ADDR_GOAL_POSITION, 4)
        self.reader = sdk.GroupSyncRead(self.port, self.ph, ADDR_PRESENT_POSITION, 4)
        for dxl_id in self.ids:
            self.writer.addParam(dxl_id, le32(0))
            self.reader.addParam(dxl_id)

    def _sdk(self, call, *args):
        """One SDK call: ServoBusError when the device is gone (it stays gone) or the answer garbled."""
        try:
            return call(*args)
        except FAILURES as err:
            self.gone = f"{self.device}: {type(err).__name__}: {err}"
            raise ServoBusError(self.gone) from None
        except GARBLED as err:
            raise ServoBusError(f"{self.device}: garbled answer: {type(err).__name__}: {err}") from None
        finally:
            if self.port is not None:
                self.port.is_using = False   # the SDK's transaction flag, left set by an exception

    def read(self) -> tuple[tuple, tuple, tuple]:
        """One sync read of the present positions: (angles, hardware errors, why not) per joint;
        an angle is NaN where no valid answer came (nothing, a bad CRC, the device gone)."""
        n = len(self.ids)
        self.reads += 1
        if self.gone or self.reader is None:
            self.read_failures += 1
            return (math.nan,) * n, (0,) * n, (self.gone or "not open",) * n
        try:
            angles, errors, detail = self._sdk(self._read)
            errors = [self._hardware_error(i) or ALERT if e else 0 for i, e in zip(self.ids, errors)]
        except ServoBusError as err:
            angles, errors, detail = (math.nan,) * n, (0,) * n, (str(err),) * n
        self.read_failures += not all(math.isfinite(a) for a in angles)
        return tuple(angles), tuple(errors), tuple(detail)

    def _read(self) -> tuple[list, list, list]:
        n = len(self.ids)
        angles, errors, detail = [math.nan] * n, [0] * n, [""] * n
        result = self.reader.txPacket()
        if result != sdk.COMM_SUCCESS:
            return angles, errors, [self.ph.getTxRxResult(result)] * n
        for j, dxl_id in enumerate(self.ids):
            data, result, error = self.ph.readRx(self.port, dxl_id, 4)
            if result == sdk.COMM_SUCCESS and len(data) != 4:
                result = sdk.COMM_RX_CORRUPT           # a late status of another instruction, not ours
            if result != sdk.COMM_SUCCESS:
                self.bad_crc += result == sdk.COMM_RX_CORRUPT
                detail[j:] = [self.ph.getTxRxResult(result)] + ["after a failed answer"] * (n - j - 1)
                break
            angles[j] = self.angle(j, signed32(data[0] | data[1] << 8 | data[2] << 16 | data[3] << 24))
            errors[j] = error & 0xFF if error & ALERT else 0
        return angles, errors, detail

    def _hardware_error(self, dxl_id: int) -> int:
        try:
            value, result, _e = self._sdk(self.ph.read1ByteTxRx, self.port, dxl_id, ADDR_HARDWARE_ERROR)
        except ServoBusError:
            return 0
        return value if result == sdk.COMM_SUCCESS else 0

    def write_angles(self, angles) -> int:
        """One sync write of every joint's goal (engaging the arm first if it is not)."""
        if self.gone or self.writer is None:
            raise ServoBusError(self.gone or f"{self.device}: not open")
        if not self.engaged:
            self._engage()
        for j, dxl_id in enumerate(self.ids):
            self.writer.changeParam(dxl_id, le32(self.units(j, angles[j])))
        result = self._sdk(self.writer.txPacket)
        if result != sdk.COMM_SUCCESS:
            raise ServoBusError(f"{self.device}: sync write failed: {self.ph.getTxRxResult(result)}")
        return 14 + 5 * len(self.ids)           # header 10 + address/length 4 + id and 4 bytes per servo

    def _engage(self) -> None:
        """Goal = where each servo is, its profile velocity, then torque on: no jump."""
        angles, _errors, detail = self.read()
        if not all(math.isfinite(a) for a in angles):
            raise ServoBusError(f"{self.device}: cannot engage the arm: no present position "
                                f"({'; '.join(d for d in detail if d)})")
        for j, dxl_id in enumerate(self.ids):
            for addr, size, value in ((ADDR_PROFILE_VELOCITY, 4, self.profile_units[j]),
                                      (ADDR_GOAL_POSITION, 4, self.units(j, angles[j])),
                                      (ADDR_TORQUE_ENABLE, 1, 1)):
                self._write(dxl_id, addr, size, value)
        self.engaged = True

    def _write(self, dxl_id: int, addr: int, size: int, value: int) -> None:
        if size == 1:
            result, _e = self._sdk(self.ph.write1ByteTxRx, self.port, dxl_id, addr, value)
        else:
            result, _e = self._sdk(self.ph.write4ByteTxRx, self.port, dxl_id, addr, int(value) & 0xFFFFFFFF)
        if result != sdk.COMM_SUCCESS:
            raise ServoBusError(f"{self.device}: write of address {addr} to id {dxl_id} failed: "
                                f"{self.ph.getTxRxResult(result)}")

    def safe(self, action: str | None = None) -> str:
        """The arm's safe state: ``hold`` (goal = present position) or ``limp`` (torque off).
        Best effort on a failing bus; returns what was done."""
        action = action or self.safe_action
        self.engaged = False
        if self.gone or self.port is None:
            return f"{action}: not possible ({self.gone or 'not open'})"
        try:
            if action == "limp":
                for dxl_id in self.ids:
                    self._write(dxl_id, ADDR_TORQUE_ENABLE, 1, 0)
                return "limp: torque off"
            angles, _e, _d = self.read()
            held = []
            for j, dxl_id in enumerate(self.ids):
                if math.isfinite(angles[j]):
                    self._write(dxl_id, ADDR_GOAL_POSITION, 4, self.units(j, angles[j]))
                    held.append(dxl_id)
            return f"hold: goal = present position on ids {held}"
        except ServoBusError as err:
            return f"{action}: failed: {err}"

    def close_port(self) -> None:
        port, self.port = self.port, None
        if port is not None and getattr(port, "ser", None) is not None:
            try:
                port.closePort()
            except FAILURES + GARBLED:
                pass

    def close(self) -> None:
        """At exit: the safe state, then the port closed (idempotent)."""
        if self.port is not None and self.writer is not None:
            self.safe()
        self.close_port()
        self.writer = self.reader = None
