"""A servo bus of the companion's own: the arm's joint targets written straight
to a serial servo controller (``servos.bus``), not through the autopilot.

The flight step still decides what the arm gets (the scheduler's deadband and
rate bound, as :class:`~companion.flight.intents.ServoCommand` intents, one
per joint that is due); with a direct bus the shell
(:class:`companion.runtime.loop.FlightLoop`) hands those intents to a
:class:`BusRouter` instead of the MAVLink link, which writes them to the bus
in one write per cycle. pyserial lives here only.

A driver is one class: a :class:`ServoBus` (``open``, ``write``, ``close``)
registered under its scheme with :func:`driver`. :class:`SerialServoBus`
does the port; a serial protocol only adds ``frame(channel_pwm) -> bytes``.
Drivers here: ``maestro`` (Pololu Mini Maestro 12/18/24) and
``micromaestro`` (Micro Maestro 6), compact protocol, see :class:`Maestro`;
``dynamixel`` (protocol 2.0, with feedback: :mod:`companion.runtime.dynamixel`,
imported only when named). A bus with ``feedback`` takes the joints' angles
(:class:`~companion.flight.intents.JointTargets`) and is read before each
step (:meth:`BusRouter.read`: the servos' present positions for the law).
"""

from __future__ import annotations

import math
from typing import Callable, Protocol

import serial

from companion.flight.intents import ActuatorCommand, ArmSafe, JointFeedback, JointTargets, ServoCommand
from companion.flight.outbox import sent_pwm
from companion.settings.params import ConfigError
from companion.settings.sections import parse_bus

#: A write that the port does not take within this long fails (the loop must not stall on a jammed bus).
WRITE_TIMEOUT_S = 0.02


class ServoBusError(OSError):
    """The bus cannot be opened or written; the text names the device."""


class ServoBus(Protocol):
    scheme: str                  # the name in servos.bus ("maestro")
    channels: range              # the channel numbers the bus has
    device: str

    def open(self) -> None:
        """Open the device; ServoBusError naming it if that fails."""

    def write(self, channel_pwm: dict[int, float]) -> int:
        """One write for all the joints given (channel -> PWM in us); the bytes written."""

    def close(self) -> None:
        """Close the device (idempotent); the servos keep their last targets."""


#: scheme -> driver class
DRIVERS: dict[str, type] = {}
#: scheme -> the module that registers its driver when imported (a dependency only its users load)
LAZY = {"dynamixel": "companion.runtime.dynamixel"}


def driver(cls: type) -> type:
    """Register a driver class under its ``scheme``."""
    DRIVERS[cls.scheme] = cls
    return cls


class SerialServoBus:
    """A bus on a serial port (or any pyserial URL, e.g. ``loop://``); a subclass gives ``frame``."""
    scheme = ""
    channels = range(0)
    default_baud = 115200

    def __init__(self, device: str, baud: int | None = None) -> None:
        self.device, self.baud = device, baud or self.default_baud
        self.port = None

    def frame(self, channel_pwm: dict[int, float]) -> bytes:
        raise NotImplementedError

    def open(self) -> None:
        try:
            self.port = serial.serial_for_url(self.device, baudrate=self.baud, timeout=0,
                                              write_timeout=WRITE_TIMEOUT_S)
        except (serial.SerialException, OSError, ValueError) as err:
            text = str(err)         # pyserial's names the port: "could not open port X: ..."
            raise ServoBusError(text if self.device in text else f"cannot open {self.device}: {text}") from None

    def write(self, channel_pwm: dict[int, float]) -> int:
        data = self.frame(channel_pwm)
        if not data:
            return 0
        if self.port is None:
            raise ServoBusError(f"{self.device}: not open")
        try:
            self.port.write(data)
        except (serial.SerialException, OSError) as err:
            raise ServoBusError(f"{self.device}: write failed: {err}") from None
        return len(data)

    def close(self) -> None:
        port, self.port = self.port, None
        if port is not None:
            port.close()


# --- Pololu Maestro, compact protocol (Maestro Servo Controller User's Guide, "Serial Servo Commands") ---

SET_TARGET = 0x84               # channel, target low 7 bits, target bits 7-13
SET_MULTIPLE_TARGETS = 0x9F     # count, first channel, then low/high per channel (Mini Maestros)
MAX_TARGET = 0x3FFF             # 14 bits of quarter-microseconds


def quarter_us(pwm_us: float) -> int:
    """A Maestro target: the pulse width in quarter-microseconds, inside 1..16383
    (the two 7-bit data bytes; 0 would stop the pulses, so it is never sent)."""
    return min(max(int(round(pwm_us * 4.0)), 1), MAX_TARGET)


def _target_bytes(target: int) -> bytes:
    return bytes((target & 0x7F, (target >> 7) & 0x7F))


def set_target(channel: int, target: int) -> bytes:
    return bytes((SET_TARGET, channel)) + _target_bytes(target)


def set_multiple_targets(first_channel: int, targets: list[int]) -> bytes:
    return bytes((SET_MULTIPLE_TARGETS, len(targets), first_channel)) + b"".join(map(_target_bytes, targets))


