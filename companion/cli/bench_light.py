"""How light ``amm fly`` runs: CPU per cycle and peak memory, for ``amm bench``.

:func:`bench_figures` flies the short mission in real time (50 Hz, no
speed-up) against ``amm sitl``, the mock as a separate process on a UDP
port of 15000-15999, exactly as ``amm fly --connect udpout:127.0.0.1:PORT
--mission short --json`` runs, in a child process of its own. The child's
resource usage comes from ``wait4`` (as ``/usr/bin/time -v`` reads it):
user + system CPU, peak resident set (``ru_maxrss``), and the wall time
from start to exit; the cycles are the flight's own count (its summary's
``overload.cycles``). Everything the process does is counted: start-up,
imports, the flight, the report.

The baseline, measured in the same run just before and after the flight
(the machine is shared, so only the ratio travels): a reference child
process of plain Python that sleeps on the same 50 Hz grid and does a fixed
amount of arithmetic each cycle (:data:`REFERENCE_WORK` multiply-adds),
importing nothing of the project. ``cpu_per_cycle_vs_baseline`` is how many
reference cycles one flight cycle costs; a board 3-4x slower per core
scales both alike.

The floor, measured after them: the least a 50 Hz companion can do with
pymavlink (:data:`_FLOOR`): the same telemetry streams asked of its own
``amm sitl``, drained and parsed each cycle, one setpoint sent, nothing
else (no control, no logs, no supervision). ``cpu_per_cycle_vs_floor`` is
what the flight costs over that (the floor's figure is its loop alone,
the flight's includes its start-up: the ratio is conservative).

With ``quick``, the mock boots in 2 s instead of its ArduCopter-like 27 s
(``--prearm-delay``) and tracks 5 s instead of 15, so the flight is shorter; the
full run flies the mission as it is, and once more with ``--plots yes``
(the plots drawn after the landing: the cost of matplotlib).
"""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import tempfile
import time

#: Multiply-adds of the reference cycle (plain Python floats, no allocation).
REFERENCE_WORK = 1000
PORTS = range(15000, 16000)

_REFERENCE = """
import sys, time
n, work = int(sys.argv[1]), int(sys.argv[2])
t0 = time.monotonic()
x = 0.0
for k in range(1, n + 1):
    delay = t0 + k * 0.02 - time.monotonic()
    if delay > 0.0:
        time.sleep(delay)
    for i in range(work):
        x = x * 0.5 + 1.0
print(n)
"""


#: The floor: the least a 50 Hz MAVLink companion does with pymavlink, nothing of the project
#: imported. It asks ``amm sitl`` for the streams the flight asks for (position, attitude
#: and the simulator's truth at 25 Hz; status, home, servo outputs, the position target
#: slower), and each cycle sleeps to the grid, drains and parses what arrived and sends one
#: velocity setpoint (a heartbeat a second). It reports the CPU of its loop alone (getrusage
#: around the loop; the import of pymavlink not counted), its cycles and messages received.
_FLOOR = """
import json, resource, sys, time
from pymavlink import mavutil
port, n = int(sys.argv[1]), int(sys.argv[2])
m = mavutil.mavlink_connection("udpout:127.0.0.1:%d" % port, source_system=1, source_component=191)
rates = {32: 25, 30: 25, 108: 25, 245: 2, 33: 2, 242: 2, 36: 5, 85: 1}
m.mav.heartbeat_send(18, 8, 0, 0, 4)
for msgid, hz in rates.items():
    m.mav.command_long_send(1, 1, 511, 0, msgid, 1e6 / hz, 0, 0, 0, 0, 0)
t0 = time.monotonic()
while time.monotonic() - t0 < 1.0:          # the streams start
    m.recv_msg() or time.sleep(0.005)
got = 0
r0 = resource.getrusage(resource.RUSAGE_SELF)
t0 = time.monotonic()
for k in range(1, n + 1):
    delay = t0 + k * 0.02 - time.monotonic()
    if delay > 0.0:
        time.sleep(delay)
    while m.recv_msg() is not None:
        got += 1
    m.mav.set_position_target_local_ned_send(0, 1, 1, 1, 0x05C7, 0, 0, 0, 0.0, 0.0, 0.0, 0, 0, 0, 0, 0.0)
    if k % 50 == 0:
        m.mav.heartbeat_send(18, 8, 0, 0, 4)
r1 = resource.getrusage(resource.RUSAGE_SELF)
cpu = r1.ru_utime - r0.ru_utime + r1.ru_stime - r0.ru_stime
wall = time.monotonic() - t0
print(json.dumps({"cpu_s": cpu, "wall_s": wall, "cycles": n, "msgs": got}))
"""


