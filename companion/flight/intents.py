"""What goes into and out of one flight step (pure data).

Inbox (:data:`Inbound`): decoded records with their source
(:class:`Received`), changes of the link seen by the shell
(:class:`LinkEvent`), and a stop asked for by a signal (:class:`StopRequest`).

Outbox (:data:`Outbound`): typed intents the runtime shell encodes and
sends, in order: where our messages come from and go to (:class:`Address`),
a velocity setpoint, a command that expects an acknowledgement, arm outputs
(servo or actuator), stream and parameter requests, our heartbeat.

:class:`CycleLog` is the per-cycle record (one row of ``cycles.csv``) the
step emits for whatever sinks the shell has.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass
from typing import Union

from companion.flight.records import CommandKind, Setpoint, Stream

NAN3 = (math.nan, math.nan, math.nan)


# --- inbox ------------------------------------------------------------------

@dataclass(slots=True)
class Received:
    record: object                   # a companion.flight.records telemetry record
    src: tuple[int, int]             # (sysid, compid) it came from


class LinkChange(enum.Enum):
    ERROR = "error"                  # the link's last error changed (detail: the error)
    DROPPED = "dropped"
    REOPENED = "reopened"


@dataclass(frozen=True)
class LinkEvent:
    change: LinkChange
    detail: str = ""


@dataclass(frozen=True)
class StopRequest:
    signal: str                      # "SIGINT" or "SIGTERM"


@dataclass(frozen=True)
class Overload:
    """The shell's word that the machine cannot keep up (missed deadlines), or no longer."""
    active: bool
    text: str = ""


@dataclass(frozen=True)
class JointFeedback:
    """What a bus that reports positions read this cycle (the shell's read, before the step).

    ``angles`` per joint in rad (NaN: no valid answer from it this cycle), ``errors`` the
    servos' hardware error status (0: none), ``detail`` per joint why it did not answer."""
    t_s: float
    angles: tuple
    errors: tuple = (0, 0, 0)
    detail: tuple = ("", "", "")


Inbound = Union[Received, LinkEvent, StopRequest, Overload, JointFeedback]


# --- outbox -----------------------------------------------------------------

@dataclass(frozen=True)
class Address:
    """Our system id from now on; with ``target``, the autopilot to address."""
    source_system: int
    target: tuple[int, int] | None = None


@dataclass(frozen=True)
class SendSetpoint:
    setpoint: Setpoint
    yaw_enu: float                   # rotates FLU to the local frame (NaN: unknown)
    time_boot_ms: int


@dataclass(frozen=True)
class Command:
    """A command with up to seven parameters (acknowledged, retried by the tracker)."""
    kind: CommandKind
    params: tuple = ()


@dataclass(frozen=True)
class ServoCommand:
    """One servo output to a pulse width (ArduPilot's DO_SET_SERVO, or a direct servos.bus's channel)."""
    channel: int
    pwm_us: int


@dataclass(frozen=True)
class ActuatorCommand:
    """Actuator set 0's six values in -1..1, NaN = leave as is (PX4's DO_SET_ACTUATOR)."""
    values: tuple[float, ...]


@dataclass(frozen=True)
class JointTargets:
    """All joints' targets in rad, every cycle, for a bus that takes angles (Dynamixel)."""
    angles: tuple


@dataclass(frozen=True)
class ArmSafe:
    """The arm's defined safe state (``servos.safe_action``: hold or limp), on a failsafe."""
    action: str
    reason: str = ""


@dataclass(frozen=True)
class StreamRequest:
    stream: Stream
    rate_hz: float


@dataclass(frozen=True)
class ParamRead:
    name: str


@dataclass(frozen=True)
class ParamWrite:
    name: str
    value: float
    integer: bool = False       # an INT32 parameter (PX4 sends its bytes in the float field)


@dataclass(frozen=True)
class OurHeartbeat:
    """The companion's own heartbeat (an onboard controller)."""


Outbound = Union[Address, SendSetpoint, Command, ServoCommand, ActuatorCommand, JointTargets, ArmSafe,
                 StreamRequest, ParamRead, ParamWrite, OurHeartbeat]


# --- the cycle's record -----------------------------------------------------

@dataclass(slots=True)
class CycleLog:
    """One control cycle, as ``cycles.csv`` has it (times from the start of the run).

    Made every cycle (slotted, not frozen: cheap); sinks read it and must not change it."""
    t_s: float
    phase: str
    h_d: tuple = NAN3
    h: tuple = NAN3
    e: tuple = NAN3
    v: tuple = (math.nan,) * 7
    q_arm: tuple = NAN3
    saturated: bool = False
    period_s: float = math.nan
    reason: str = ""
    q_cmd: tuple = NAN3          # the joints' targets (q_arm: the arm's state, measured on a feedback bus)
