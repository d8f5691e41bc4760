"""What we know about the autopilot at the other end (pure, time as argument).

Fed every decoded record; answers: which autopilot we talk to (the first
heartbeat from something that is an autopilot, not a GCS or another
companion), its mode and armed state, how old its last heartbeat is, how
fast the telemetry streams arrive, its last STATUSTEXTs, parameters read.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

from companion.bridge import (Attitude, CommandAck, GlobalPosition, Heartbeat, LandedState,
                              LocalPosition, ParamValue, ServoOutputs, StatusText)

MAV_AUTOPILOT_INVALID = 8
NOT_AUTOPILOT_TYPES = {6, 18, 26, 27}   # GCS, onboard controller, gimbal, ADSB


@dataclass(frozen=True)
class Identity:
    sysid: int
    compid: int
    autopilot: int


class VehicleView:
    def __init__(self, want_sysid: int = 0, own_component: int = 191) -> None:
        self.want_sysid = want_sysid
        self.own_component = own_component
        self.identity: Identity | None = None
        self.heartbeat: Heartbeat | None = None
        self.landed: LandedState | None = None
        self.home_amsl_m: float | None = None
        self.servo: ServoOutputs | None = None
        self.params: dict[str, float] = {}
        self.texts: deque[StatusText] = deque(maxlen=50)
        self.acks: deque[CommandAck] = deque(maxlen=100)
        self._pos_times: deque[float] = deque(maxlen=1024)
        self._att_times: deque[float] = deque(maxlen=1024)
        self.ignored = 0             # records from other systems

    def is_autopilot(self, hb: Heartbeat) -> bool:
        return hb.autopilot != MAV_AUTOPILOT_INVALID and hb.mav_type not in NOT_AUTOPILOT_TYPES \
            and (self.want_sysid in (0, hb.sysid))

    def from_autopilot(self, sysid: int, compid: int | None = None) -> bool:
        ident = self.identity
        return ident is not None and sysid == ident.sysid and (compid is None or compid == ident.compid)

    def update(self, record, src: tuple[int, int]) -> bool:
        """Take a record from system/component ``src``; False if it was ignored."""
        if isinstance(record, Heartbeat):
            if self.identity is None and self.is_autopilot(record):
                self.identity = Identity(record.sysid, record.compid, record.autopilot)
            if self.from_autopilot(record.sysid, record.compid):
                self.heartbeat = record
                return True
            self.ignored += 1
            return False
        if not self.from_autopilot(src[0]):
            self.ignored += 1
            return False
        if isinstance(record, CommandAck) and not self._ack_for_us(record):
            self.ignored += 1            # the answer to someone else's command (conflicts.py reports it)
            return False
        if isinstance(record, LocalPosition):
            self._pos_times.append(record.t_s)
        elif isinstance(record, Attitude):
            self._att_times.append(record.t_s)
        elif isinstance(record, LandedState):
            self.landed = record
        elif isinstance(record, GlobalPosition):
            self.home_amsl_m = record.home_amsl_m
        elif isinstance(record, ServoOutputs):
            self.servo = record
        elif isinstance(record, StatusText):
            self.texts.append(record)
        elif isinstance(record, ParamValue):
            self.params[record.name] = record.value
        elif isinstance(record, CommandAck):
            self.acks.append(record)
        return True

    def _ack_for_us(self, ack: CommandAck) -> bool:
        sysid, compid = ack.target
        return (sysid, compid) == (0, 0) or (sysid == self.identity.sysid and compid == self.own_component)

    def heartbeat_age(self, now: float) -> float:
        return float("inf") if self.heartbeat is None else now - self.heartbeat.t_s

    def mode(self) -> int | None:
        return None if self.heartbeat is None else self.heartbeat.custom_mode

    def in_air(self) -> bool:
        """EXTENDED_SYS_STATE says flying (not on the ground, not taking off or landing)."""
        return self.landed is not None and self.landed.landed_state == 2   # MAV_LANDED_STATE_IN_AIR

    def armed(self) -> bool:
        return self.heartbeat is not None and self.heartbeat.armed

    @staticmethod
    def _rate(times: deque, now: float, window: float) -> float:
        return sum(1 for t in times if now - window <= t <= now) / window

    def position_rate_hz(self, now: float, window: float = 1.0) -> float:
        return self._rate(self._pos_times, now, window)

    def attitude_rate_hz(self, now: float, window: float = 1.0) -> float:
        return self._rate(self._att_times, now, window)

    def last_prearm_text(self) -> str:
        for t in reversed(self.texts):
            low = t.text.lower()
            if "prearm" in low or "pre-arm" in low or "preflight" in low:
                return t.text
        return ""