@driver
class Maestro(SerialServoBus):
    """Pololu Mini Maestro 12/18/24 (channels 0-23) in its compact protocol.

    Joints on consecutive channels go in one Set Multiple Targets frame; a
    gap between two joints of the write is filled with the gap channels'
    last targets when all were written before (so one frame still carries
    them), else the joints go as separate frames (Set Target for a lone
    joint), all in the one write. The Maestro's serial mode must be USB Dual
    Port or USB Chained (``/dev/ttyACM0``, the baud rate is then ignored) or
    UART at a fixed baud rate (``,BAUD``)."""
    scheme = "maestro"
    channels = range(24)
    multiple = True              # Set Multiple Targets exists

    def __init__(self, device: str, baud: int | None = None) -> None:
        super().__init__(device, baud)
        self.last: dict[int, int] = {}     # channel -> last target written (quarter-us)

    def frame(self, channel_pwm: dict[int, float]) -> bytes:
        targets = {ch: quarter_us(p) for ch, p in channel_pwm.items() if math.isfinite(p)}
        if not targets:
            return b""
        known = {**self.last, **targets}
        runs: list[list[int]] = []
        for ch in sorted(targets):
            if runs and self.multiple and all(k in known for k in range(runs[-1][-1] + 1, ch)):
                runs[-1].extend(range(runs[-1][-1] + 1, ch + 1))
            else:
                runs.append([ch])
        self.last = known
        return b"".join(set_target(run[0], known[run[0]]) if len(run) == 1
                        else set_multiple_targets(run[0], [known[c] for c in run]) for run in runs)


@driver
class MicroMaestro(Maestro):
    """Pololu Micro Maestro 6 (channels 0-5): it has no Set Multiple Targets, so
    one Set Target frame per joint, all in the one write."""
    scheme = "micromaestro"
    channels = range(6)
    multiple = False


# --- the shell's side ---------------------------------------------------------------------------


def make_bus(cfg) -> SerialServoBus | None:
    """The driver ``servos.bus`` names, not yet opened (None: the arm goes through the autopilot).

    ConfigError naming the file and key for an unknown scheme or a joint
    channel the bus does not have."""
    spec = parse_bus(cfg.servos.bus)
    if spec is None:
        return None
    if spec.scheme in LAZY and spec.scheme not in DRIVERS:
        import importlib
        importlib.import_module(LAZY[spec.scheme])
    cls = DRIVERS.get(spec.scheme)
    if cls is None:
        raise ConfigError(cfg.source, "servos.bus", f"no servo bus driver {spec.scheme!r}; "
                                                    f"known: {', '.join(sorted(set(DRIVERS) | set(LAZY)))}")
    for j, cal in enumerate(cfg.servos.joints):
        if cal.channel not in cls.channels:
            raise ConfigError(cfg.source, f"servos.joints[{j}].channel",
                              f"{cal.channel}: the {spec.scheme} bus has channels "
                              f"{cls.channels.start}-{cls.channels.stop - 1}")
    if not hasattr(cls, "from_config"):
        return cls(spec.device, spec.baud)
    ids = [cal.id for cal in cfg.servos.joints]
    for j, dxl_id in enumerate(ids):
        if not 1 <= dxl_id <= 252:
            raise ConfigError(cfg.source, f"servos.joints[{j}].id",
                              f"the {spec.scheme} bus needs each joint's servo id (1-252), got {dxl_id}")
        if dxl_id in ids[:j]:
            raise ConfigError(cfg.source, f"servos.joints[{j}].id", f"the id {dxl_id} is also servos.joints[{ids.index(dxl_id)}].id")
    return cls.from_config(spec, cfg)


class BusRouter:
    """Takes the step's arm intents out of the outbox and writes them to the bus,
    one write per cycle; a failed write is counted and noted once (the flight
    goes on: the arm holds its last targets)."""

    def __init__(self, bus: ServoBus, name: str, note: Callable[[str], None]) -> None:
        self.bus, self.name, self.note = bus, name, note
        self.writes = self.bytes = self.targets = self.errors = 0
        self.last: tuple = ()                 # (clock time, channel -> PWM) of the last write

    @property
    def feedback(self) -> bool:
        return bool(getattr(self.bus, "feedback", False))

    def read(self, now: float) -> list:
        """A bus that reports positions: [this cycle's present positions] ([]: it does not)."""
        if not self.feedback:
            return []
        angles, errors, detail = self.bus.read()
        return [JointFeedback(now, angles, errors, detail)]

    def route(self, outbox, now: float) -> list:
        """The outbox without its arm commands, which went to the bus."""
        rest, frame = [], {}
        for intent in outbox:
            if type(intent) in (ServoCommand, ActuatorCommand):
                frame.update(sent_pwm([intent]))
            elif type(intent) is JointTargets:
                self._write(lambda: self.bus.write_angles(intent.angles), now, intent.angles)
            elif type(intent) is ArmSafe:
                self.note(f"servo bus {self.name}: {self.bus.safe(intent.action)} ({intent.reason})")
            else:
                rest.append(intent)
        if frame:
            self._write(lambda: self.bus.write(frame), now, frame)
        return rest

    def _write(self, write, now: float, frame) -> None:
        try:
            self.bytes += write()
            self.writes += 1
            self.targets += len(frame)
            self.last = (now, frame)
        except OSError as err:
            self.errors += 1
            if self.errors == 1:
                self.note(f"WARNING servo bus {self.name}: {err}")

    def report(self) -> dict:
        out = {"bus": self.name, "writes": self.writes, "targets": self.targets,
               "bytes": self.bytes, "errors": self.errors}
        if self.feedback:
            out.update(reads=self.bus.reads, read_failures=self.bus.read_failures, bad_crc=self.bus.bad_crc)
        return out


def router(cfg, bus: ServoBus | None, note: Callable[[str], None]) -> BusRouter | None:
    """The loop's router: None when the arm goes through the autopilot; ValueError
    when the configuration and the bus given disagree."""
    if cfg.servos.direct != (bus is not None):
        raise ValueError(f"servos.bus = {cfg.servos.bus!r} but "
                         f"{'no servo bus was given' if bus is None else 'a servo bus was given'}")
    return None if bus is None else BusRouter(bus, cfg.servos.bus, note)