def free_udp_port() -> int:
    """A UDP port of 15000-15999 nobody holds on 127.0.0.1 now (from a pid-dependent start)."""
    start = os.getpid() % len(PORTS)
    for i in range(len(PORTS)):
        port = PORTS[(start + i) % len(PORTS)]
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            s.bind(("127.0.0.1", port))
            return port
        except OSError:
            continue
        finally:
            s.close()
    raise RuntimeError("no free UDP port in 15000-15999")


#: The launcher: runs the measured command as its child and reports what wait4 says of it.
#: It is a bare Python process, so the child's peak RSS is its own: Linux keeps, across
#: exec, the peak of the memory the child was forked from (the bench process holds numpy).
_MEASURE = """
import json, os, subprocess, sys, tempfile, time
cmd, timeout_s = json.loads(sys.argv[1]), float(sys.argv[2])
with tempfile.TemporaryFile() as out:
    t0 = time.monotonic()
    p = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=out, stderr=subprocess.DEVNULL)
    while True:
        pid, status, ru = os.wait4(p.pid, os.WNOHANG)
        if pid:
            break
        if time.monotonic() - t0 > timeout_s:
            p.kill()
            pid, status, ru = os.wait4(p.pid, 0)
            break
        time.sleep(0.05)
    wall = time.monotonic() - t0
    p.returncode = os.waitstatus_to_exitcode(status)
    out.seek(0)
    text = out.read().decode(errors="replace")
print(json.dumps({"stdout": text, "returncode": p.returncode, "wall_s": wall,
                  "cpu_s": ru.ru_utime + ru.ru_stime, "peak_rss_mb": ru.ru_maxrss / 1024.0}))
"""


def measure(cmd: list[str], timeout_s: float) -> dict:
    """Run ``cmd`` as a child of a bare launcher; its stdout, exit code, wall s, CPU s
    (user + system) and peak RSS (MB), as wait4 reports them (``/usr/bin/time -v`` reads the same)."""
    proc = subprocess.run([sys.executable, "-c", _MEASURE, json.dumps(cmd), str(timeout_s)],
                          stdin=subprocess.DEVNULL, capture_output=True, text=True, timeout=timeout_s + 30)
    if proc.returncode != 0:
        raise RuntimeError(f"the measuring launcher failed: {proc.stderr[-500:]}")
    return json.loads(proc.stdout)


def reference(cycles: int) -> dict:
    """The baseline: ``cycles`` cycles of fixed work at 50 Hz in a bare Python child."""
    r = measure([sys.executable, "-c", _REFERENCE, str(cycles), str(REFERENCE_WORK)], cycles * 0.02 + 30)
    return {"cpu_per_cycle_us": r["cpu_s"] / cycles * 1e6, "cpu_fraction_of_core": r["cpu_s"] / r["wall_s"],
            "peak_rss_mb": r["peak_rss_mb"], "cycles": cycles}


def _sitl(port: int, quick: bool) -> subprocess.Popen:
    cmd = [sys.executable, "-m", "companion", "sitl", "--endpoint", f"udpin:127.0.0.1:{port}",
           "--status-every", "1000"]
    if quick:
        cmd += ["--origin-delay", "1", "--prearm-delay", "2"]
    return subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def _stop(mock: subprocess.Popen) -> None:
    mock.terminate()
    try:
        mock.wait(10)
    except subprocess.TimeoutExpired:
        mock.kill()
        mock.wait()


def floor(cycles: int) -> dict:
    """The bare pymavlink loop (:data:`_FLOOR`) against its own ``amm sitl``: its loop's CPU."""
    port = free_udp_port()
    mock = _sitl(port, True)
    try:
        time.sleep(0.5)
        proc = subprocess.run([sys.executable, "-c", _FLOOR, str(port), str(cycles)], stdin=subprocess.DEVNULL,
                              capture_output=True, text=True, timeout=cycles * 0.02 + 60)
    finally:
        _stop(mock)
    if proc.returncode != 0:
        raise RuntimeError(f"the floor loop failed: {proc.stderr[-500:]}")
    r = json.loads(proc.stdout.splitlines()[-1])
    if not r["msgs"]:
        raise RuntimeError("the floor loop received no telemetry from amm sitl")
    return {"cpu_per_cycle_us": r["cpu_s"] / r["cycles"] * 1e6, "cpu_fraction_of_core": r["cpu_s"] / r["wall_s"],
            "msgs_per_s": r["msgs"] / r["wall_s"]}


