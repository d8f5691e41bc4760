"""Endpoints: one served link each, opened from a pymavlink connection string.

``udpin:HOST:PORT`` (answers every client heard from in the last
``client_timeout_s`` of wall time; the port is bound exclusively: a port
another program holds is refused, never shared), ``udpout:HOST:PORT``,
``tcpin:HOST:PORT`` (one client at a time; a new one replaces the old) and
``DEVICE[,BAUD]`` (serial or pty). Reading never blocks.
"""

from __future__ import annotations

import errno
import socket
import time
from dataclasses import dataclass

from pymavlink import mavutil

__all__ = ["EndpointError", "Endpoint", "UdpIn", "open_endpoint", "CLIENT_TIMEOUT_S"]

#: A udpin client not heard from for this long (wall seconds) is forgotten: no more frames
#: are sent to it. A companion or ground station heartbeats at 1 Hz, so a live one never
#: expires; without it every source port that ever wrote is written to for ever (1000 ports
#: doubled the mock's CPU).
CLIENT_TIMEOUT_S = 10.0


class EndpointError(ValueError):
    """A connection string we cannot serve (a usage error: names the string)."""


class UdpIn:
    """A udpin socket of our own: bound without SO_REUSEADDR (pymavlink's mavudp sets it,
    so two programs share a port and both run), clients kept with the wall time they were
    last heard from and expired after ``client_timeout_s``."""

    def __init__(self, host: str, port: int, client_timeout_s: float = CLIENT_TIMEOUT_S) -> None:
        self.port = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self.port.bind((host, port))
        except OSError:
            self.port.close()
            raise
        self.port.setblocking(False)
        self.client_timeout_s = client_timeout_s
        self.clients: dict = {}                  # address -> wall time last heard from
        self.expired = 0                         # clients forgotten so far

    def heard(self, addr, now: float) -> None:
        self.clients[addr] = now

    def expire(self, now: float) -> None:
        old = [a for a, t in self.clients.items() if now - t > self.client_timeout_s]
        for a in old:
            del self.clients[a]
        self.expired += len(old)

    def write(self, data: bytes) -> None:
        self.expire(time.monotonic())
        for addr in list(self.clients):
            try:
                self.port.sendto(data, addr)
            except OSError:
                pass                             # a client that went away: it expires

    def close(self) -> None:
        self.port.close()


@dataclass
class Endpoint:
    """One served link: ``url`` as given, ``address`` actually bound (or the peer)."""
    url: str
    kind: str                       # "udpin", "udpout", "tcpin", "serial"
    conn: object
    address: tuple | None = None
    tcp_client: socket.socket | None = None
    tcp_resets: int = 0             # TCP clients that ended with a reset, not an orderly close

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
                    self.conn.heard(addr, time.monotonic())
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
                    self.tcp_resets += 1    # e.g. closed with unread data: the kernel resets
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
                    # Like ArduPilot's SITL: a failed write drops the client and what it had not read.
                    self.tcp_resets += 1
                    self.tcp_client.close()
                    self.tcp_client = None
            return
        self.conn.write(data)

    def close(self) -> None:
        if self.tcp_client is not None:
            self.tcp_client.close()
            self.tcp_client = None
        self.conn.close()


def _host_port(url: str) -> tuple[str, int]:
    host, sep, port = url.split(":", 1)[1].rpartition(":")
    if not sep or not port.isdigit():
        raise ValueError("UDP ports must be specified as host:port")
    return host, int(port)


def open_endpoint(url: str, client_timeout_s: float = CLIENT_TIMEOUT_S) -> Endpoint:
    """Open one endpoint from a pymavlink connection string (the mock's side)."""
    try:
        if url.startswith(("udpin:", "udp:")):
            host, port = _host_port(url)
            try:
                conn = UdpIn(host, port, client_timeout_s)
            except OSError as err:
                if err.errno == errno.EADDRINUSE:
                    raise EndpointError(f"cannot open endpoint {url!r}: UDP port {port} is already in use on "
                                        f"{host} (another program is bound to it; pick another port)") from None
                raise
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
    except EndpointError:
        raise
    except (OSError, ValueError) as err:
        raise EndpointError(f"cannot open endpoint {url!r}: {err}") from None
    except Exception as err:  # pyserial's SerialException is not an OSError
        raise EndpointError(f"cannot open endpoint {url!r}: {err}") from None
    raise EndpointError(f"unsupported endpoint {url!r} (udpin:HOST:PORT, udpout:HOST:PORT, "
                        "tcpin:HOST:PORT or DEVICE[,BAUD])")
