"""The measured column of docs/safety.md's probe table (issue 20): each probe as a command.

    PYTHONPATH=. python tests/reliability/probes.py mock-cpu | view-hold | idle-logs | no-autopilot

Each starts the programs it measures as child processes on 127.0.0.1 (ports 15911-15960),
prints one line and stops them. ``ROOT=DIR`` measures another checkout of the project
(e.g. ``git archive e71ab68 | tar -x -C /tmp/old``: the figures before the fixes). Not a
test (nothing asserted); minutes of wall time, so not part of the suite.
"""

from __future__ import annotations

import os
import resource
import socket
import subprocess
import sys
import tempfile
import threading
import time
import urllib.request
from pathlib import Path

HERE = Path(__file__).resolve().parents[2]
ROOT = os.environ.get("ROOT", str(HERE))
TICK = os.sysconf("SC_CLK_TCK")


def amm(*args, limit_fds: int | None = None, **kw) -> subprocess.Popen:
    def pre():
        if limit_fds:
            resource.setrlimit(resource.RLIMIT_NOFILE, (limit_fds, limit_fds))
    return subprocess.Popen([sys.executable, "-m", "companion", *args], cwd=ROOT, preexec_fn=pre,
                            env=dict(os.environ, PYTHONPATH=ROOT), **kw)


def cpu_s(pid: int) -> float:
    f = open(f"/proc/{pid}/stat").read().split(")")[1].split()
    return (int(f[11]) + int(f[12])) / TICK


def mock_cpu(port: int = 15911) -> str:
    """amm sitl's CPU share: one client streaming at 50 Hz, then 1000 source ports write once."""
    from pymavlink.dialects.v20 import ardupilotmega as M
    p = amm("sitl", "--endpoint", f"udpin:127.0.0.1:{port}", stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    mav = M.MAVLink(None, 255, 190)
    frame = M.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3).pack(mav)
    live = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    time.sleep(3)
    for msg_id in (32, 30):      # LOCAL_POSITION_NED and ATTITUDE at 50 Hz, as the companion asks
        live.sendto(M.MAVLink_command_long_message(1, 1, 511, 0, msg_id, 20000, 0, 0, 0, 0, 0).pack(mav),
                    ("127.0.0.1", port))
    stop = threading.Event()

    def keep_live():
        while not stop.wait(0.1):
            live.sendto(frame, ("127.0.0.1", port))
    threading.Thread(target=keep_live, daemon=True).start()

    def share(secs):
        c0, t0 = cpu_s(p.pid), time.monotonic()
        time.sleep(secs)
        return 100 * (cpu_s(p.pid) - c0) / (time.monotonic() - t0)
    try:
        base = share(8)
        socks = []
        for k in range(1000):
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            s.sendto(frame, ("127.0.0.1", port))
            socks.append(s)
            if k % 100 == 99:
                time.sleep(0.05)
        after = share(5)
        for s in socks:
            s.close()
        time.sleep(7)            # past the mock's CLIENT_TIMEOUT_S (10 s) since they wrote
        later = share(8)
    finally:
        stop.set()
        p.terminate()
        p.wait(10)
    return (f"amm sitl CPU: {base:.1f} % with 1 client; {after:.1f} % in the 5 s after 1000 source ports "
            f"wrote; {later:.1f} % 12-20 s after")


def view_hold(port: int = 15941) -> str:
    """amm view RUN with 1100 idle connections held for 60 s, under a 1024-descriptor limit."""
    run = Path(tempfile.mkdtemp(prefix="amm-probe-"))
    subprocess.run([sys.executable, "-m", "companion", "fly", "--sim", "--lockstep", "--mission", "short",
                    "--plots", "no", "--out", str(run)], cwd=ROOT, env=dict(os.environ, PYTHONPATH=ROOT),
                   capture_output=True, timeout=300)
    p = amm("view", str(run), "--port", str(port), "--mission", "short", limit_fds=1024,
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    time.sleep(5)
    held, lock = [], threading.Lock()

    def one():
        try:
            s = socket.create_connection(("127.0.0.1", port), timeout=120)
            with lock:
                held.append(s)
        except OSError:
            pass
    for _ in range(1100):
        threading.Thread(target=one, daemon=True).start()
    most, end = 0, time.monotonic() + 60
    while time.monotonic() < end:
        most = max(most, len(os.listdir(f"/proc/{p.pid}/fd")))
        time.sleep(0.5)
    try:
        status = urllib.request.urlopen(f"http://127.0.0.1:{port}/", timeout=10).status
    except Exception as err:            # noqa: BLE001 - what happened is the figure
        status = repr(err)[:80]
    p.terminate()
    p.wait(20)
    for s in held:
        s.close()
    return f"amm view: {len(held)} of 1100 connected; at most {most} descriptors in 60 s; GET / then: {status}"


def idle_logs(port: int = 0) -> str:
    """amm serve idle against the mock (1x, in this process) with --out: how fast its logs grow."""
    sys.path.insert(0, str(HERE))
    from sitl_mock import MockServer
    from tests.support.mockhelpers import fast_config
    out = Path(tempfile.mkdtemp(prefix="amm-probe-"))
    srv = MockServer(["udpin:127.0.0.1:0"], fast_config(), speedup=1.0).start()
    p = amm("serve", "--config", "missions/short.toml", "--connect", f"udpout:127.0.0.1:{srv.port}",
            "--out", str(out), stderr=subprocess.DEVNULL)

    def sizes():
        run = next(d for d in out.iterdir() if d.is_dir())
        return (run / "cycles.csv").stat().st_size, (run / "flight.tlog").stat().st_size
    try:
        time.sleep(20)                  # connected, set up, idle
        (c0, t0), w0 = sizes(), time.monotonic()
        time.sleep(40)
        (c1, t1), w1 = sizes(), time.monotonic()
    finally:
        p.terminate()
        p.wait(20)
        srv.stop()
    dt = w1 - w0
    return (f"amm serve idle: cycles.csv {(c1 - c0) / dt / 1e3:.2f} kB/s, flight.tlog {(t1 - t0) / dt / 1e3:.2f} "
            f"kB/s ({((c1 - c0) + (t1 - t0)) / dt * 86400 / 1e6:.0f} MB a day)")


def no_autopilot(port: int = 15921) -> str:
    """amm serve with nothing on its link for 30 s (failsafe.healthy_timeout_s = 5): its stderr lines."""
    cfg = Path(tempfile.mkdtemp(prefix="amm-probe-")) / "ht5.toml"
    cfg.write_text('base = "missions/short.toml"\n[failsafe]\nhealthy_timeout_s = 5.0\n')
    p = amm("serve", "--config", str(cfg), "--connect", f"udpout:127.0.0.1:{port}", stderr=subprocess.PIPE,
            text=True)
    time.sleep(30)
    p.terminate()
    lines = p.communicate(timeout=20)[1].splitlines()
    return f"amm serve, no autopilot, 30 s: {len(lines)} lines on stderr (the last: {lines[-1] if lines else ''})"


PROBES = {"mock-cpu": mock_cpu, "view-hold": view_hold, "idle-logs": idle_logs, "no-autopilot": no_autopilot}

if __name__ == "__main__":
    for name in sys.argv[1:] or list(PROBES):
        print(f"{name}: {PROBES[name]()}", flush=True)
