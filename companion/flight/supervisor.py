"""Supervision: what can end a phase early, turned into events (pure).

Each cycle, before the phase's behaviour runs: SIGINT/SIGTERM, the autopilot
lost (nothing at all heard from it: a lossy link loses heartbeats in runs
while telemetry flows), an autopilot reboot (its boot clock going back, or
back disarmed after a silence in the air), telemetry loss or non-finite
data for longer than the timeout, the pilot changing the mode, an
unexpected disarm, the geofence (checked ahead along the velocity). Each
becomes an ``(Event, Reason)``; ``(None, Reason)`` is a failsafe to report
that changes no phase (the pilot took over while we were stopping).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from companion.core import geofence
from companion.flight.mission import COMMANDING, Event, FailsafeKind as K, Phase, Reason


@dataclass
class Supervision:
    stop_reason: str = ""            # the signal asked for ("" = none)
    hb_lost: bool = False
    reboots_seen: int = 0
    no_state_since: float | None = None
    yielded: str = ""                # why we handed over for good ("" = not)
    our_modes: set = field(default_factory=set)   # modes we asked for (mode command, take-off)
    overloaded: str = ""             # the shell's overload note while an episode lasts ("" = none)


class Supervisor:
    """Watches the vehicle for the flight step; owns :class:`Supervision`."""

    def __init__(self, cfg, service: bool, vehicle, estimator, servos, forward) -> None:
        self.cfg, self.service = cfg, service
        self.vehicle, self.estimator, self.servos, self.forward = vehicle, estimator, servos, forward
        self.s = Supervision()

    def check(self, now: float, phase: Phase, est, profile, q_arm: tuple, notes: list) -> list:
        s, v, fs = self.s, self.vehicle, self.cfg.failsafe
        events = []
        if s.stop_reason:
            # SIGTERM (systemd, a process manager) stops at once: hold, exit.
            # SIGINT in amm fly is the operator's abort: stop, then the action.
            stop = self.service or s.stop_reason == "SIGTERM"
            events.append((Event.STOP if stop else Event.FAILSAFE, Reason(K.SIGNAL, s.stop_reason)))
        # Liveness is anything from the autopilot: on a lossy link the 1 Hz
        # heartbeat can miss three in a row while telemetry still arrives.
        age = v.link_age(now)
        if phase is not Phase.CONNECT and age > fs.heartbeat_timeout_s:
            if not s.hb_lost:
                s.hb_lost = True
                self.estimator.reset()          # never fly on pre-loss data
                self.servos.force_resend()
                events.append((Event.FAILSAFE, Reason(K.HEARTBEAT_LOST,
                                                      f"autopilot heartbeat lost ({age:.1f} s)")))
        elif s.hb_lost and v.heartbeat_age(now) < fs.heartbeat_fresh_s:
            s.hb_lost = False
            notes.append("autopilot heartbeat back" + ("" if self.service else "; not resuming the trajectory"))
        if v.reboots != s.reboots_seen:
            s.reboots_seen = v.reboots
            self.estimator.reset()              # a new boot: a new local frame
            self.servos.force_resend()
            events.append((Event.FAILSAFE, Reason(K.REBOOTED, f"autopilot rebooted ({v.last_reboot})")))
        if phase in COMMANDING or (self.service and phase is Phase.FAILSAFE):
            events += self._control(phase, profile)
        elif not self.service and phase in (Phase.TAKEOFF, Phase.LAND, Phase.FAILSAFE):
            events += self._handover(now, phase, profile)
        if phase in COMMANDING or phase is Phase.TAKEOFF:
            events += self._state(now, phase, est, q_arm)
        return events

    def _handover(self, now: float, phase: Phase, profile) -> list:
        """The pilot or a GCS chose a mode we did not ask for while the vehicle
        is armed (taking off, landing, in a failsafe): from now on we command
        nothing at all (no mode, no setpoint), so we never fight them."""
        s, v = self.s, self.vehicle
        mode = v.mode()
        if s.yielded or mode is None or profile is None or not v.armed() \
                or s.hb_lost or v.heartbeat_age(now) > self.cfg.failsafe.heartbeat_fresh_s:
            return []
        if profile.is_control_mode(mode) or mode in s.our_modes or \
                (phase is Phase.TAKEOFF and mode in profile.takeoff_modes):
            return []
        text = f"mode changed to {mode} by the pilot or GCS"
        s.yielded = text
        if phase is Phase.TAKEOFF:
            return [(Event.FAILSAFE, Reason(K.MODE_CHANGED, text))]
        return [(None, Reason(K.MODE_CHANGED, text + "; yielding"))]

    def _control(self, phase: Phase, profile) -> list:
        """Control handed to us (GUIDED/OFFBOARD, armed) and taken back."""
        mode = self.vehicle.mode()
        lost = Event.MODE_LOST if self.service else Event.FAILSAFE
        if mode is None or profile is None or profile.is_control_mode(mode):
            if phase is Phase.FAILSAFE or self.vehicle.armed():
                return []
            return [(lost, Reason(K.DISARMED, "disarmed"))]
        text = f"mode changed to {mode} by the pilot or GCS"
        if not self.service:
            self.s.yielded = text               # for good: we never take it back
        return [(lost, Reason(K.MODE_CHANGED, text))]

    def _state(self, now: float, phase: Phase, est, q_arm: tuple) -> list:
        s = self.s
        if s.yielded:
            return []
        if est.state is None:
            if s.no_state_since is None:
                s.no_state_since = now
            if now - s.no_state_since > self.cfg.failsafe.telemetry_timeout_s:
                if s.overloaded:        # our own lateness starved the loop, not the autopilot's
                    return [(Event.FAILSAFE, Reason(K.OVERLOAD, f"{s.overloaded}; telemetry: {est.reason}"))]
                return [(Event.FAILSAFE, Reason(K.TELEMETRY, f"telemetry: {est.reason}"))]
            return []
        s.no_state_since = None
        if phase is Phase.TAKEOFF:
            return []
        # Where we would be after braking (lookahead along the velocity), so
        # the stop happens at the fence, not a braking distance beyond it.
        st, fence = est.state, self.cfg.geofence
        ahead = geofence.ahead(st.pos_enu, st.vel_enu, fence)
        h = self.forward((*st.pos_enu, st.yaw_enu, *q_arm))
        h_ahead = tuple(a + (b - c) for a, b, c in zip(h, ahead, st.pos_enu))
        for what, point in (("vehicle", ahead), ("end effector", h_ahead)):
            why = geofence.outside(point, fence)
            if why:
                return [(Event.FAILSAFE, Reason(K.GEOFENCE, f"geofence: {what} {why}"))]
        return []
