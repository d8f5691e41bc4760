"""The autopilot's own state, the status line, and the box of events it announces.

:class:`FlightState` is plain data shared by the logic modules (modes,
phases, setpoints, commands, telemetry): what mode it is in, whether it is
armed, where a take-off or an RTL stands, the external target it follows,
home. :class:`Outbox` collects the messages that are not answers to a
request (STATUSTEXT, announced parameter changes), sent on every link.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sitl_mock.autopilot.setpoints import GuidedTarget

if TYPE_CHECKING:
    from sitl_mock.autopilot.profiles import Profile
    from sitl_mock.config import MockConfig
    from sitl_mock.dynamics import Vehicle

__all__ = ["FlightState", "Status", "Outbox", "TAKEOFF_PHASES", "RTL_PHASES"]

M = mavlink
Vec3 = tuple[float, float, float]
TAKEOFF_PHASES = ("takeoff_spool", "takeoff")
RTL_PHASES = ("rtl_climb", "rtl_return", "land")


@dataclass
class FlightState:
    """One boot's state. ``phase``: "" (on the ground or nothing special), "takeoff_spool",
    "takeoff", "flying", "rtl_climb", "rtl_return", "land"."""
    boot_s: float
    mode: str
    armed: bool = False
    armed_s: float = 0.0
    origin: bool = False                 # the estimator has an origin (position telemetry flows)
    prearm_ok: bool = False
    guided: GuidedTarget | None = None   # the external target being followed (GUIDED / OFFBOARD)
    last_sp_s: float = -math.inf         # when the last accepted setpoint arrived
    sp_times: list[float] = field(default_factory=list)    # arrival times of recent setpoints
    phase: str = ""
    phase_s: float = 0.0
    takeoff_alt: float = 0.0             # m above home
    takeoff_pos: Vec3 = (0.0, 0.0, 0.0)
    loiter_pos: Vec3 | None = None       # PX4: AUTO.LOITER after a take-off holds the take-off's target
    rtl_alt: float = 0.0
    landed_s: float | None = None        # when the vehicle was first seen landed while armed
    home_ned: Vec3 = (0.0, 0.0, 0.0)
    pending_reboot: bool = False
    mode_before_land: str | None = None  # PX4 reports it again, disarmed, after landing

    def time_boot_ms(self, t: float) -> int:
        """Milliseconds since this boot at simulated time ``t`` (wraps as uint32)."""
        return int((t - self.boot_s) * 1000.0) & 0xFFFFFFFF

    def time_boot_us(self, t: float) -> int:
        return int((t - self.boot_s) * 1e6)

    def note_setpoint(self, t: float) -> None:
        """A setpoint arrived at ``t`` (for PX4's OFFBOARD stream check)."""
        self.sp_times.append(t)
        if len(self.sp_times) > 200:
            del self.sp_times[:100]


@dataclass(frozen=True)
class Status:
    """One line of the autopilot's state (CLI status, tests)."""
    t_s: float
    mode: str
    armed: bool
    landed: bool
    pos_ned: Vec3
    vel_ned: Vec3
    yaw_ned: float


class Outbox:
    """Messages to every link, in the order they were made."""

    def __init__(self) -> None:
        self.items: list = []

    def text(self, severity: int, text: str) -> None:
        """A STATUSTEXT (cut to the field's 50 characters)."""
        self.items.append(M.MAVLink_statustext_message(severity, text[:50].encode(), 0, 0))

    def put(self, msg) -> None:
        self.items.append(msg)

    def take(self) -> list:
        """Everything queued so far, emptied."""
        out, self.items = self.items, []
        return out

    def __bool__(self) -> bool:
        return bool(self.items)


@dataclass
class Context:
    """What the logic modules share: the live config (replaced by PARAM_SET), the profile,
    the vehicle, the outbox and this boot's state (replaced at each boot)."""
    cfg: "MockConfig"
    profile: "Profile"
    vehicle: "Vehicle"
    outbox: Outbox
    state: FlightState
