"""What we know about the autopilot at the other end (pure, time as argument).

Fed every decoded record; answers: which autopilot we talk to (the first
heartbeat from something that is an autopilot, not a GCS or another
companion), its mode and armed state, how old its last heartbeat is, how
fast the telemetry streams arrive, its last STATUSTEXTs, parameters read.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

from companion.flight.records import (Attitude, CommandAck, Family, GlobalPosition, Heartbeat, HomePosition, Landed,
                                     LandedState, LocalPosition, ParamValue, Sender, ServoOutputs,
                                     StatusText)


@dataclass(frozen=True)
class Identity:
    sysid: int
    compid: int
    family: Family


class BootClock:
    """The autopilot's boot clock as its samples show it, to refuse one that jumps forward.

    ``offset`` is the smallest (arrival - time_boot_ms) seen: the least delayed
    sample. It may creep up by ``drift`` s/s (clock rates differ). A real sample
    is never earlier than that (it cannot arrive before it was made); one more
    than ``max_jump_s`` ahead of it is a clock that jumped forward, which none
    does: a forged or corrupt sample (issue 20: time_boot_ms = 4e9, once, taken
    for control and then for a reboot). A reboot (the clock going back) starts over.
    """

    def __init__(self, max_jump_s: float = 5.0, drift: float = 1e-3) -> None:
        self.max_jump_s, self.drift = max_jump_s, drift
        self.offset: float | None = None
        self._t = 0.0

    def ahead_s(self, arrival_s: float, time_boot_ms: int) -> float:
        """How far beyond ``max_jump_s`` this sample is ahead (> 0: refuse it); else learns it."""
        off = arrival_s - time_boot_ms / 1000.0
        if self.offset is not None:
            base = self.offset + self.drift * max(0.0, arrival_s - self._t)
            if off < base - self.max_jump_s:
                return base - off
            off = min(base, off)
        self.offset, self._t = off, arrival_s
        return 0.0

    def restart(self) -> None:
        self.offset = None


class VehicleView:
    """``reboot_gap_s``: heartbeat silence (1 Hz: at least one missed) before a
    reset counts; ``reboot_min_alt_m``: last height above which a landing and
    disarm in that gap is impossible (``failsafe.reboot_*``); ``time_jump_s``:
    a sample this far ahead of the boot clock is refused (:class:`BootClock`)."""

    def __init__(self, want_sysid: int = 0, own_component: int = 191, *,
                 reboot_gap_s: float = 1.5, reboot_min_alt_m: float = 1.0, time_jump_s: float = 5.0) -> None:
        self.want_sysid = want_sysid
        self.own_component = own_component
        self.reboot_gap_s = reboot_gap_s
        self.reboot_min_alt_m = reboot_min_alt_m
        self.identity: Identity | None = None
        self.heartbeat: Heartbeat | None = None
        self.landed: LandedState | None = None
        self.home_amsl_m: float | None = None    # HOME_POSITION's altitude (AMSL)
        self.home_t: float | None = None         # when it arrived
        self.alt_amsl_m: float | None = None     # GLOBAL_POSITION_INT's altitude (AMSL)
        self.servo: ServoOutputs | None = None
        self.params: dict[str, float] = {}
        self.texts: deque[StatusText] = deque(maxlen=50)
        self.acks: deque[CommandAck] = deque(maxlen=100)
        self._pos_times: deque[float] = deque(maxlen=1024)
        self._att_times: deque[float] = deque(maxlen=1024)
        self.ignored = 0             # records from other systems
        self.last_heard_t: float | None = None   # any message from the autopilot
        self.boot_ms: dict = {}                  # newest time_boot_ms per record type
        self.reboots = 0                         # time_boot_ms went back by > 1 s
        self.last_reboot = ""
        self.alt_m: float | None = None          # last LOCAL_POSITION_NED height (ENU z)
        self.clock = BootClock(time_jump_s)      # where its time_boot_ms should be now
        self.time_jumps = 0                      # samples refused for a forward jump
        self.last_time_jump = ""

    def is_autopilot(self, hb: Heartbeat) -> bool:
        return hb.sender is Sender.AUTOPILOT and self.want_sysid in (0, hb.sysid)

    def from_autopilot(self, sysid: int, compid: int | None = None) -> bool:
        ident = self.identity
        return ident is not None and sysid == ident.sysid and (compid is None or compid == ident.compid)

    def update(self, record, src: tuple[int, int]) -> bool:
        """Take a record from system/component ``src``; False if it was ignored."""
        if isinstance(record, Heartbeat):
            if self.identity is None and self.is_autopilot(record):
                self.identity = Identity(record.sysid, record.compid, record.family)
            if self.from_autopilot(record.sysid, record.compid):
                self._check_reset(self.heartbeat, record)
                self.heartbeat = record
                self._heard(record.t_s)
                return True
            self.ignored += 1
            return False
        if not self.from_autopilot(src[0]):
            self.ignored += 1
            return False
        boot_ms = getattr(record, "time_boot_ms", None)
        if boot_ms is not None:
            ahead = self.clock.ahead_s(record.t_s, boot_ms)
            if ahead > 0.0:         # no clock jumps forward: forged or corrupt; not even liveness
                self.time_jumps += 1
                self.last_time_jump = (f"{type(record).__name__} time_boot_ms {boot_ms} is {ahead:.1f} s ahead "
                                       f"of the autopilot's clock: refused (forged or corrupt)")
                return False
        if src[1] == self.identity.compid:
            self._heard(getattr(record, "t_s", None))
        if boot_ms is not None:
            self._boot_time(type(record).__name__, boot_ms)
        if isinstance(record, CommandAck) and not self._ack_for_us(record):
            self.ignored += 1            # the answer to someone else's command (conflicts.py reports it)
            return False
        if isinstance(record, LocalPosition):
            self._pos_times.append(record.t_s)
            self.alt_m = record.pos_enu[2]
        elif isinstance(record, Attitude):
            self._att_times.append(record.t_s)
        elif isinstance(record, LandedState):
            self.landed = record
        elif isinstance(record, GlobalPosition):
            self.alt_amsl_m = record.alt_amsl_m
        elif isinstance(record, HomePosition):
            self.home_amsl_m, self.home_t = record.alt_m, record.t_s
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

    def _heard(self, t_s: float | None) -> None:
        if t_s is not None and (self.last_heard_t is None or t_s > self.last_heard_t):
            self.last_heard_t = t_s

    def _boot_time(self, kind: str, boot_ms: int) -> None:
        """A reboot shows as the autopilot's boot clock going back (more than a
        reordered packet could: 1 s). Per message type: a frozen estimator
        repeats an old timestamp in one stream, which is not a reboot."""
        last = self.boot_ms.get(kind)
        if last is not None and boot_ms < last - 1000:
            self.reboots += 1
            self.last_reboot = f"{kind} time_boot_ms went back from {last} to {boot_ms}"
            self.boot_ms = {kind: boot_ms}
            self.clock.restart()
        elif last is None or boot_ms > last:
            self.boot_ms[kind] = boot_ms

    def _check_reset(self, old: Heartbeat | None, new: Heartbeat) -> None:
        """The other sign of a reboot: after a silence the heartbeat comes back
        disarmed although it was armed and the vehicle was well off the ground
        (a landing and disarm could not have happened in the gap). A rebooted
        autopilot also forgets our stream requests, so its time_boot_ms may
        never be seen going back."""
        if old is None or not old.armed or new.armed:
            return
        gap = new.t_s - old.t_s
        if gap >= self.reboot_gap_s and self.alt_m is not None and self.alt_m > self.reboot_min_alt_m:
            self.reboots += 1
            self.last_reboot = (f"heartbeat back after {gap:.1f} s silence, disarmed; "
                                f"was armed at {self.alt_m:.1f} m")
            self.boot_ms = {}
            self.clock.restart()

    def link_age(self, now: float) -> float:
        """Time since anything (heartbeat or telemetry) came from the autopilot.

        The liveness test: a lossy link drops heartbeats (1 Hz) in runs long
        enough to look like a lost autopilot while its 50 Hz telemetry still
        arrives."""
        return float("inf") if self.last_heard_t is None else now - self.last_heard_t

    def heartbeat_age(self, now: float) -> float:
        return float("inf") if self.heartbeat is None else now - self.heartbeat.t_s

    def mode(self) -> int | None:
        return None if self.heartbeat is None else self.heartbeat.custom_mode

    def in_air(self) -> bool:
        """EXTENDED_SYS_STATE says flying (not on the ground, not taking off or landing)."""
        return self.landed is not None and self.landed.state is Landed.IN_AIR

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
