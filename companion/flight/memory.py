"""Each mission phase's own state (pure data): made when the phase is entered.

The behaviours in :mod:`companion.flight.phases` change only their phase's
memory; the flight step makes a new one at every transition
(:func:`new_memory`) and fills in why a stopping phase was entered.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

from companion.flight.mission import NO_REASON, Phase, Reason


@dataclass
class NoMemory:
    pass


@dataclass
class ArmMemory:
    attempts: int = 1
    noted: int | None = None         # the attempt whose refusal was logged


@dataclass
class TakeoffMemory:
    restream_t: float | None = None  # altitude reached: pre-stream for the control mode since
    params: tuple | None = None      # the take-off command, fixed when first sent (sent once)
    climbing_seen: bool = False      # the autopilot's take-off mode was seen (PX4 AUTO.TAKEOFF)
    refusal_noted: bool = False


@dataclass
class GotoMemory:
    """The go-to-start window: (t, error vector, velocity vector) samples."""
    samples: deque = field(default_factory=deque)

    def add(self, t: float, err: tuple, vel: tuple, window_s: float) -> tuple[float, float]:
        """Take a sample, drop those older than ``window_s``; returns the
        distance of the mean error and the speed of the mean velocity."""
        win = self.samples
        win.append((t, err, vel))
        while win and win[0][0] < t - window_s:
            win.popleft()
        n = len(win)
        mean_e = [sum(s[1][i] for s in win) / n for i in range(3)]
        mean_v = [sum(s[2][i] for s in win) / n for i in range(3)]
        return math.sqrt(sum(x * x for x in mean_e)), math.sqrt(sum(x * x for x in mean_v))


@dataclass
class TrackMemory:
    t0: float = 0.0


@dataclass
class IdleMemory:
    seen_other_mode: bool = False
    no_state_since: float | None = None   # the service: since when the autopilot's telemetry is missing


@dataclass
class ConnectMemory:
    """What waiting for the autopilot has said: a line at the start, then one every period."""
    reported_t: float | None = None


@dataclass
class StopMemory:
    """FAILSAFE and DONE: why we stop, and whether we were sending setpoints."""
    reason: Reason = field(default=NO_REASON)
    was_commanding: bool = False
    zero_left: int | None = None
    zero_sent: bool = False


_MEMORY = {Phase.CONNECT: ConnectMemory, Phase.ARM: ArmMemory, Phase.TAKEOFF: TakeoffMemory,
           Phase.GOTO_START: GotoMemory,
           Phase.TRACK: TrackMemory, Phase.IDLE: IdleMemory, Phase.FAILSAFE: StopMemory,
           Phase.DONE: StopMemory}


def new_memory(phase: Phase):
    return _MEMORY.get(phase, NoMemory)()
