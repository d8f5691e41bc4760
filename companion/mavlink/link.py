"""The MAVLink link: pymavlink connections, non-blocking I/O, counted bytes.

The connection strings are those users know from MAVProxy
(``udpin:0.0.0.0:14550``, ``udpout:``, ``udp:``, ``tcp:127.0.0.1:5760``,
``tcpin:``, ``/dev/ttyUSB0,57600``). pymavlink's ``mavutil`` opens serial
ports and ``tcpin``; UDP and ``tcp`` sockets are our own
(:mod:`companion.mavlink.sockets`: a connected ``udpout`` hears only its
peer, ``udpin`` binds exclusively and is locked to the autopilot's address,
:mod:`companion.mavlink.peer`; ``tcp`` connects without blocking). We do
the reading, writing and parsing ourselves because the loop needs what
mavutil hides:

* reads never block and return everything waiting (``drain``), parsed in
  chunks with ``parse_buffer``;
* every byte written is counted, and a failed write is counted rather than
  silently dropped (``mavudp.write`` swallows errors);
* a broken TCP or serial link is noticed (EOF, EPIPE, a vanished device)
  and reopened at most once per ``reconnect_interval_s`` without blocking
  the loop for longer than one connect attempt;
* closing delivers what was written (TCP: half-close and read until the
  peer's EOF, so no reset loses the last setpoint; serial: flush);
* nothing is printed on stdout (``amm fly --json`` owns stdout);
* on UDP a datagram is parsed on its own: a truncated frame at its end is
  dropped and counted, never completed with the next datagram's bytes (a
  stray start byte would otherwise swallow up to 280 bytes of good frames).

The protocol is MAVLink 2, set explicitly: our own ``MAVLink`` object of
the ``v20`` ardupilotmega dialect encodes and parses, whatever mavutil's
process-wide dialect happens to be.

Errors: :class:`LinkConfigError` - the connection string is wrong (the
user's fault); a link that broke is a state (``up`` False), not an
exception; :class:`LinkClosedError` - we closed it and then used it.
"""

from __future__ import annotations

import errno
import select
import socket
import time
from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from companion.mavlink import sockets
from companion.mavlink.sockets import BIND_ERRORS, check_listen  # noqa: F401 (re-exported)
from companion.mavlink.endpoint import Endpoint, LinkClosedError, LinkConfigError, parse_url  # noqa: F401
from companion.mavlink.lean import mavutil as _mavutil
from companion.mavlink.peer import PeerLock


CHUNK = 4096
TCP_FIRST_WAIT_S = 0.05  # open() waits this long (wall) for a tcp connection before leaving it pending

LINGER_S = 0.5          # at close: wait this long (wall) for the peer to take our last bytes


def end_of_datagram(mav) -> bool:
    """Drop a partial frame left in ``mav``'s parser; True if there was one."""
    if mav.buf_len() == 0:
        return False
    mav.buf = bytearray()
    mav.buf_index = 0
    mav.expected_length = mavlink.HEADER_LEN_V1 + 2
    mav.have_prefix_error = False
    return True


def decode(link, data: bytes, now: float, datagram: bool) -> list:
    """Parse received bytes into ``(msg, now)`` pairs, counting and logging.

    ``link`` has ``mav``, ``stats``, ``tlog`` and ``clock`` (the socket link and
    the lockstep link alike). A frame refused for its signature is counted
    apart from a corrupt one; a datagram is parsed on its own, so a partial
    frame at its end is dropped and counted rather than swallowing the next.
    """
    stats, tlog = link.stats, link.tlog
    stats.bytes_received += len(data)
    out = []
    for msg in link.mav.parse_buffer(data) or ():
        if msg.get_type() == "BAD_DATA":
            if getattr(msg, "reason", "") == "Invalid signature":
                stats.unsigned_rejected += 1
            else:
                stats.bad_frames += 1
            continue
        stats.msgs_received += 1
        if tlog is not None:
            tlog.write(link.clock.unix_time(now), msg.get_msgbuf())
        out.append((msg, now))
    if datagram and end_of_datagram(link.mav):
        stats.bad_frames += 1
    return out


def deliver(link, linger_s: float) -> None:
    """Before closing ``link``: the last setpoints must reach the autopilot. A TCP
    socket closed with unread data makes the kernel send a reset, and a peer may
    drop what it had not read yet: so half-close (FIN after our data), read what
    still comes (logged) until the peer's EOF or ``linger_s`` of wall time. A
    serial port is flushed (waits until written out); UDP sends each datagram at once."""
    kind, conn = link.endpoint.kind, link.conn
    if kind == "serial":
        conn.port.flush()
        return
    sock = conn.port if kind in ("tcp", "tcpin") else None
    if sock is None:
        return
    sock.shutdown(socket.SHUT_WR)
    deadline = time.monotonic() + linger_s
    while (left := deadline - time.monotonic()) > 0:
        if not select.select([sock], [], [], left)[0]:
            break
        try:
            data = sock.recv(CHUNK)
        except BlockingIOError:
            continue
        if not data:
            break                        # the peer's EOF: everything was delivered
        decode(link, data, link.clock.now(), False)


