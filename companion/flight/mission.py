"""Mission phases as a table, and the autopilot profiles (pure).

Theory of operation: a mission is a finite-state machine whose transitions
are the dictionary ``(phase, event) -> phase``; there are no nested ifs
about phases anywhere else. The flight step turns what it observes (a heartbeat,
an ack, an altitude reached, a timeout, a failsafe condition) into an
:class:`Event`, looks the pair up with :func:`next_phase`, and runs the
behaviour of the phase it lands in. A pair that is not in the table leaves
the phase unchanged.

Two tables share the phases:

* :data:`MISSION` - ``amm fly``: connect, wait_healthy, set_mode, arm,
  takeoff, goto_start, track, hold, land, done; any failsafe while the
  vehicle may be flying goes to ``failsafe`` (stop motion, then the
  configured action), before that straight to ``done``.
* :data:`SERVICE` - ``amm serve``: connect, wait_healthy, idle (waiting for
  the pilot to hand over control by switching to GUIDED/OFFBOARD), track,
  hold; control taken back (``MODE_LOST``) returns to ``idle`` at once. An
  autopilot lost, rebooted or whose telemetry stopped while idle sends the
  service back to ``connect``: the setup is redone; giving up there ends it.

Events carry a :class:`Reason`: a :class:`FailsafeKind` the decisions use,
and free text for people (the log, the flight report). What differs
between ArduPilot and PX4 is in :mod:`companion.flight.profile`.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass


class Phase(enum.Enum):
    CONNECT = "connect"
    WAIT_HEALTHY = "wait_healthy"
    SET_MODE = "set_mode"
    ARM = "arm"
    TAKEOFF = "takeoff"
    GOTO_START = "goto_start"
    TRACK = "track"
    HOLD = "hold"
    LAND = "land"
    DONE = "done"
    FAILSAFE = "failsafe"
    IDLE = "idle"


class Event(enum.Enum):
    HEARTBEAT = "heartbeat"        # first autopilot heartbeat
    HEALTHY = "healthy"            # position valid, streams arriving, pre-arm clear
    MODE_OK = "mode_ok"            # heartbeat shows GUIDED / OFFBOARD
    ARMED = "armed"
    AIRBORNE = "airborne"          # take-off altitude reached
    AT_START = "at_start"          # end effector at the trajectory start
    TRACK_DONE = "track_done"
    HOLD_DONE = "hold_done"
    LANDED = "landed"
    GIVE_UP = "give_up"            # a bounded wait ran out before flying (arming refused, ...)
    FAILSAFE = "failsafe"          # link/telemetry loss, non-finite, fence, mode lost, SIGINT
    MODE_GAINED = "mode_gained"    # service: pilot switched to GUIDED/OFFBOARD
    MODE_LOST = "mode_lost"        # service: pilot switched away
    STOP = "stop"                  # service: SIGTERM
    RESET = "reset"                # service: the autopilot's telemetry stopped: redo the setup


P, E = Phase, Event


class Table(dict):
    """A mission table: ``(phase, event) -> phase``, and whether it is the
    service's (``amm serve``: wait for the pilot, fly, give control back)."""

    def __init__(self, transitions: dict, *, service: bool) -> None:
        super().__init__(transitions)
        self.service = service

#: Phases in which the vehicle may be in the air under our commands.
FLYING = (P.TAKEOFF, P.GOTO_START, P.TRACK, P.HOLD, P.LAND)
#: Phases in which we send velocity setpoints (and so watch the mode).
COMMANDING = (P.GOTO_START, P.TRACK, P.HOLD)

