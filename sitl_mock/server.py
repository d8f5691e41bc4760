"""Endpoints and clocks: the mock behind real sockets / serial ports, in a thread.

Theory of operation
-------------------
:class:`MockServer` owns one :class:`~sitl_mock.vehicle.MockVehicle`, a clock
and any number of endpoints (pymavlink ``mavutil`` connection strings, from
the mock's side). Its thread waits on all endpoints with ``select`` (at most
``io_period_s`` of wall time), then, under one lock: reads every endpoint,
feeds the bytes at the clock's current simulated time, advances the vehicle
to that time and writes the frames produced to every endpoint (like
ArduPilot SITL, telemetry goes to all links). The link fault layers sit
between the bytes and the vehicle, one per direction.

Clocks: :class:`RealClock` (simulated = wall x speed-up; all timeouts and
rates are in simulated time) and :class:`LockstepClock` (time moves only in
:meth:`MockServer.step`). ``with MockServer(...) as srv:`` starts and stops
it; ``srv.addresses`` has the actual bound ports (port 0 picks a free one).
"""

from __future__ import annotations

import os
import select
import socket
import threading
import time
from dataclasses import dataclass

from pymavlink import mavutil

from sitl_mock.config import MockConfig, load_config
from sitl_mock.faults import LinkFaults
from sitl_mock.vehicle import MockVehicle

__all__ = ["EndpointError", "RealClock", "LockstepClock", "Endpoint", "open_endpoint", "MockServer"]


class EndpointError(ValueError):
    """A connection string we cannot serve (a usage error: names the string)."""


class RealClock:
    """Simulated seconds = wall seconds since start x speed-up."""

    def __init__(self, speedup: float = 1.0) -> None:
        if not speedup > 0:
            raise ValueError(f"speed-up must be > 0, got {speedup}")
        self.speedup = speedup
        self._w0 = time.monotonic()

    def now(self) -> float:
        return (time.monotonic() - self._w0) * self.speedup


class LockstepClock:
    """Simulated time that moves only when told to (never backwards)."""

    def __init__(self, t0: float = 0.0) -> None:
        self._t = t0

    def now(self) -> float:
        return self._t

    def advance(self, dt: float) -> float:
        if dt < 0:
            raise ValueError("lockstep time only moves forward")
        self._t += dt
        return self._t


@dataclass
class Endpoint:
    """One served link: ``url`` as given, ``address`` actually bound (or the peer)."""
    url: str
    kind: str                       # "udpin", "udpout", "tcpin", "serial"
    conn: object
    address: tuple | None = None
    tcp_client: socket.socket | None = None

    def filenos(self) -> list[int]:
        if self.kind == "tcpin":
            fds = [self.conn.listen.fileno()]
            if self.tcp_client is not None:
                fds.append(self.tcp_client.fileno())
            return fds
        if self.kind == "serial":
            return [self.conn.port.fileno()]
        return [self.conn.port.fileno()]

    def read(self) -> list[bytes]:
        out = []
        if self.kind in ("udpin", "udpout"):
            while True:
                try:
                    data, addr = self.conn.port.recvfrom(65535)
                except (BlockingIOError, InterruptedError):
                    break
                except OSError:     # ECONNREFUSED of a udpout peer not listening yet
                    break
                if self.kind == "udpin":
                    self.conn.clients.add(addr)
                    self.conn.clients_last_alive[addr] = time.time()
                out.append(data)
        elif self.kind == "tcpin":
            self._accept()
            c = self.tcp_client
            while c is not None:
                try:
                    data = c.recv(65536)
                except (BlockingIOError, InterruptedError):
                    break
                except OSError:
                    data = b""
                if not data:                # peer closed: wait for the next one
                    c.close()
                    self.tcp_client = c = None
                    self._accept()
                    break
                out.append(data)
        else:
            port = self.conn.port
            n = port.in_waiting
            if n:
                out.append(port.read(n))
        return out

    def _accept(self) -> None:
        try:
            client, _addr = self.conn.listen.accept()
        except (BlockingIOError, InterruptedError):
            return
        if self.tcp_client is not None:     # a new client replaces the old (SITL does one)
            self.tcp_client.close()
        client.setblocking(False)
        client.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.tcp_client = client

    def write(self, data: bytes) -> None:
        if self.kind == "tcpin":
            if self.tcp_client is not None:
                try:
                    self.tcp_client.sendall(data)
                except OSError:
                    self.tcp_client.close()
                    self.tcp_client = None
            return
        self.conn.write(data)

    def close(self) -> None:
        if self.tcp_client is not None:
            self.tcp_client.close()
            self.tcp_client = None
        self.conn.close()


