"""udpin: which address the autopilot talks from, and the rule for a switch (issue 20, item 3).

A udpin link listens on a port that anybody on the machine or the network can
write to. Until the autopilot is known every datagram is heard (that is how it
is found) and answered; then the link is *locked*:

* the lock: the address the autopilot's first heartbeat came from (the one the
  flight step bound: its system and component), taken when the step addresses
  it (``Link.lock_peer``). From then on datagrams from any other address are
  dropped unread and counted (``other_address``), and we send to that address only.
* the switch: a datagram from another address is read only once the locked
  address has been silent for ``link.peer_switch_s`` (clock time); if it holds
  a heartbeat of the same system and component, that address becomes the lock
  (an autopilot restarted on a new source port, a router that moved). Both the
  lock and every switch are logged. So while the autopilot talks, nobody else
  is heard; a forger must wait for it to be silent, by which time the
  companion has already stopped (telemetry loss) and must pass the signature
  when signing is on.

What the lock cannot stop (an unsigned link still trusts whoever sends from
the autopilot's address) is in docs/security.md.
"""

from __future__ import annotations


def fmt(addr) -> str:
    host, port = addr[0], addr[1]
    return f"[{host}]:{port}" if ":" in host else f"{host}:{port}"


class PeerLock:
    def __init__(self, switch_s: float = 3.5) -> None:
        self.switch_s = switch_s
        self.addr = None                 # the locked address, None before the autopilot is known
        self.ident: tuple | None = None  # (sysid, compid) of the autopilot
        self.heard_t = 0.0               # when the locked address last sent anything (clock)
        self.heartbeats: dict = {}       # before the lock: (sysid, compid) -> address of its last heartbeat
        self.switches = 0

    def take(self, link, data: bytes, addr, now: float, decode) -> list:
        """The messages of one datagram from ``addr`` that the link may deliver
        (``decode``: :func:`companion.mavlink.link.decode`)."""
        if self.addr is None or addr == self.addr:
            msgs = decode(link, data, now, True)
            if self.addr is None:
                for m, _t in msgs:
                    if m.get_type() == "HEARTBEAT":
                        self.heartbeats[(m.get_srcSystem(), m.get_srcComponent())] = addr
                        if len(self.heartbeats) > 64:                  # bounded: a flood of ids
                            self.heartbeats.pop(next(iter(self.heartbeats)))
            else:
                self.heard_t = now
            return msgs
        if now - self.heard_t < self.switch_s:
            link.stats.other_address += 1
            return []
        msgs = decode(link, data, now, True)
        if any(m.get_type() == "HEARTBEAT" and (m.get_srcSystem(), m.get_srcComponent()) == self.ident
               for m, _t in msgs):
            link.notices.append(f"{link.endpoint.url}: the autopilot {self.ident[0]}/{self.ident[1]} now talks "
                                f"from {fmt(addr)} ({fmt(self.addr)} silent for {now - self.heard_t:.1f} s)")
            self.addr, self.heard_t = addr, now
            self.switches += 1
            return msgs
        link.stats.other_address += 1
        return []

    def lock(self, link, target: tuple, now: float) -> None:
        if link.endpoint.kind not in ("udpin", "udp") or self.addr is not None:
            return
        addr = self.heartbeats.get(tuple(target))
        if addr is None:
            return
        self.addr, self.ident, self.heard_t = addr, tuple(target), now
        self.heartbeats.clear()
        link.notices.append(f"{link.endpoint.url}: listening to the autopilot {target[0]}/{target[1]} at "
                            f"{fmt(addr)} only; another address is taken only after {self.switch_s:g} s of "
                            f"silence from it, for a heartbeat of the same system and component")

    def destinations(self, conn) -> list:
        """Where a frame goes: the locked address, or every client heard lately."""
        return [self.addr] if self.addr is not None else conn.live_clients()
