"""Bad input gets one line naming the option or the file, exit code 2, and no
traceback (issue 20, items 4 and 6). The commands run in this process
(``companion.cli.main``): a traceback would be an exception here, and nothing
is started that needs cleaning up. Nothing here flies.
"""

from __future__ import annotations

import socket

import pytest

from companion import cli
from companion.runtime.flightlog import CycleCsv

pytestmark = pytest.mark.timeout(60)


def run(capsys, *argv):
    """``amm ARGV`` in this process: (exit code, stderr lines, stdout)."""
    code = cli.main(list(argv))
    out, err = capsys.readouterr()
    return code, [line for line in err.splitlines() if line.strip()], out


def one_line(capsys, *argv) -> str:
    code, err, out = run(capsys, *argv)
    assert code == 2, (code, err)
    assert len(err) == 1 and "Traceback" not in err[0], err
    assert out == ""
    return err[0]


@pytest.fixture
def listener():
    """A UDP socket on 127.0.0.1 that counts what reaches it (nothing may be sent)."""
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    s.setblocking(False)
    yield s
    s.close()


def received(sock) -> int:
    n = 0
    while True:
        try:
            n += len(sock.recv(65536))
        except BlockingIOError:
            return n


# --- item 4: --out that cannot hold the logs --------------------------------------------------

def _outs(tmp_path):
    afile = tmp_path / "afile"
    afile.write_text("not a folder\n")
    return {"a file": str(afile), "under /proc": "/proc/amm-test", "under /sys": "/sys/kernel",
            "/proc itself": "/proc"}


COMMANDS = {
    "fly --sim --lockstep": ["fly", "--sim", "--lockstep", "--mission", "short"],
    "fly --sim": ["fly", "--sim", "--mission", "short"],
    "fly --connect": ["fly", "--mission", "short", "--connect"],       # + the listener's URL
    "simulate": ["simulate", "--duration", "1"],
    "sweep": ["sweep", "smoke"],
}


@pytest.mark.parametrize("where", ["a file", "under /proc", "under /sys", "/proc itself"])
@pytest.mark.parametrize("command", list(COMMANDS))
def test_out_that_is_a_file_or_under_proc_or_sys_is_one_line_and_exit_2(capsys, tmp_path, listener,
                                                                       command, where):
    argv = list(COMMANDS[command])
    if command == "fly --connect":
        argv.append(f"udpout:127.0.0.1:{listener.getsockname()[1]}")
    out = _outs(tmp_path)[where]
    line = one_line(capsys, *argv, "--out", out)
    assert f"--out {out}" in line, line
    assert received(listener) == 0                       # nothing was sent


def test_serve_out_that_is_a_file_is_one_line_and_exit_2(capsys, tmp_path, listener):
    out = _outs(tmp_path)["a file"]
    line = one_line(capsys, "serve", "--config", "missions/short.toml", "--connect",
                    f"udpout:127.0.0.1:{listener.getsockname()[1]}", "--out", out)
    assert f"--out {out}" in line and received(listener) == 0


# --- item 4: a mission that is not UTF-8 --------------------------------------------------------

@pytest.mark.parametrize("command", ["fly", "simulate", "serve"])
def test_mission_toml_that_is_not_utf8_is_one_line_naming_the_file_and_exit_2(capsys, tmp_path, listener,
                                                                              command):
    bad = tmp_path / "latin1.toml"
    bad.write_bytes('base = "missions/short.toml"\n# caf\xe9 au lait\n'.encode("latin-1"))
    url = f"udpout:127.0.0.1:{listener.getsockname()[1]}"
    argv = {"fly": ["fly", "--mission", str(bad), "--connect", url, "--out", str(tmp_path / "o")],
            "simulate": ["simulate", "--config", str(bad), "--out", str(tmp_path / "o")],
            "serve": ["serve", "--config", str(bad), "--connect", url]}[command]
    line = one_line(capsys, *argv)
    assert str(bad) in line and "UTF-8" in line, line
    assert received(listener) == 0


# --- item 4: amm view ----------------------------------------------------------------------------

def _run_dir(tmp_path, rows=50):
    run = tmp_path / "run"
    run.mkdir()
    csv = CycleCsv(run / "cycles.csv")
    for k in range(rows):
        csv.row(k * 0.02, "track", (0.0, 0.2, 3.0), (0.01, 0.2, 3.0), (-0.01, 0.0, 0.0), (0.1,) * 7,
                (0.0, -0.5, 1.2), False, 0.02, "track")
    csv.close()
    return run


def test_view_port_out_of_range_is_one_line_and_exit_2(capsys, tmp_path):
    run = _run_dir(tmp_path)
    line = one_line(capsys, "view", str(run), "--port", "70000")
    assert "--port 70000" in line, line


@pytest.mark.parametrize("garbage", [b"\xc3\x28\xff\xfe" * 300,                      # not text
                                     b"hello,world\n1,2\n3,4\n",                      # not a cycle log
                                     None])                                           # a bad middle row
def test_view_of_a_garbage_cycles_csv_is_one_line_naming_the_file_and_exit_2(capsys, tmp_path, garbage):
    run = _run_dir(tmp_path)
    path = run / "cycles.csv"
    if garbage is None:
        lines = path.read_text().splitlines(True)
        lines[10] = "0.2,track,oops,not,a,number\r\n"
        path.write_text("".join(lines))
    else:
        path.write_bytes(garbage)
    line = one_line(capsys, "view", str(run), "--port", "0")
    assert str(path) in line, line


def test_view_of_a_truncated_cycles_csv_replays_the_complete_rows(tmp_path):
    """A crash leaves cycles.csv cut inside its last row (the flush policy): the replay
    shows every complete row and leaves the torn one out."""
    from companion.settings.config import load_config
    from companion.view import replay
    run = _run_dir(tmp_path, rows=50)
    path = run / "cycles.csv"
    text = path.read_bytes()
    path.write_bytes(text[:len(text) - 40])              # inside the last row
    frames = replay.load(run, load_config("missions/short.toml"))["frames"]
    assert len(frames) == 49


# --- item 6: options that were accepted silently ---------------------------------------------

@pytest.mark.parametrize("speedup", ["1e6", "101", "inf"])
def test_speedup_beyond_the_bound_is_refused_naming_the_bound(capsys, tmp_path, listener, speedup):
    url = f"udpout:127.0.0.1:{listener.getsockname()[1]}"
    for argv in (["fly", "--connect", url, "--mission", "short", "--out", str(tmp_path / "o")],
                 ["serve", "--config", "missions/short.toml", "--connect", url]):
        line = one_line(capsys, *argv, "--speedup", speedup)
        assert "--speedup" in line and "100" in line, line
    assert received(listener) == 0


def test_lockstep_with_view_is_refused(capsys, tmp_path):
    line = one_line(capsys, "fly", "--sim", "--lockstep", "--mission", "short", "--view", "0",
                    "--out", str(tmp_path / "o"))
    assert "--lockstep" in line and "--view" in line and "amm view" in line, line
    assert not (tmp_path / "o").exists()                 # refused before anything ran
