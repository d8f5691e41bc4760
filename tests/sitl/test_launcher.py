"""The SITL tier's launcher helpers that need no autopilot (tests/support/sitl.py)."""

from __future__ import annotations

import socket

from tests.support.sitl import unix_socket_free


def test_a_stale_px4_command_socket_is_removed_and_a_served_one_kept(tmp_path):
    """PX4 leaves /tmp/px4-sock-N behind when ended: such a file (nobody accepting) frees its
    instance and is removed; a socket someone accepts on keeps the instance taken."""
    stale = tmp_path / "px4-sock-stale"
    s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    s.bind(str(stale))
    s.close()                                   # the file stays, nobody listens
    assert stale.exists() and unix_socket_free(stale) and not stale.exists()
    served = tmp_path / "px4-sock-served"
    with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as srv:
        srv.bind(str(served))
        srv.listen(1)
        assert not unix_socket_free(served) and served.exists()
    assert unix_socket_free(tmp_path / "none")
