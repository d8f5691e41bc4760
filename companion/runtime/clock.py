"""The one clock of a process: the flight's time is read here.

The loop, the scheduler, the flight step (its ``now``) and the logs take
their time from one of these clocks, so a lockstep run has no wall clock in
it. Other code reads ``time`` directly where wall-clock time itself is the
point, never for the flight's time. At the time of writing, a grep of
``companion/`` for ``time.time``, ``time.monotonic``, ``time.sleep`` and
``time.perf_counter`` finds 47 such calls in 12 modules besides this one: 9 outside
``companion/cli`` (``mavlink/link.py``: the TCP linger deadline at close;
``runtime/app.py``: the signing timestamp's wall-clock start, and
``wall_wait``, the real link's wait while parameters are restored;
``runtime/progress.py``: the pacing of progress lines; ``view/server.py``:
the pacing of the view's frames) and 38 in ``companion/cli`` (the
benchmarks, the sweep's timers and progress, the mock launcher's start-up
deadline; ``cli/sweep_flight.py`` also reads ``time.process_time``).

Three clocks share one small interface (``now()``, ``sleep_until(t)``,
``unix_time(t)``):

* :class:`MonotonicClock` - real time in flight (``time.monotonic``, never
  steps backwards when NTP or GPS sets the wall clock);
* :class:`ScaledClock` - real time run ``speedup`` times faster, for
  ``--speedup`` against a mock or a SITL running at the same factor;
* :class:`ManualClock` - virtual time that only moves forward, driven by a
  test (``advance``); ``sleep_until`` simply jumps to the deadline, so a
  fixed-rate loop runs in lockstep without sleeping.

``now()`` is seconds since the clock was made (so logs start near 0);
``unix_time`` maps a clock reading to a wall-clock timestamp for the .tlog.
"""

from __future__ import annotations

import time
from typing import Protocol


class Clock(Protocol):
    def now(self) -> float: ...
    def sleep_until(self, t: float) -> None: ...
    def unix_time(self, t: float) -> float: ...


class MonotonicClock:
    """Real time, seconds since construction."""

    speedup = 1.0

    def __init__(self) -> None:
        self._t0 = time.monotonic()
        self._unix0 = time.time()

    def now(self) -> float:
        return time.monotonic() - self._t0

    def sleep_until(self, t: float) -> None:
        # One sleep to the absolute deadline: spinning afterwards only steals
        # the CPU from the other process under load (docs/design.md).
        delay = t - self.now()
        if delay > 0.0:
            time.sleep(delay)

    def unix_time(self, t: float) -> float:
        return self._unix0 + t


class ScaledClock:
    """Real time run ``speedup`` times faster (``speedup`` > 0)."""

    def __init__(self, speedup: float) -> None:
        if not speedup > 0.0:
            raise ValueError(f"speedup must be > 0, got {speedup!r}")
        self.speedup = float(speedup)
        self._t0 = time.monotonic()
        self._unix0 = time.time()

    def now(self) -> float:
        return (time.monotonic() - self._t0) * self.speedup

    def sleep_until(self, t: float) -> None:
        delay = (t - self.now()) / self.speedup
        if delay > 0.0:
            time.sleep(delay)

    def unix_time(self, t: float) -> float:
        # Scaled, so that a tlog replays the flight in its own (simulated) time.
        return self._unix0 + t


class ManualClock:
    """Virtual time for lockstep tests: moves only forward, only when told."""

    speedup = float("inf")

    def __init__(self, start: float = 0.0, unix0: float = 1.7e9) -> None:
        self._t = float(start)
        self._unix0 = unix0

    def now(self) -> float:
        return self._t

    def advance(self, dt: float) -> None:
        if dt < 0.0:
            raise ValueError(f"a ManualClock only moves forward (dt={dt!r})")
        self._t += dt

    def sleep_until(self, t: float) -> None:
        if t > self._t:
            self._t = t

    def unix_time(self, t: float) -> float:
        return self._unix0 + t