def open_conn(link, ep: Endpoint):
    """The connection of ``ep`` (not tcp: :class:`sockets.TcpClient`, polled by the link)."""
    host, _sep, port = ep.address.rpartition(":")
    if ep.kind in ("udpin", "udp"):
        return sockets.UdpIn(host.strip("[]"), int(port))
    if ep.kind == "udpout":
        return sockets.UdpOut(host.strip("[]"), int(port))
    mavutil = _mavutil()
    kwargs = dict(source_system=link.mav.srcSystem, source_component=link.mav.srcComponent)
    if ep.kind == "serial":
        return mavutil.mavlink_connection(ep.address, baud=ep.baud, **kwargs)
    return mavutil.mavlink_connection(ep.url, **kwargs)


def read_chunk(link) -> tuple[bytes, object]:
    """The next datagram or chunk waiting (b"" when none) and, on udpin, who sent it."""
    kind, conn = link.endpoint.kind, link.conn
    if kind in ("udpin", "udp"):
        return conn.recvfrom()
    if kind == "udpout":
        refused = conn.refused
        data = conn.recv()
        if conn.refused != refused:
            link.last_error = f"nothing listens on {link.endpoint.address} (ICMP port unreachable)"
        elif data and link.last_error:
            link.last_error = ""
        return data, None
    if kind == "tcpin":
        data = conn.recv(CHUNK)       # non-blocking, "" when nothing waits
        return (data.encode() if isinstance(data, str) else bytes(data)), None
    if kind == "tcp":
        try:
            data = conn.port.recv(CHUNK)
        except BlockingIOError:
            return b"", None
        if not data:
            raise ConnectionResetError(errno.ECONNRESET, "EOF from peer")
        return data, None
    return bytes(conn.port.read(CHUNK)), None  # serial, timeout=0


def write(link, buf: bytes) -> int:
    """Write one frame on ``link``'s connection; the bytes written."""
    kind, conn = link.endpoint.kind, link.conn
    if kind in ("udpin", "udp"):        # the locked autopilot, or every client heard lately
        sent = 0
        for addr in link.peer.destinations(conn):
            sent = conn.send_to(buf, addr)
        return sent
    if kind == "udpout":
        return conn.send(buf)
    if kind == "tcp":
        return conn.port.send(buf)
    if kind == "tcpin":
        conn.write(buf)
        return len(buf)
    return conn.port.write(buf) or 0


@dataclass
class LinkStats:
    bytes_sent: int = 0
    msgs_sent: int = 0
    bytes_received: int = 0
    msgs_received: int = 0
    bad_frames: int = 0           # CRC errors, garbage, truncated frames
    unsigned_rejected: int = 0    # signing on: unsigned (outside the policy), wrong key, replayed
    send_failures: int = 0
    opens: int = 0
    drops: int = 0
    other_address: int = 0        # udpin: datagrams from an address other than the locked autopilot's


