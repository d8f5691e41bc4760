"""Where a link goes: a pymavlink connection string, parsed and checked (no I/O)."""

from __future__ import annotations

from dataclasses import dataclass


class LinkConfigError(ValueError):
    """The connection string cannot be used."""


class LinkClosedError(RuntimeError):
    """The link was closed by us and then used."""


@dataclass(frozen=True)
class Endpoint:
    kind: str                    # udpin, udpout, udp, tcp, tcpin, serial
    address: str                 # host:port or device path
    baud: int | None             # serial only

    @property
    def url(self) -> str:
        return self.address if self.kind == "serial" else f"{self.kind}:{self.address}"

    @property
    def reconnects(self) -> bool:
        return self.kind in ("tcp", "serial")


def parse_url(url: str, default_baud: int = 57600) -> Endpoint:
    """Split a pymavlink connection string; raise LinkConfigError if unusable."""
    url = url.strip()
    for kind in ("udpin", "udpout", "udp", "tcpin", "tcp"):
        if url.startswith(kind + ":"):
            address = url[len(kind) + 1:]
            host, sep, port = address.rpartition(":")
            if not sep or not host or not port.isdigit() or not 0 <= int(port) <= 65535:
                raise LinkConfigError(f"{url!r}: expected {kind}:HOST:PORT")
            return Endpoint(kind, address, None)
    if ":" in url.split(",")[0]:
        raise LinkConfigError(f"{url!r}: unknown connection type "
                              "(udpin:, udpout:, udp:, tcp:, tcpin: or a serial device)")
    device, sep, baud = url.partition(",")
    if not device:
        raise LinkConfigError(f"{url!r}: empty device")
    if sep:
        if not baud.isdigit() or int(baud) <= 0:
            raise LinkConfigError(f"{url!r}: baud must be a positive integer")
        return Endpoint("serial", device, int(baud))
    return Endpoint("serial", device, default_baud)


