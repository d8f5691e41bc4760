"""The runner in lockstep with the mock autopilot: no sockets, no sleeping.

The same :class:`companion.runner.Runner` as in flight; only the link (bytes
to and from :class:`sitl_mock.Lockstep`) and the clock (a
:class:`companion.clock.ManualClock` driven cycle by cycle) differ. A full
mission runs in a fraction of its flight time and deterministically, for
tests and for the benchmark's measured byte rates.
"""

from __future__ import annotations

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from companion import app
from companion.clock import ManualClock
from companion.link import LinkStats, decode
from companion.mission import MISSION
from companion.rate import RateScheduler
from companion.runner import Runner


class LockstepLink:
    """The :class:`companion.link.Link` interface over a ``sitl_mock.Lockstep``."""

    def __init__(self, lockstep, clock, source_component: int = 191, tlog=None) -> None:
        self.lk = lockstep
        self.clock = clock
        self.tlog = tlog
        self.mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=source_component)
        self.mav.robust_parsing = True
        self.stats = LinkStats()
        self.up = True
        self.last_error = ""
        self._rx: list[bytes] = []

    def set_source_system(self, sysid: int) -> None:
        self.mav.srcSystem = sysid

    def push(self, data: bytes) -> None:
        """One datagram (parsed on its own, as the UDP link does)."""
        if data:
            self._rx.append(data)

    def drain(self):
        chunks, self._rx = self._rx, []
        now = self.clock.now()
        out = []
        for data in chunks:
            out += decode(self, data, now, datagram=True)
        return out

    def send(self, msg) -> bool:
        buf = msg.pack(self.mav)
        self.mav.seq = (self.mav.seq + 1) % 256
        self.lk.send(buf)
        self.stats.bytes_sent += len(buf)
        self.stats.msgs_sent += 1
        if self.tlog is not None:
            self.tlog.write(self.clock.unix_time(self.clock.now()), buf)
        return True

    def close(self) -> None:
        self.up = False


def run_lockstep(runner, lk, link, clock, until_s: float, *, before_mock=None, before_step=None,
                 after_step=None):
    """The lockstep loop: each cycle the mock advances to the cycle's time, its
    bytes reach the link as one datagram, the runner steps. Hooks take the
    cycle's time: ``before_mock`` (faults on the vehicle), ``before_step``
    (extra input in the same cycle), ``after_step`` (observe)."""
    sched = RateScheduler(clock, runner.cfg.rate.control_hz)
    last = clock.now()
    while not runner.finished and clock.now() < until_s:
        sched.wait()
        now = clock.now()
        if before_mock is not None:
            before_mock(now)
        link.push(lk.step(now - last))
        last = now
        if before_step is not None:
            before_step(now)
        runner.step()
        if after_step is not None:
            after_step(now)
    return runner


def fly_lockstep(cfg, mock_cfg=None, *, table=MISSION, until_s: float = 600.0, each=None):
    """Fly ``cfg``'s mission against the mock in lockstep; returns the runner."""
    from sitl_mock import Lockstep
    lk = Lockstep(mock_cfg)
    clock = ManualClock()
    link = LockstepLink(lk, clock, cfg.link.source_component)
    runner = Runner(cfg, app.make_core(cfg), link, clock, table=table)
    return run_lockstep(runner, lk, link, clock, until_s,
                        after_step=None if each is None else (lambda _now: each(runner, lk)))
