"""The runtime shell around the pure flight step: read, decode, step, encode, send, log.

:class:`FlightLoop` is the same in flight, against the mock and in tests;
only the link (a socket :class:`companion.mavlink.link.Link`, the lockstep
link, or either watched for conflicts) and the clock differ. Each
:meth:`FlightLoop.step` drains the link, decodes with
:mod:`companion.mavlink.codec`, hands the records to
:meth:`companion.flight.step.FlightCore.step` with the clock's time,
encodes and sends the outbox in order (the arm commands to a direct
``servos.bus`` instead, :mod:`companion.runtime.servobus`), passes the cycle's
:class:`~companion.flight.intents.CycleLog` to its sinks and the notes to
``on_note``. It decides nothing about the flight.
"""

from __future__ import annotations

import math
from typing import Callable

from companion.flight.intents import (Address, LinkChange, LinkEvent, OurHeartbeat, Overload, ParamWrite,
                                      Received,
                                      StopRequest)
from companion.flight import ident
from companion.flight.mission import MISSION, Phase
from companion.flight.tally import ErrorStats
from companion.flight.step import Core, FlightCore  # noqa: F401  (Core: re-exported for the wiring)
from companion.mavlink import codec
from companion.mavlink.probe import UnsignedProbe
from companion.runtime import servobus
from companion.runtime.notes import NoteThrottle
from companion.runtime.rate import percentile


def tracking_rate(tb: list) -> float | None:
    """Bytes per second sent while tracking, from ``[t0, bytes0, t1, bytes1]``."""
    if not tb or tb[2] <= tb[0]:
        return None
    return (tb[3] - tb[1]) / (tb[2] - tb[0])


class FlightLoop:
    def __init__(self, cfg, core: Core, link, clock, *, table=MISSION, logs=None,
                 on_note: Callable | None = None, shift_trajectory: bool | None = None,
                 keeper=None, bus=None) -> None:
        self.cfg, self.link, self.clock = cfg, link, clock
        self.flight = FlightCore(cfg, core, service=table.service, t0=clock.now(),
                                 shift_trajectory=shift_trajectory)
        self.sinks = [] if logs is None else list(logs) if isinstance(logs, (list, tuple)) else [logs]
        self.on_note = None if on_note is None else NoteThrottle(on_note)   # a repeat: once, then counted
        self.flight.link_url = getattr(getattr(link, "endpoint", None), "url", "")
        self.encoder: codec.Encoder | None = None
        self.last_output = None
        self.track_bytes: list = []           # t0, bytes0, t1, bytes1 of tracking
        self._stop = ""
        self._overload: Overload | None = None  # the guard's word, passed to the next step
        self._link_seen, self._link_error = (0, 0), ""     # link drops, opens; its last error
        self.keeper = keeper                  # companion.runtime.paramkeep.ParamKeeper or None
        self.physical_errors_m = ErrorStats()  # lockstep: the error from the simulator's physical state
        self.bus = servobus.router(cfg, bus, self.note)   # a direct servos.bus: the arm's commands
        # signing on: does the autopilot answer unsigned requests? (companion.mavlink.probe)
        self.probe = UnsignedProbe() if getattr(link, "signing", None) is not None else None
        if keeper is not None:
            keeper.note = self.note

    # --- what the edges read ---------------------------------------------------------

    @property
    def phase(self) -> Phase:
        return self.flight.phase

    @property
    def finished(self) -> bool:
        return self.flight.finished

    @property
    def profile(self):
        return self.flight.profile

    @property
    def tally(self):
        return self.flight.tally

    @property
    def t_start(self) -> float:
        return self.flight.t_start

    @property
    def stop_reason(self) -> str:
        return self._stop

    def clock_speedup_hint(self) -> float:
        """Clock seconds per wall second (progress printing is paced in wall time)."""
        s = getattr(self.clock, "speedup", 1.0)
        return s if math.isfinite(s) else 1.0

    def request_stop(self, reason: str) -> None:
        """From a signal handler: the next cycle stops motion (never blocks)."""
        if not self._stop:
            self._stop = reason

    def overload(self, active: bool, text: str = "") -> None:
        """From the overload guard: an episode started (``text``: its note) or ended."""
        self._overload = Overload(active, text)

    def flush_notes(self) -> None:
        """At the end of a run: the counts of repeated notes still held back."""
        if self.on_note is not None:
            self.on_note.flush()

    def note(self, text: str) -> None:
        """A note from the shell's side (a conflict on the link): logged like the step's."""
        t = self.clock.now()
        self.flight.tally.notes.append((t, text))
        if self.on_note is not None:
            self.on_note(t, text)

    # --- one cycle ----------------------------------------------------------------------

    def step(self):
        msgs = self.link.drain()
        now = self.clock.now()      # after the drain: nothing the cycle uses is from after it
        inbox = self._link_events()
        if self._stop and not self.flight.stop_reason:
            inbox.append(StopRequest(self._stop))
        inbox += [o for o in (self._overload,) if o is not None]
        self._overload = None
        inbox += self.bus.read(now) if self.bus is not None else []    # a feedback bus: the servos' positions
        for msg, t in msgs:
            record = codec.decode(msg, t)
            if record is not None:
                inbox.append(Received(record, (msg.get_srcSystem(), msg.get_srcComponent())))
        result = self.flight.step(now, inbox)
        if self.probe is not None and self.encoder is not None:
            warning = self.probe.cycle(self.link, (self.encoder.target_system, self.encoder.target_component),
                                       msgs, now)
            if warning:
                self.note(warning)
        if self.keeper is not None and self.flight.profile is not None:
            self._observe_params()
        self._count_tracking_bytes(now, result.transitions)
        for intent in result.outbox if self.bus is None else self.bus.route(result.outbox, now):
            self._send(intent)
        if self.on_note is not None:
            for t, text in result.notes:
                self.on_note(t, text)
        for text in getattr(self.link, "take_notices", list)():  # the link's (the udpin lock, a switch)
            self.note(text)
        for sink in self.sinks:
            sink.write(result.log)
        self.last_output = result.output
        return result.output

    def _link_events(self) -> list:
        st, seen, events = self.link.stats, self._link_seen, []
        error = self.link.last_error
        if error != self._link_error:
            self._link_error = error
            events.append(LinkEvent(LinkChange.ERROR, error))
        if st.drops != seen[0]:
            events.append(LinkEvent(LinkChange.DROPPED, error))
        if st.opens != seen[1] and seen[1] > 0:
            events.append(LinkEvent(LinkChange.REOPENED, error))
        self._link_seen = (st.drops, st.opens)
        return events

    def _send(self, intent) -> None:
        if type(intent) is Address:
            self.link.set_source_system(intent.source_system)
            if intent.target is not None:
                self.encoder = codec.Encoder(*intent.target, self.cfg.profile.setpoint_frame)
                lock = getattr(self.link, "lock_peer", None)    # udpin: hear the autopilot's address only
                if lock is not None:
                    lock(intent.target)
            return
        if type(intent) is OurHeartbeat:
            self.link.send(codec.heartbeat_message())
        elif type(intent) is ParamWrite and self.keeper is not None:
            self.keeper.before_write(intent, self.flight.vehicle.params.get(intent.name))
            self.link.send(self.encoder.encode(intent))
        else:
            self.link.send(self.encoder.encode(intent))

    def _count_tracking_bytes(self, now: float, transitions) -> None:
        b = self.link.stats.bytes_sent
        for old, new in transitions:
            if new is Phase.TRACK:
                self.track_bytes = [now, b, now, b]
            elif old is Phase.TRACK and self.track_bytes:
                self.track_bytes[2:] = [now, b]

    def _observe_params(self) -> None:
        params = self.flight.setup.params
        for name, _want, integer in self.flight.profile.managed_params(self.cfg.failsafe):
            if "found" in params.get(name, {}):
                self.keeper.observe(name, params[name]["found"], integer)

    def restore_params(self, wait: Callable) -> None:
        """At exit: the operator's values of the parameters we changed, written back
        (bounded by ``failsafe.param_restore_timeout_s`` each; ``wait(dt)`` passes time)."""
        if self.keeper is None or self.encoder is None or not self.keeper.pending():
            return
        from companion.runtime import paramkeep

        def receive():
            return [r for r in (codec.decode(m, t) for m, t in self.link.drain()) if r is not None]
        paramkeep.restore(self.keeper, lambda i: self.link.send(self.encoder.encode(i)), receive,
                          self.clock, wait, self.cfg.failsafe.param_restore_timeout_s)

    # --- report ---------------------------------------------------------------------------

    def summary(self) -> dict:
        return flight_summary(self)