class Link:
    """One MAVLink connection, polled by the loop.

    ``clock`` is the process clock (``now()`` and ``unix_time(t)``, as
    :mod:`companion.runtime.clock`'s clocks have).
    """

    def __init__(self, endpoint: Endpoint, clock, *, source_system: int = 1,
                 source_component: int = 191, reconnect_interval_s: float = 1.0,
                 tlog=None, signing=None, peer_switch_s: float = 3.5) -> None:
        self.endpoint = endpoint
        self.clock = clock
        self.reconnect_interval_s = reconnect_interval_s
        self.tlog = tlog
        self.stats = LinkStats()
        self.mav = mavlink.MAVLink(None, srcSystem=source_system, srcComponent=source_component)
        self.mav.robust_parsing = True
        self.signing = signing           # companion.mavlink.signing.SigningSession or None
        if signing is not None:
            signing.attach(self.mav)
        self.conn = None
        self.last_error = ""
        self.notices: list[str] = []
        self.peer = PeerLock(peer_switch_s)   # udpin: the autopilot's address (companion/mavlink/peer.py)
        self._pending = None                  # tcp: a connection on its way (sockets.TcpClient)
        self._failed = ""                     # tcp: why the last attempt failed
        self._closed = False
        self._last_open_try = -1e18

    # --- lifecycle ---------------------------------------------------------

    @property
    def up(self) -> bool:
        return self.conn is not None

    def open(self) -> bool:
        """Try to open now (one attempt); False and ``last_error`` if it failed (or, on tcp, is
        still connecting: :meth:`poll_reconnect` finishes it). A listening port that is taken
        or cannot be bound is the user's error: LinkConfigError (on the first open only)."""
        return self._open(strict=True)

    def _open(self, strict: bool) -> bool:
        if self._closed:
            raise LinkClosedError("link closed")
        self._last_open_try = self.clock.now()
        ep = self.endpoint
        try:
            if ep.kind == "tcp":
                return self._start_tcp(TCP_FIRST_WAIT_S if strict else 0.0)
            conn = open_conn(self, ep)
        except OSError as err:
            if strict and ep.kind in ("udpin", "udp", "tcpin") and err.errno in BIND_ERRORS:
                raise LinkConfigError(f"{ep.url}: cannot listen there: {BIND_ERRORS[err.errno]}") from None
            self.last_error = f"cannot open {ep.url}: {err}"
            return False
        except (ValueError, Exception) as err:  # serial.SerialException is an OSError subclass
            self.last_error = f"cannot open {ep.url}: {err}"
            return False
        self._opened(conn)
        return True

    def _opened(self, conn) -> None:
        self.conn = conn
        self.stats.opens += 1
        self.last_error = ""

    def _start_tcp(self, wait_s: float) -> bool:
        """Start connecting without blocking (the first open waits ``wait_s``: loopback is up at once)."""
        host, _sep, port = self.endpoint.address.rpartition(":")
        self._pending = sockets.TcpClient(host.strip("[]"), int(port))
        return self._poll_tcp(wait_s)

    def _poll_tcp(self, wait_s: float = 0.0) -> bool:
        pending = self._pending
        state = pending.poll(wait_s)
        if state is None:
            self.last_error = self._failed or f"connecting to {self.endpoint.url}: no answer yet"
            return False
        self._pending = None
        if state:
            self._failed = ""
            self._opened(pending)
            return True
        pending.close()
        # kept while the next attempts wait for an answer: what went wrong the last time
        self.last_error = self._failed = (f"cannot open {self.endpoint.url}: {pending.error}; retrying every "
                                          f"{self.reconnect_interval_s:g} s")
        self._last_open_try = self.clock.now()
        return False

    def _drop(self, why: str) -> None:
        self.last_error = why
        self.stats.drops += 1
        try:
            self.conn.close()
        except Exception:
            pass
        self.conn = None
        self._last_open_try = self.clock.now()   # wait an interval before reopening

    def poll_reconnect(self) -> None:
        """Reopen a dropped link, at most once per ``reconnect_interval_s`` (clock time);
        a tcp connection on its way is checked without waiting."""
        if self._pending is not None:
            self._poll_tcp()
        elif self.conn is None and not self._closed and \
                self.clock.now() - self._last_open_try >= self.reconnect_interval_s:
            self._open(strict=False)

    def close(self, linger_s: float = LINGER_S) -> None:
        """Close, delivering what was written first (:func:`deliver`)."""
        if self.signing is not None and not self._closed:
            self.signing.close()
        if self._pending is not None:
            self._pending.close()
            self._pending = None
        if self.conn is not None:
            try:
                deliver(self, linger_s)
            except (OSError, Exception):
                pass
            try:
                self.conn.close()
            except Exception:
                pass
        self.conn = None
        self._closed = True

    def set_source_system(self, sysid: int) -> None:
        """We speak as the vehicle's system id (component 191)."""
        self.mav.srcSystem = sysid

    # --- receive ------------------------------------------------------------

    def drain(self, max_bytes: int = 1 << 16) -> list:
        """Every complete message waiting now, as (msg, clock time) pairs."""
        self.poll_reconnect()
        if self.signing is not None:
            now = self.clock.now()
            self.signing.tick(self.clock.unix_time(now), now)
        out = []
        got = 0
        datagram = self.endpoint.kind in ("udpin", "udpout", "udp")
        while self.conn is not None and got < max_bytes:
            try:
                data, addr = read_chunk(self)
            except (OSError, Exception) as err:
                if self.endpoint.reconnects:
                    self._drop(f"{self.endpoint.url} broke: {err}")
                break
            if not data:
                break
            got += len(data)
            if addr is not None:
                out += self.peer.take(self, data, addr, self.clock.now(), decode)
            else:
                out += decode(self, data, self.clock.now(), datagram)
        return out

    def lock_peer(self, target: tuple[int, int]) -> None:
        """udpin: from now on only the address ``target``'s heartbeat came from is heard
        (:class:`companion.mavlink.peer.PeerLock`); a no-op on other links."""
        self.peer.lock(self, target, self.clock.now())

    def take_notices(self) -> list[str]:
        """What the link has to say (the peer lock and its switches), once each."""
        out, self.notices = self.notices, []
        return out

    # --- send ---------------------------------------------------------------

    def send(self, msg) -> bool:
        """Pack and write one message; True if it went onto the wire whole."""
        if self._closed:
            raise LinkClosedError("link closed")
        buf = msg.pack(self.mav)
        self.mav.seq = (self.mav.seq + 1) % 256
        if self.conn is None:
            self.stats.send_failures += 1
            return False
        try:
            n = write(self, buf)
        except (OSError, Exception) as err:
            self.stats.send_failures += 1
            if self.endpoint.reconnects:
                self._drop(f"{self.endpoint.url} broke: {err}")
            return False
        if n != len(buf):
            self.stats.send_failures += 1
            return False
        self.stats.bytes_sent += n
        self.stats.msgs_sent += 1
        if self.tlog is not None:
            self.tlog.write(self.clock.unix_time(self.clock.now()), buf)
        return True