def flight(quick: bool, plots: str = "auto") -> dict:
    """The short mission flown in real time against ``amm sitl`` on its own port."""
    port = free_udp_port()
    mock = _sitl(port, quick)
    try:
        time.sleep(0.5)
        with tempfile.TemporaryDirectory(prefix="amm-bench-light-") as out:
            cmd = [sys.executable, "-m", "companion", "fly", "--connect", f"udpout:127.0.0.1:{port}",
                   "--mission", "short", "--out", out, "--json", "--plots", plots]
            if quick:                   # the suite's run: 5 s of tracking instead of 15
                cmd += ["--set", "mission.duration_s=5", "--set", "mission.settle_s=2"]
            r = measure(cmd, 240.0)
    finally:
        _stop(mock)
    lines = [line for line in r["stdout"].splitlines() if line.strip()]
    summary = json.loads(lines[-1]) if lines else {}
    cycles = (summary.get("overload") or {}).get("cycles") or 0
    if r["returncode"] != 0 or not cycles:
        raise RuntimeError(f"the bench flight failed (exit {r['returncode']}): "
                           f"phases {summary.get('phases')}, failsafes {summary.get('failsafes')}")
    return {"cpu_per_cycle_us": r["cpu_s"] / cycles * 1e6, "cpu_fraction_of_core": r["cpu_s"] / r["wall_s"],
            "peak_rss_mb": r["peak_rss_mb"], "cycles": cycles, "wall_s": r["wall_s"], "cpu_s": r["cpu_s"],
            "completed": bool(summary.get("completed")) and bool(summary.get("landed"))}


def bench_figures(quick: bool = False) -> dict:
    """``cpu_per_cycle_us``, ``cpu_fraction_of_core``, ``peak_rss_mb`` of the flight process,
    ``baseline_*`` of the reference loop (mean of before and after) and the ratios
    ``cpu_per_cycle_vs_baseline``, ``peak_rss_vs_baseline``; ``light_*`` details;
    ``floor_*`` of the bare pymavlink loop (:data:`_FLOOR`) and ``cpu_per_cycle_vs_floor``.
    ``load_avg_1min``: the machine's load when it finished (a shared machine)."""
    n_ref = 250 if quick else 500
    before = reference(n_ref)
    fl = flight(quick)
    after = reference(n_ref)
    fo = floor(n_ref if quick else 1000)
    base_cpu = (before["cpu_per_cycle_us"] + after["cpu_per_cycle_us"]) / 2
    base_frac = (before["cpu_fraction_of_core"] + after["cpu_fraction_of_core"]) / 2
    base_rss = max(before["peak_rss_mb"], after["peak_rss_mb"])
    out = {
        "cpu_per_cycle_us": fl["cpu_per_cycle_us"],
        "cpu_fraction_of_core": fl["cpu_fraction_of_core"],
        "peak_rss_mb": fl["peak_rss_mb"],
        "baseline_cpu_per_cycle_us": base_cpu,
        "baseline_cpu_fraction_of_core": base_frac,
        "baseline_peak_rss_mb": base_rss,
        "cpu_per_cycle_vs_baseline": fl["cpu_per_cycle_us"] / base_cpu,
        "peak_rss_vs_baseline": fl["peak_rss_mb"] / base_rss,
        "light_cycles": fl["cycles"],
        "light_wall_s": fl["wall_s"],
        "light_completed": fl["completed"],
        "light_baseline_work": REFERENCE_WORK,
        "floor_cpu_per_cycle_us": fo["cpu_per_cycle_us"],
        "floor_cpu_fraction_of_core": fo["cpu_fraction_of_core"],
        "floor_msgs_per_s": fo["msgs_per_s"],
        "cpu_per_cycle_vs_floor": fl["cpu_per_cycle_us"] / fo["cpu_per_cycle_us"],
    }
    if not quick:
        pl = flight(quick, plots="yes")
        out.update({"light_with_plots_cpu_fraction_of_core": pl["cpu_fraction_of_core"],
                    "light_with_plots_cpu_per_cycle_us": pl["cpu_per_cycle_us"],
                    "light_with_plots_peak_rss_mb": pl["peak_rss_mb"]})
    out["load_avg_1min"] = os.getloadavg()[0]
    return out
