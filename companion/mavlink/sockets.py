"""The UDP and TCP sockets of a link, ours rather than pymavlink's (issue 20).

pymavlink's ``mavudp`` and ``mavtcp`` hide three things a companion must control:

* ``udpout``: mavudp's socket is not connected, so it takes datagrams from any
  sender on the machine or the network. :class:`UdpOut` connects it: the kernel
  delivers only the peer's datagrams (and reports a closed peer port, ICMP port
  unreachable, as ECONNREFUSED, which the link turns into a reason).
* ``udpin`` / ``udp``: mavudp binds with SO_REUSEADDR, so a second program on
  the same port binds too and both run. :class:`UdpIn` binds exclusively (a port
  in use is refused) and remembers its clients with the time they were last
  heard from; which one is the autopilot is the link's business (the lock).
* ``tcp``: mavtcp connects blocking; towards an unreachable host that is the
  kernel's SYN retries, about two minutes during which nothing else runs.
  :class:`TcpClient` connects without blocking and gives up after
  ``timeout_s`` with a reason; the link polls it every cycle.
"""

from __future__ import annotations

import errno
import os
import select
import socket
import time

from companion.mavlink.endpoint import Endpoint, LinkConfigError

CHUNK = 4096
#: A listening endpoint that cannot bind: why, for the one line of a refusal.
BIND_ERRORS = {errno.EADDRINUSE: "the port is already in use (another program is bound to it: a second "
                                 "amm fly or amm sitl, a ground station); pick another port or stop it",
               errno.EADDRNOTAVAIL: "no interface of this machine has that address",
               errno.EACCES: "permission denied (a port below 1024 needs privileges)"}
#: udpin: a client not heard from for this long (wall s) is no longer written to (before the lock).
CLIENT_TIMEOUT_S = 10.0
#: tcp: a connection attempt not answered within this long (wall s) is given up (and retried).
CONNECT_TIMEOUT_S = 5.0


def resolve(host: str, port: int, kind: int) -> tuple:
    """(family, address) of ``host:port`` (an IP literal or a name); OSError if unknown."""
    family, _t, _p, _c, addr = socket.getaddrinfo(host, port, type=kind)[0]
    return family, addr


class UdpOut:
    """A connected UDP socket: it talks to and hears from ``host:port`` only."""

    def __init__(self, host: str, port: int) -> None:
        family, self.peer = resolve(host, port, socket.SOCK_DGRAM)
        self.port = socket.socket(family, socket.SOCK_DGRAM)
        self.port.setblocking(False)
        self.port.connect(self.peer)
        self.refused = 0                 # ICMP port unreachable: nobody listens on the peer's port

    def recv(self) -> bytes:
        try:
            return self.port.recv(65535)
        except (BlockingIOError, InterruptedError):
            return b""
        except ConnectionRefusedError:
            self.refused += 1
            return b""

    def send(self, buf: bytes) -> int:
        try:
            return self.port.send(buf)
        except ConnectionRefusedError:
            self.refused += 1
            raise

    def close(self) -> None:
        self.port.close()


class UdpIn:
    """A UDP socket bound to ``host:port`` without SO_REUSEADDR, with its clients."""

    def __init__(self, host: str, port: int, client_timeout_s: float = CLIENT_TIMEOUT_S) -> None:
        family, addr = resolve(host, port, socket.SOCK_DGRAM)
        self.port = socket.socket(family, socket.SOCK_DGRAM)
        try:
            self.port.bind(addr)
        except OSError:
            self.port.close()
            raise
        self.port.setblocking(False)
        self.client_timeout_s = client_timeout_s
        self.clients: dict = {}          # address -> wall time last heard from

    def recvfrom(self) -> tuple[bytes, tuple | None]:
        try:
            data, addr = self.port.recvfrom(65535)
        except (BlockingIOError, InterruptedError, ConnectionRefusedError):
            return b"", None
        self.clients[addr] = time.monotonic()
        return data, addr

    def live_clients(self) -> list:
        now = time.monotonic()
        for a in [a for a, t in self.clients.items() if now - t > self.client_timeout_s]:
            del self.clients[a]
        return list(self.clients)

    def send_to(self, buf: bytes, addr) -> int:
        return self.port.sendto(buf, addr)

    def close(self) -> None:
        self.port.close()


class TcpClient:
    """A TCP connection being made without blocking: :meth:`poll` until it is up or failed."""

    def __init__(self, host: str, port: int, timeout_s: float = CONNECT_TIMEOUT_S) -> None:
        self.where, self.timeout_s = f"{host}:{port}", timeout_s
        family, self.addr = resolve(host, port, socket.SOCK_STREAM)
        self.port = socket.socket(family, socket.SOCK_STREAM)
        self.port.setblocking(False)
        self.deadline = time.monotonic() + timeout_s
        code = self.port.connect_ex(self.addr)
        self.error = "" if code in (0, errno.EINPROGRESS, errno.EWOULDBLOCK) else os_text(code)

    def poll(self, wait_s: float = 0.0) -> bool | None:
        """True once connected, False when it failed (``error`` says why), None while pending."""
        if self.error:
            return False
        _r, w, _x = select.select([], [self.port], [], max(0.0, wait_s))
        if w:
            code = self.port.getsockopt(socket.SOL_SOCKET, socket.SO_ERROR)
            if code:
                self.error = os_text(code)
                return False
            self.port.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            return True
        if time.monotonic() >= self.deadline:
            self.error = (f"no answer within {self.timeout_s:g} s (the host is unreachable, or a firewall "
                          f"drops the connection)")
            return False
        return None

    def close(self) -> None:
        self.port.close()


def os_text(code: int) -> str:
    """An errno as people read it, with the usual cause of the common ones."""
    why = {errno.ECONNREFUSED: "connection refused (nothing listens on that port)",
           errno.EHOSTUNREACH: "no route to the host (host unreachable)",
           errno.ENETUNREACH: "network unreachable",
           errno.ETIMEDOUT: "connection timed out (the host does not answer)"}.get(code)
    return why or os.strerror(code)


def check_listen(endpoint: Endpoint) -> None:
    """A listening endpoint (udpin, udp, tcpin) whose port cannot be bound: LinkConfigError
    with the reason, before anything else starts (the link binds again, exclusively, at open)."""
    if endpoint.kind not in ("udpin", "udp", "tcpin"):
        return
    host, _sep, port = endpoint.address.rpartition(":")
    kind = socket.SOCK_STREAM if endpoint.kind == "tcpin" else socket.SOCK_DGRAM
    try:
        family, addr = resolve(host.strip("[]"), int(port), kind)
        with socket.socket(family, kind) as probe:
            if kind == socket.SOCK_STREAM:       # a TCP port in TIME_WAIT from our last run is free
                probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            probe.bind(addr)
    except OSError as err:
        why = BIND_ERRORS.get(err.errno, err.strerror or str(err))
        raise LinkConfigError(f"{endpoint.url}: cannot listen there: {why}") from None