MISSION = Table({
    (P.CONNECT, E.HEARTBEAT): P.WAIT_HEALTHY,
    (P.WAIT_HEALTHY, E.HEALTHY): P.SET_MODE,
    (P.SET_MODE, E.MODE_OK): P.ARM,
    (P.ARM, E.ARMED): P.TAKEOFF,
    (P.TAKEOFF, E.AIRBORNE): P.GOTO_START,
    (P.GOTO_START, E.AT_START): P.TRACK,
    (P.TRACK, E.TRACK_DONE): P.HOLD,
    (P.HOLD, E.HOLD_DONE): P.LAND,
    (P.LAND, E.LANDED): P.DONE,
    (P.FAILSAFE, E.LANDED): P.DONE,
    (P.FAILSAFE, E.GIVE_UP): P.DONE,
    **{(p, E.GIVE_UP): P.DONE for p in (P.CONNECT, P.WAIT_HEALTHY, P.SET_MODE, P.ARM)},
    **{(p, E.FAILSAFE): P.DONE for p in (P.CONNECT, P.WAIT_HEALTHY, P.SET_MODE)},
    # Arming may already have happened when the failsafe hits: go through
    # the failsafe phase, which disarms or lands as needed.
    (P.ARM, E.FAILSAFE): P.FAILSAFE,
    **{(p, E.FAILSAFE): P.FAILSAFE for p in FLYING},
    **{(p, E.GIVE_UP): P.FAILSAFE for p in FLYING},
    # SIGTERM: one zero-velocity setpoint (the autopilot holds), then exit.
    **{(p, E.STOP): P.DONE for p in Phase},
}, service=False)

SERVICE = Table({
    (P.CONNECT, E.HEARTBEAT): P.WAIT_HEALTHY,
    (P.WAIT_HEALTHY, E.HEALTHY): P.IDLE,
    # Ready (idle) until the autopilot is lost, reboots or its telemetry stops: then the
    # setup (streams, parameters) is redone from connect, as at start; a service that
    # cannot get ready again gives up (exit 1: systemd restarts it).
    (P.IDLE, E.FAILSAFE): P.CONNECT,
    (P.IDLE, E.RESET): P.CONNECT,
    (P.WAIT_HEALTHY, E.FAILSAFE): P.CONNECT,
    (P.WAIT_HEALTHY, E.GIVE_UP): P.DONE,
    (P.CONNECT, E.GIVE_UP): P.DONE,
    (P.IDLE, E.MODE_GAINED): P.TRACK,
    (P.TRACK, E.TRACK_DONE): P.HOLD,
    (P.TRACK, E.MODE_LOST): P.IDLE,
    (P.HOLD, E.MODE_LOST): P.IDLE,
    # A failsafe in the service stops motion and waits for the pilot: the
    # pilot must switch away and back to hand control over again.
    (P.TRACK, E.FAILSAFE): P.FAILSAFE,
    (P.HOLD, E.FAILSAFE): P.FAILSAFE,
    (P.FAILSAFE, E.MODE_LOST): P.IDLE,
    **{(p, E.STOP): P.DONE for p in Phase},
}, service=True)


def next_phase(table: Table, phase: Phase, event: Event) -> Phase:
    """The phase after ``event`` in ``phase``; unchanged if the pair is not in the table."""
    return table.get((phase, event), phase)


class FailsafeKind(enum.Enum):
    """Why a phase ends early (the decisions switch on this, never on the text)."""
    NONE = "none"
    SIGNAL = "signal"                  # SIGINT / SIGTERM
    HEARTBEAT_LOST = "heartbeat_lost"  # nothing heard from the autopilot
    REBOOTED = "rebooted"              # the autopilot restarted
    TELEMETRY = "telemetry"            # no usable position / attitude for too long
    OVERLOAD = "overload"              # ... while the machine could not keep up (our lateness)
    GEOFENCE = "geofence"
    MODE_CHANGED = "mode_changed"      # the pilot or a GCS chose another mode
    DISARMED = "disarmed"
    GAVE_UP = "gave_up"                # a bounded wait ran out
    SERVO = "servo"                    # a joint stopped following: stall, error bit, no answer


@dataclass(frozen=True)
class Reason:
    kind: FailsafeKind
    text: str = ""                     # for people

    @property
    def autopilot_gone(self) -> bool:
        """Lost or rebooted: reported even while already stopping."""
        return self.kind in (FailsafeKind.HEARTBEAT_LOST, FailsafeKind.REBOOTED)


NO_REASON = Reason(FailsafeKind.NONE)
