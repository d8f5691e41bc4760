"""Fixtures for the companion tests. Sockets only on 127.0.0.1."""

from __future__ import annotations

import socket

import pytest

from companion.clock import ManualClock
from companion.flight_config import ServoConfig


@pytest.fixture
def clock():
    return ManualClock()


@pytest.fixture
def servo_cfg():
    return ServoConfig()


@pytest.fixture
def free_udp_port():
    """A UDP port on 127.0.0.1 that was free a moment ago (bound to port 0)."""
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port
