"""A second ``amm sitl`` or ``amm fly`` on a UDP port already bound is refused with one
line and exit code 2, instead of both running (issue 20, item 7). Processes, 127.0.0.1,
port 0; each run is bounded."""

from __future__ import annotations

import socket
import subprocess

import pytest

from tests.support.helpers import proc  # noqa: F401 (fixture)

pytestmark = pytest.mark.timeout(90)


@pytest.fixture
def taken_port():
    """A UDP port on 127.0.0.1 held with SO_REUSEADDR, as pymavlink's mavudp holds one."""
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    s.bind(("127.0.0.1", 0))
    yield s.getsockname()[1]
    s.close()


@pytest.mark.parametrize("command", ["sitl", "fly", "serve"])
def test_a_udp_port_already_bound_is_refused_with_one_line(proc, tmp_path, taken_port, command):
    url = f"udpin:127.0.0.1:{taken_port}"
    argv = {"sitl": ["sitl", "--endpoint", url],
            "fly": ["fly", "--connect", url, "--mission", "short", "--out", str(tmp_path / "o")],
            "serve": ["serve", "--config", "missions/short.toml", "--connect", url]}[command]
    p = proc(argv)
    try:
        rc, _out = p.finish(30)
    except subprocess.TimeoutExpired:
        raise AssertionError(f"amm {command} still running after 30 s: it bound the port too") from None
    lines = [line for line in p.lines if line.strip()]
    assert rc == 2, (rc, lines)
    assert len(lines) == 1 and "already in use" in lines[0] and str(taken_port) in lines[0], lines