def flight_summary(loop) -> dict:
    """The flight's report (``amm fly --json``'s keys, before the shell adds its own)."""
    f, st = loop.flight, loop.link.stats
    tally = f.tally
    now = loop.clock.now()
    elapsed = max(now - f.t_start, 1e-9)
    periods = f.timing.periods
    return {
        "rms_error_m": tally.errors_m.rms,
        "max_error_m": tally.errors_m.max,
        "saturated_fraction": tally.saturated_scored / len(tally.errors_m) if len(tally.errors_m) else None,
        # lockstep only: from the simulator's physical vehicle and servos (cli/lockstep.py)
        "physical_rms_error_m": loop.physical_errors_m.rms,
        "true_rms_error_m": tally.true_errors_m.rms,
        "true_max_error_m": tally.true_errors_m.max,
        "final_error_m": tally.final_error_m if math.isfinite(tally.final_error_m) else None,
        "phases": tally.phases,
        "landed": f.phase is Phase.DONE and (tally.landed_at is not None or f.landed(now)),
        "completed": tally.tracked_to_end and "land" in tally.phases and not tally.failsafes,
        "failsafes": [{"time": round(x.time_s - f.t_start, 3), "reason": x.reason,
                       "phase": x.phase} for x in tally.failsafes],
        "period_p50_ms": percentile(periods, 50) * 1e3 if periods else None,
        "period_p99_ms": percentile(periods, 99) * 1e3 if periods else None,
        "bytes_per_s_sent": st.bytes_sent / elapsed,
        "bytes_per_s_tracking": tracking_rate(loop.track_bytes),
        "bytes_sent": st.bytes_sent,
        "msgs_sent": st.msgs_sent,
        "setpoints_sent": tally.setpoints_sent,
        "servo_commands": tally.servo_commands,
        "servo_refused": tally.servo_refused,
        "link_bad_frames": st.bad_frames,
        "link_msgs_received": st.msgs_received,
        "telemetry_rejected": f.estimator.rejected,
        "autopilot_reboots": f.vehicle.reboots,
        "timeout_param": {k: tally.timeout_param[k] for k in ("name", "found", "set")
                          if k in tally.timeout_param},
        "autopilot_params": loop.keeper.report() if loop.keeper is not None else {},
        "identified_lag": ident.summary(identified(loop.flight, loop.on_note, now)),
        "unsigned_answered": loop.probe.answered if loop.probe is not None else None,
        "elapsed_s": elapsed,
        "t_start_s": f.t_start,     # the times above are after it (time_boot_ms: on the clock)
    }


def identified(flight, on_note, now: float):
    """The lag fit, made once after the flight loop; its note goes out as the step's do."""
    fits, notes = flight.identify(now)
    if on_note is not None:
        for t, text in notes:
            on_note(t, text)
    return fits