def open_endpoint(url: str) -> Endpoint:
    """Open one endpoint from a pymavlink connection string (the mock's side)."""
    try:
        if url.startswith(("udpin:", "udp:")):
            conn = mavutil.mavudp(url.split(":", 1)[1], input=True)
            return Endpoint(url, "udpin", conn, conn.port.getsockname())
        if url.startswith("udpout:"):
            conn = mavutil.mavudp(url.split(":", 1)[1], input=False)
            return Endpoint(url, "udpout", conn, conn.destination_addr)
        if url.startswith("tcpin:"):
            conn = mavutil.mavtcpin(url.split(":", 1)[1])
            return Endpoint(url, "tcpin", conn, conn.listen.getsockname())
        if url.startswith("/") or url.startswith("COM"):
            dev, _, baud = url.partition(",")
            baud_i = int(baud) if baud else 57600
            conn = mavutil.mavserial(dev, baud=baud_i)
            return Endpoint(url, "serial", conn, (dev, baud_i))
    except (OSError, ValueError) as err:
        raise EndpointError(f"cannot open endpoint {url!r}: {err}") from None
    except Exception as err:  # pyserial's SerialException is not an OSError
        raise EndpointError(f"cannot open endpoint {url!r}: {err}") from None
    raise EndpointError(f"unsupported endpoint {url!r} (udpin:HOST:PORT, udpout:HOST:PORT, "
                        "tcpin:HOST:PORT or DEVICE[,BAUD])")


class MockServer:
    """The mock autopilot served on endpoints by a thread. Use as a context manager."""

    def __init__(self, endpoints: list[str] | tuple[str, ...] = ("udpin:127.0.0.1:0",),
                 cfg: MockConfig | None = None, *, speedup: float = 1.0, lockstep: bool = False,
                 io_period_s: float = 0.002, signing_key: bytes | None = None) -> None:
        self.cfg = cfg if cfg is not None else load_config()
        self.clock = LockstepClock() if lockstep else RealClock(speedup)
        self.lockstep = lockstep
        self.io_period_s = io_period_s
        self.vehicle = MockVehicle(self.cfg, now_s=0.0, unix_epoch_s=time.time(),
                                   signing_key=signing_key)
        self.up_faults = LinkFaults(self.cfg.faults, stream=1)
        self.down_faults = LinkFaults(self.cfg.faults, stream=2)
        self.endpoint_urls = list(endpoints)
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
            for url in self.endpoint_urls:
                self.endpoints.append(open_endpoint(url))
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
        up, down = self.up_faults, self.down_faults
        for ep in self.endpoints:
            for chunk in ep.read():
                self.bytes_in += len(chunk)
                if up.passthrough:
                    v.feed(chunk, now)
                else:
                    up.push(chunk, now)
        if not up.passthrough:
            for chunk in up.pop(now):
                v.feed(chunk, now)
        frames = v.advance_frames(now)
        if not down.passthrough:
            for fr in frames:
                down.push(fr, now)
            frames = down.pop(now)
        if frames:
            data = b"".join(frames)
            self.bytes_out += len(data)
            for ep in self.endpoints:
                ep.write(data)
