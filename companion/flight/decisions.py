"""What a phase behaviour decides, and what it may read (pure data).

:class:`Output` is a behaviour's decision for a cycle; :class:`Want` and
:class:`Forget` are its commands for the command tracker;
:class:`TrackSample` is one tracking cycle for the tally; :class:`Ctx` is
the read-only view of the flight a behaviour gets
(:mod:`companion.flight.phases`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from companion.flight import servo
from companion.flight.intents import NAN3
from companion.flight.mission import Event
from companion.flight.records import CommandKind, Setpoint

MODE = CommandKind.SET_MODE


@dataclass(frozen=True)
class Want:
    """A command to send until acknowledged; ``until_effective``: also ask
    again when refused or accepted without effect. ``claims``: modes the
    command switches to (never taken for the pilot's)."""
    kind: CommandKind
    params: tuple
    until_effective: bool = False
    claims: tuple = ()


@dataclass(frozen=True)
class Forget:
    """Drop the tracked command of this kind (the next :class:`Want` starts over)."""
    kind: CommandKind


@dataclass(frozen=True)
class TrackSample:
    t_s: float                       # time since tracking started
    h_d: tuple
    h: tuple
    q: tuple
    e: tuple
    error_m: float
    scored: bool                     # after mission.settle_s


@dataclass(frozen=True)
class Output:
    """A behaviour's decision for this cycle."""
    setpoint: Setpoint | None
    event: Event | None = None
    h_d: tuple = NAN3
    h: tuple = NAN3
    e: tuple = NAN3
    v: tuple = (math.nan,) * 7
    saturated: bool = False
    commands: tuple = ()             # Want / Forget, in order
    sends: tuple = ()                # intents sent as they are (streams, parameters)
    notes: tuple = ()
    q_arm: tuple | None = None       # the arm's new joint target (servo.integrate; sent when due)
    sample: TrackSample | None = None
    tracked_to_end: bool = False


@dataclass(slots=True)
class Ctx:
    """What a behaviour may read in this cycle (made every cycle: a plain
    slotted dataclass, cheap to build; behaviours do not assign to it)."""
    cfg: object
    vehicle: object                  # companion.flight.vehicle.VehicleView
    profile: object                  # companion.flight.profile.AutopilotProfile or None
    commands: object                 # companion.flight.commands.CommandTracker (read only)
    core: object                     # companion.flight.step.Core
    trajectory: object
    q_arm: tuple                     # the arm's state: sent / reported (servo.ArmState)
    service: bool
    hb_lost: bool
    phase_t0: float
    period_s: float                  # the last cycle's period (NaN at first)
    setup: object                    # companion.flight.preflight.Setup
    link_error: str
    q_target: tuple = ()             # the joint target the law's rates are integrated into
    link_url: str = ""               # where the link goes (for the words of a wait), "" if unknown

    def in_phase(self, now: float) -> float:
        return now - self.phase_t0

    def timed_out(self, now: float, limit: float) -> bool:
        return self.in_phase(now) > limit

    def q_of(self, s, q_arm: tuple | None = None) -> tuple:
        return (*s.pos_enu, s.yaw_enu, *(self.q_arm if q_arm is None else q_arm))

    def posture(self) -> tuple:
        return servo.clamp_posture(self.cfg.mission.arm_posture_rad, self.cfg.servos.joints)

    def control_dt(self) -> float:
        period = 1.0 / self.cfg.rate.control_hz
        p = self.period_s
        return period if not math.isfinite(p) else min(max(p, 0.5 * period), 2.0 * period)

    def landed(self, now: float) -> bool:
        v = self.vehicle
        if v.heartbeat is None or v.heartbeat_age(now) > self.cfg.failsafe.heartbeat_fresh_s:
            return False
        return not v.armed()

    def track_duration(self) -> float:
        return self.cfg.mission.duration_s or self.trajectory.duration_s

    def mode_request(self, custom_mode: int) -> Want:
        """The mode command to ``custom_mode`` (acknowledged, retried), remembered as ours."""
        return Want(MODE, self.profile.set_mode_params(custom_mode), True, (custom_mode,))
