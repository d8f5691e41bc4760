"""MockServer: the mock behind real sockets / serial ports, served by a thread.

Theory of operation
-------------------
:class:`MockServer` owns one :class:`~sitl_mock.io.codec.MockVehicle`, a clock
and any number of endpoints (pymavlink ``mavutil`` connection strings, from
the mock's side). Endpoint ``i`` is the vehicle's link ``i``: like an
ArduPilot channel it has its own stream rates and sequence numbers, gets
the answers to its own requests, and shares HEARTBEAT, STATUSTEXT and
parameter changes with the others. The thread waits on all endpoints with
``select`` (at most ``io_period_s`` of wall time), then, under one lock:
reads every endpoint, feeds the bytes at the clock's current simulated
time, advances the vehicle to that time and writes each link's frames to
its endpoint. Fault layers sit between the bytes and the vehicle, one per
link and direction.

Clocks: :class:`RealClock` (simulated = wall x speed-up; all timeouts and
rates are in simulated time) and :class:`LockstepClock` (time moves only in
:meth:`MockServer.step`). ``with MockServer(...) as srv:`` starts and stops
it; ``srv.addresses`` has the actual bound ports (port 0 picks a free one).
"""

from __future__ import annotations

import os
import select
import threading
import time

from sitl_mock.config import MockConfig, load_config
from sitl_mock.io.clocks import LockstepClock, RealClock
from sitl_mock.io.codec import MockVehicle
from sitl_mock.io.endpoints import CLIENT_TIMEOUT_S, Endpoint, EndpointError, open_endpoint
from sitl_mock.io.faults import LinkFaults

__all__ = ["EndpointError", "RealClock", "LockstepClock", "Endpoint", "open_endpoint", "MockServer"]


class MockServer:
    """The mock autopilot served on endpoints by a thread. Use as a context manager."""

    def __init__(self, endpoints: list[str] | tuple[str, ...] = ("udpin:127.0.0.1:0",),
                 cfg: MockConfig | None = None, *, speedup: float = 1.0, lockstep: bool = False,
                 io_period_s: float = 0.002, signing_key: bytes | None = None,
                 client_timeout_s: float = CLIENT_TIMEOUT_S) -> None:
        self.cfg = cfg if cfg is not None else load_config()
        self.clock = LockstepClock() if lockstep else RealClock(speedup)
        self.lockstep = lockstep
        self.io_period_s = io_period_s
        self.client_timeout_s = client_timeout_s     # udpin clients silent this long are forgotten
        self.vehicle = MockVehicle(self.cfg, now_s=0.0, unix_epoch_s=time.time(),
                                   signing_key=signing_key)
        self.endpoint_urls = list(endpoints)
        # Per endpoint (link): uplink and downlink fault layers, own seeds.
        self.link_faults = [(LinkFaults(self.cfg.faults, stream=2 * i + 1),
                             LinkFaults(self.cfg.faults, stream=2 * i + 2))
                            for i in range(len(self.endpoint_urls))]
        self.endpoints: list[Endpoint] = []
        self.lock = threading.RLock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.error: BaseException | None = None
        self.bytes_in = 0
        self.bytes_out = 0

    # ---------------------------------------------------------------- life
    def start(self) -> "MockServer":
        if self._thread is not None:
            raise RuntimeError("server already started")
        try:
            for i, url in enumerate(self.endpoint_urls):
                self.endpoints.append(open_endpoint(url, self.client_timeout_s))
                self.vehicle.add_link(i)
        except BaseException:
            self._close_endpoints()
            raise
        self._wake_r, self._wake_w = os.pipe()
        self._thread = threading.Thread(target=self._run, name="sitl_mock", daemon=True)
        self._thread.start()
        return self

    def stop(self, timeout: float = 5.0) -> None:
        if self._thread is None:
            return
        self._stop.set()
        os.write(self._wake_w, b"x")
        self._thread.join(timeout)
        self._thread = None
        os.close(self._wake_r)
        os.close(self._wake_w)
        self._close_endpoints()

    def _close_endpoints(self) -> None:
        for ep in self.endpoints:
            try:
                ep.close()
            except OSError:
                pass

    def __enter__(self) -> "MockServer":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    # ---------------------------------------------------------------- API
    @property
    def up_faults(self) -> LinkFaults:
        """The first endpoint's uplink fault layer (``cut()``, ``restore()``, ``stats``)."""
        return self.link_faults[0][0]

    @property
    def down_faults(self) -> LinkFaults:
        return self.link_faults[0][1]

    @property
    def addresses(self) -> list[tuple]:
        return [ep.address for ep in self.endpoints]

    @property
    def port(self) -> int:
        """The first endpoint's bound port (handy with port 0)."""
        return self.endpoints[0].address[1]

    def now(self) -> float:
        return self.clock.now()

    def step(self, dt: float) -> None:
        """Lockstep only: move simulated time on and process it at once."""
        if not self.lockstep:
            raise RuntimeError("step() needs a lockstep server")
        with self.lock:
            self._cycle()           # what arrived so far is received now, as Lockstep does
            self.clock.advance(dt)
            self._cycle()

    def call(self, fn):
        """Run ``fn(autopilot, now_s)`` under the server's lock (the test/fault API)."""
        with self.lock:
            now = self.clock.now()
            self.vehicle.feed(b"", now)
            return fn(self.vehicle.autopilot, now)

    def status(self):
        with self.lock:
            return self.vehicle.status()

    # ---------------------------------------------------------------- loop
    def _run(self) -> None:
        try:
            while not self._stop.is_set():
                fds = [self._wake_r] + [fd for ep in self.endpoints for fd in ep.filenos()]
                select.select(fds, [], [], self.io_period_s)
                with self.lock:
                    self._cycle()
        except BaseException as err:  # noqa: BLE001 - reported by stop()/error
            self.error = err

    def _cycle(self) -> None:
        now = self.clock.now()
        v = self.vehicle
        for link, ep in enumerate(self.endpoints):
            up = self.link_faults[link][0]
            for chunk in ep.read():
                self.bytes_in += len(chunk)
                if up.passthrough:
                    v.feed(chunk, now, link)
                else:
                    up.push(chunk, now)
            if not up.passthrough:
                for chunk in up.pop(now):
                    v.feed(chunk, now, link)
        for link, frames in v.advance_links(now).items():
            if link >= len(self.endpoints):
                continue
            down = self.link_faults[link][1]
            if not down.passthrough:
                for fr in frames:
                    down.push(fr, now)
                frames = down.pop(now)
            if frames:
                data = b"".join(frames)
                self.bytes_out += len(data)
                self.endpoints[link].write(data)
