"""Helpers of the security tests: key files, signed mocks, UDP peers. 127.0.0.1 only.

Not a conftest.py (see tests/support/helpers.py): test modules import
the fixtures they use from here. Every socket, thread and process made
here is closed by its fixture, and every wait is bounded.
"""

from __future__ import annotations

import math
import os
import socket
import time

import pytest
from pymavlink.dialects.v20 import ardupilotmega as M

KEY = bytes(range(7, 39))
WRONG_KEY = bytes(32)


def signing_ticks(unix_s: float) -> int:
    """A MAVLink signing timestamp: 10 us ticks since 2015-01-01 UTC (the protocol's definition)."""
    return int((unix_s - 1420070400) * 100_000)


def write_key(path, data: bytes = KEY, mode: int = 0o600):
    path.write_bytes(data)
    os.chmod(path, mode)
    return path


def fast_mock_config(profile: str = "ardupilot", **autopilot):
    from tests.support.mockhelpers import fast_config
    return fast_config(profile, **autopilot)


@pytest.fixture
def signed_mock():
    """signed_mock(profile, key=KEY, speedup=10) -> a started MockServer on udpin:127.0.0.1:0."""
    from sitl_mock import MockServer
    made = []

    def start(profile="ardupilot", key=KEY, speedup=10.0):
        srv = MockServer(["udpin:127.0.0.1:0"], fast_mock_config(profile), speedup=speedup,
                         signing_key=key).start()
        made.append(srv)
        return srv

    yield start
    for srv in made:
        srv.stop()


class UdpPeer:
    """A MAVLink peer on its own UDP socket (127.0.0.1, port 0): another process's view.

    ``key`` None sends unsigned; otherwise frames are signed with ``key``
    (right or wrong) starting at ``timestamp`` (default: now).
    """

    def __init__(self, port: int, sysid: int = 255, compid: int = 190, key: bytes | None = None,
                 timestamp: int | None = None, link_id: int = 0, via: socket.socket | None = None) -> None:
        # ``via``: send from that socket (another program's, e.g. the mock's: a forger who
        # sends from the autopilot's own address, or a router that forwards other systems)
        self.own = via is None
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM) if via is None else via
        if via is None:
            self.sock.bind(("127.0.0.1", 0))
            self.sock.setblocking(False)
        self.dest = ("127.0.0.1", port)
        self.mav = M.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        self.mav.robust_parsing = True
        if key is not None:                  # pymavlink's own signing, no project code
            sg = self.mav.signing
            sg.secret_key, sg.sign_outgoing, sg.link_id = key, True, link_id
            sg.timestamp = timestamp if timestamp is not None else signing_ticks(time.time())
            sg.allow_unsigned_callback = lambda _mav, msg_id: msg_id == M.MAVLINK_MSG_ID_RADIO_STATUS
        self.sent: list[bytes] = []

    def frame(self, msg) -> bytes:
        buf = msg.pack(self.mav)
        self.mav.seq = (self.mav.seq + 1) & 0xFF
        return buf

    def send(self, msg) -> bytes:
        buf = self.frame(msg)
        self.send_raw(buf)
        return buf

    def send_raw(self, buf: bytes) -> None:
        self.sent.append(bytes(buf))
        self.sock.sendto(buf, self.dest)

    def recv(self) -> list:
        out = []
        while True:
            try:
                data = self.sock.recv(65535)
            except (BlockingIOError, InterruptedError):
                return out
            except OSError:          # ECONNREFUSED: nobody listening
                return out
            out += [m for m in (self.mav.parse_buffer(data) or []) if m.get_type() != "BAD_DATA"]

    def command(self, target, command: int, *params: float):
        p = list(params) + [0.0] * (7 - len(params))
        return self.send(M.MAVLink_command_long_message(target[0], target[1], command, 0, *p))

    def close(self) -> None:
        if self.own:
            self.sock.close()


def from_the_mock(srv):
    """The mock's own udpin socket: frames sent through it come from the autopilot's address
    (a connected udpout and the udpin lock drop anything from any other address)."""
    return srv.endpoints[0].conn.port


@pytest.fixture
def udp_peer():
    made = []

    def make(*args, **kw):
        made.append(UdpPeer(*args, **kw))
        return made[-1]

    yield make
    for p in made:
        p.close()


def wait_for(cond, timeout_s: float, every_s: float = 0.01, each=None) -> bool:
    """Poll ``cond()`` (wall time, bounded); ``each()`` runs between polls."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if each is not None:
            each()
        if cond():
            return True
        time.sleep(every_s)
    return bool(cond())


def setpoint_msg(target, vel_ned, mask: int = 0x05C7, frame: int = M.MAV_FRAME_LOCAL_NED,
                 yaw_rate: float = 0.0, pos=(0.0, 0.0, 0.0)):
    return M.MAVLink_set_position_target_local_ned_message(
        0, target[0], target[1], frame, mask, *pos, *vel_ned, 0.0, 0.0, 0.0, 0.0, yaw_rate)


def fly_inprocess(cfg, port: int, each=None, *, signing=None, speedup: float = 10.0,
                  until_s: float = 400.0, table=None):
    """The companion (FlightLoop, real Link on udpout:127.0.0.1:port, watched for conflicts,
    a ScaledClock) flown in this thread until done; ``each(runner)`` after every cycle."""
    from companion.runtime import app
    from companion.runtime.clock import ScaledClock
    from companion.mavlink.link import Link, parse_url
    from companion.runtime.loop import FlightLoop
    clock = ScaledClock(speedup)
    raw = Link(parse_url(f"udpout:127.0.0.1:{port}"), clock, signing=signing)
    kw = {} if table is None else {"table": table}
    runner = FlightLoop(cfg, app.make_core(cfg), app.watch_conflicts(cfg, raw), clock, **kw)
    app.report_conflicts_to(runner)
    raw.open()
    try:
        app.run(runner, clock, cfg.rate.control_hz, clock.now() + until_s,
                (lambda r, _s: each(r)) if each is not None else None)
    finally:
        raw.close()
    return runner, raw


FIELD_CHOICES = [math.nan, math.inf, -math.inf, 0.0, -0.0, 1e38, -1e38, 1.0, -1.0]


def random_message(rng, exclude=()):
    """A message of any type of the dialect (but ``exclude``), random and often absurd fields."""
    classes = [c for c in M.mavlink_map.values() if c.msgname not in exclude]
    cls = rng.choice(classes)
    args = []
    for name, ftype in zip(cls.fieldnames, cls.fieldtypes):
        n = cls.array_lengths[cls.ordered_fieldnames.index(name)]
        args.append(_value(rng, ftype, n))
    return cls(*args)


def _value(rng, ftype: str, n: int):
    if ftype == "char":
        return bytes(rng.randrange(256) for _ in range(max(n, 1)))
    if ftype in ("float", "double"):
        def one():
            return rng.choice(FIELD_CHOICES) if rng.random() < 0.5 else rng.uniform(-1e6, 1e6)
    else:
        bits = int("".join(c for c in ftype if c.isdigit()) or 8)
        lo, hi = (0, 2 ** bits - 1) if ftype.startswith("u") else (-2 ** (bits - 1), 2 ** (bits - 1) - 1)

        def one():
            return rng.choice([lo, hi, 0, 1, rng.randint(lo, hi)])
    return [one() for _ in range(n)] if n else one()
