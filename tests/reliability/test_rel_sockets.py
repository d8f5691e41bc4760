"""Failsafes over real sockets: ``amm fly`` as a child process, sitl_mock as a
threaded server on 127.0.0.1 (port 0) in this process, faults injected in it.

Clocks: the mock runs at ``SPEEDUP`` times the wall clock and so does the
companion (``--speedup``); times below are simulated seconds unless named
``wall``.
"""

from __future__ import annotations

import csv
import math
import os
import signal
import socket
import threading
import time

import pytest

from companion.runtime.flightlog import CSV_FIELDS
from tests.support.helpers import (mock_server, one_json, proc, speed, tlog_messages,  # noqa: F401 (fixtures)
                                  wait_sim)
from tests.support.relhelpers import SP, write_mission

SPEEDUP = 10.0
FAST = """
[trajectory]
name = "circle"
[trajectory.circle]
center = [0.0, 0.0, 3.0]
radius = 2.0
period_s = 12.566
[mission]
duration_s = 20.0
settle_s = 5.0
"""


class Watch:
    """Samples the mock's vehicle (srv.status()) every few wall milliseconds."""

    def __init__(self, srv, period_wall_s=0.005):
        self.srv = srv
        self.samples: list = []
        self._stop = threading.Event()
        self._t = threading.Thread(target=self._run, args=(period_wall_s,), daemon=True)
        self._t.start()

    def _run(self, period):
        while not self._stop.is_set():
            self.samples.append(self.srv.status())
            time.sleep(period)

    def stop(self):
        self._stop.set()
        self._t.join(2.0)

    def speed(self, st) -> float:
        return math.sqrt(sum(v * v for v in st.vel_ned))

    def stopped_after(self, t0: float, below=0.1, until=math.inf) -> float | None:
        """Simulated seconds from t0 until the speed stays below ``below`` (up to ``until``)."""
        after = [s for s in self.samples if t0 <= s.t_s <= until]
        for i, s in enumerate(after):
            if all(self.speed(x) < below for x in after[i:]):
                return s.t_s - t0
        return None


def start_fly(proc, srv, tmp_path, mission, *extra, env=None):
    return proc(["fly", "--connect", f"udpout:127.0.0.1:{srv.port}", "--mission", str(mission),
                 "--speedup", str(SPEEDUP), "--out", str(tmp_path), "--json", *extra], env=env)


def note_time(lines, text) -> float:
    """Clock time of the first stderr note containing ``text`` ("[   t s] ...")."""
    line = next(line for line in lines if text in line)
    return float(line.split("]")[0].strip("[ s"))


def cut_both(srv):
    srv.up_faults.cut()
    srv.down_faults.cut()


def restore_both(srv):
    srv.up_faults.restore()
    srv.down_faults.restore()


# --- 1. link cut mid-track, over UDP ----------------------------------------------------

@pytest.mark.timeout(90)
def test_link_cut_over_udp_stops_vehicle_then_lands_without_resuming(proc, mock_server, tmp_path):
    srv = mock_server(speedup=SPEEDUP)
    p = start_fly(proc, srv, tmp_path, write_mission(tmp_path, FAST))
    assert p.wait_line("goto_start -> track", 60), "\n".join(p.lines[-20:])
    m_track = srv.now()
    watch = Watch(srv)
    try:
        # 4 s into tracking, at ~1 m/s
        wait_sim(srv, lambda: srv.now() >= m_track + 4.0 and speed(srv.status()) > 0.85, 15.0,
                 "4 s of tracking at ~1 m/s")
        t_cut = srv.status().t_s
        cut_both(srv)
        assert p.wait_line("-> failsafe", 30)
        assert p.wait_line("heartbeat lost", 60)            # the heartbeat is lost too
        t_back = srv.status().t_s
        restore_both(srv)
        rc, out = p.finish(60)
    finally:
        watch.stop()
    s = one_json(out)
    assert rc == 1 and s["landed"] and not s["completed"]
    fs = s["failsafes"][0]
    assert fs["phase"] == "track" and fs["reason"].startswith("telemetry: stale")
    assert s["phases"][-2:] == ["failsafe", "done"]
    assert any("heartbeat lost" in line for line in p.lines)
    assert any("heartbeat back; not resuming" in line for line in p.lines)
    # the vehicle flew ~1 m/s; the autopilot's timeout (0.5 s, set by us) stops it
    before = [watch.speed(x) for x in watch.samples if t_cut - 1.0 < x.t_s < t_cut]
    assert before and max(before) > 0.8
    t_stop = watch.stopped_after(t_cut, until=t_back)
    assert t_stop is not None and t_stop < 0.5 + 2.0, t_stop     # timeout + braking (~1.4 s)
    # what we sent: after the failsafe only zero velocity, then LAND once the link was back
    msgs = tlog_messages(tmp_path / "flight.tlog")
    t_fs = s["t_start_s"] + fs["time"]          # on the clock that stamps time_boot_ms
    late = [m for m in msgs if m.get_type() == SP and m.time_boot_ms / 1000.0 > t_fs - 0.005]
    assert all((m.vx, m.vy, m.vz, m.yaw_rate) == (0, 0, 0, 0) for m in late)
    assert any(m.get_type() == "COMMAND_LONG" and m.command == 176 and m.param2 == 9 for m in msgs)
    assert srv.error is None
    print(f"\nlink cut: failsafe {fs['time']:.2f} s, vehicle below 0.1 m/s {t_stop:.2f} s after the cut")


# --- 2. 30 % loss each way + 100 ms delay with jitter: the saddle ----------------------------

LOSSY = dict(loss=0.3, delay_s=0.1, jitter_s=0.05, seed=5)


def fly_saddle(proc, mock_server, tmp_path, **faults):
    from sitl_mock import MockServer
    from tests.support.relhelpers import fast_mock
    cfg = fast_mock(**faults)
    srv = MockServer(["udpin:127.0.0.1:0"], cfg, speedup=SPEEDUP).start()
    try:
        out_dir = tmp_path / ("lossy" if faults else "clean")
        p = proc(["fly", "--connect", f"udpout:127.0.0.1:{srv.port}", "--mission", "saddle",
                  "--speedup", str(SPEEDUP), "--out", str(out_dir), "--json"])
        rc, out = p.finish(100)
        return rc, one_json(out), srv.down_faults.stats, srv.up_faults.stats, p
    finally:
        srv.stop()


@pytest.mark.timeout(220)
def test_saddle_completes_under_30pct_loss_and_100ms_delay(proc, mock_server, tmp_path):
    rc0, clean, _, _, _ = fly_saddle(proc, mock_server, tmp_path)
    rc, lossy, down, up, p = fly_saddle(proc, mock_server, tmp_path, **LOSSY)
    assert rc0 == 0 and clean["completed"]
    assert rc == 0, "\n".join(p.lines[-30:])
    assert lossy["completed"] and lossy["landed"] and lossy["failsafes"] == []
    assert down["lost"] > 0.25 * down["in"] and up["lost"] > 0.25 * up["in"]
    ratio = lossy["rms_error_m"] / clean["rms_error_m"]
    print(f"\nsaddle 60 s, scored after 20 s: clean rms {clean['rms_error_m'] * 100:.2f} cm "
          f"max {clean['max_error_m'] * 100:.2f} cm; 30% loss each way + 100 ms delay + 0-50 ms jitter: "
          f"rms {lossy['rms_error_m'] * 100:.2f} cm max {lossy['max_error_m'] * 100:.2f} cm; "
          f"ratio {ratio:.2f}; frames lost down {down['lost']}/{down['in']} up {up['lost']}/{up['in']}")
    # The lossy link's error, bounded absolutely: with the tracking defaults the clean error is
    # 0.12 cm, so a ratio to it measures the machine, not the link (measured idle 0.42 cm, 3.5x;
    # with both cores saturated 1.00 cm, 8.5x). The deterministic ratio is pinned in lockstep
    # (test_rel_lockstep.py: 3.31x on `short`).
    assert lossy["rms_error_m"] < 0.02


# --- 8. SIGTERM and SIGKILL mid-flight ---------------------------------------------------------

@pytest.mark.timeout(90)
def test_sigterm_mid_track_holds_stopping_and_exits_within_1s(proc, mock_server, tmp_path):
    srv = mock_server(speedup=SPEEDUP)
    sock_path = str(tmp_path / "notify.sock")
    notify = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    notify.bind(sock_path)
    notify.settimeout(0.05)
    try:
        p = start_fly(proc, srv, tmp_path, write_mission(tmp_path, FAST), env={"NOTIFY_SOCKET": sock_path})
        assert p.wait_line("goto_start -> track", 60), "\n".join(p.lines[-20:])
        m_track = srv.now()
        wait_sim(srv, lambda: srv.now() >= m_track + 3.0 and speed(srv.status()) > 0.85, 15.0,
                 "3 s of tracking at ~1 m/s")
        t0 = time.monotonic()
        p.p.send_signal(signal.SIGTERM)
        p.p.wait(5)
        exit_wall = time.monotonic() - t0
        rc, out = p.finish(5)
        got = []
        while True:
            try:
                got.append(notify.recv(4096))
            except (socket.timeout, BlockingIOError):
                break
    finally:
        notify.close()
    s = one_json(out)
    assert exit_wall < 1.0, exit_wall
    assert any(d.startswith(b"STOPPING=1") for d in got), got
    assert rc == 1 and s["failsafes"][0]["reason"] == "SIGTERM" and s["phases"][-2:] == ["track", "done"]
    msgs = tlog_messages(tmp_path / "flight.tlog")
    sps = [m for m in msgs if m.get_type() == SP]
    assert (sps[-1].vx, sps[-1].vy, sps[-1].vz, sps[-1].yaw_rate) == (0, 0, 0, 0)   # hold
    # the autopilot holds in GUIDED: stopped within 3 simulated s
    wait_sim(srv, lambda: speed(srv.status()) < 0.1, 3.0, "the vehicle to stop")
    st = srv.status()
    assert st.mode == "GUIDED" and st.armed and math.sqrt(sum(v * v for v in st.vel_ned)) < 0.1
    # issue 9 item 6: the operator's GUID_TIMEOUT is back, and the summary says so
    assert srv.call(lambda ap, now: ap.params.get("GUID_TIMEOUT")) == pytest.approx(3.0)
    assert s["autopilot_params"]["GUID_TIMEOUT"]["restored"] and not (tmp_path / "autopilot_params.json").exists()
    print(f"\nSIGTERM -> exit {exit_wall * 1000:.0f} ms wall")


@pytest.mark.timeout(90)
def test_sigkill_autopilot_timeout_stops_vehicle_logs_intact(proc, mock_server, tmp_path):
    srv = mock_server(speedup=SPEEDUP)
    p = start_fly(proc, srv, tmp_path, write_mission(tmp_path, FAST))
    assert p.wait_line("goto_start -> track", 60), "\n".join(p.lines[-20:])
    t_track = note_time(p.lines, "goto_start -> track")
    m_track = srv.now()             # the mock's clock, a little after the companion's "-> track"
    watch = Watch(srv)
    try:
        wait_sim(srv, lambda: speed(srv.status()) > 0.85 and srv.now() >= m_track + 5.0, 15.0,
                 "5 s of tracking at ~1 m/s")
        os.kill(p.p.pid, signal.SIGKILL)
        t_kill = srv.status().t_s
        p.p.wait(5)
        wait_sim(srv, lambda: speed(srv.status()) < 0.1, 4.0, "the autopilot's timeout to stop it")
        t_end = srv.now()
        wait_sim(srv, lambda: srv.now() >= t_end + 0.5, 5.0, "samples of the stopped vehicle")
    finally:
        watch.stop()
    before = [watch.speed(x) for x in watch.samples if t_kill - 1.0 < x.t_s < t_kill]
    assert before and max(before) > 0.8
    t_stop = watch.stopped_after(t_kill)
    guid = srv.call(lambda ap, now: ap.params.get("GUID_TIMEOUT"))
    assert guid == pytest.approx(0.5)
    assert t_stop is not None and t_stop < guid + 2.0, t_stop     # timeout + braking (~1.4 s)
    assert srv.status().armed and srv.status().mode == "GUIDED"    # hovering, holding
    # logs: the tlog reads with mavutil, the CSV parses; both reach to within the flush interval
    msgs = tlog_messages(tmp_path / "flight.tlog")
    sps = [m for m in msgs if m.get_type() == SP]
    assert len(sps) > 500
    with open(tmp_path / "cycles.csv", newline="") as fh:
        rows = list(csv.reader(fh))
    assert tuple(rows[0]) == CSV_FIELDS
    whole = [r for r in rows[1:] if len(r) == len(CSV_FIELDS)]
    assert len(rows) - 1 - len(whole) <= 1                 # at most the last row torn
    assert all(r == whole[i] for i, r in enumerate(rows[1:len(whole) + 1]))
    t_csv = float(whole[-1][0])
    t_tlog = sps[-1].time_boot_ms / 1000.0
    # killed (t_kill - m_track) >= 5 s simulated into tracking; flushed every 1 s (clock)
    in_track = t_kill - m_track
    flushed_to = t_track + in_track - 1.0 - 1.0            # 1 s flush + 1 s of scheduling slack
    assert t_csv >= flushed_to and t_tlog >= flushed_to, (t_csv, t_tlog, t_track)
    print(f"\nSIGKILL: vehicle below 0.1 m/s {t_stop:.2f} s after the kill (GUID_TIMEOUT {guid} s); "
          f"logs reach {t_track + in_track - t_csv:.2f} s (csv) / {t_track + in_track - t_tlog:.2f} s (tlog) before it")


@pytest.mark.timeout(90)
def test_service_sigterm_mid_track_holds_stopping_and_exits_within_1s(proc, mock_server, tmp_path):
    """``amm serve`` (the systemd unit's process) stopped while it flies."""
    from tests.support.helpers import pilot_hands_over, recv_until, serve_with_pilot, wait
    with serve_with_pilot(proc, mock_server, tmp_path) as (srv, p, notify, gcs):
        recv_until(notify, b"READY=1", 30)
        pilot_hands_over(gcs, srv)
        setpoints = lambda: srv.call(lambda ap, now: len(ap.sp_times))
        wait(lambda: setpoints() > 100, 30, "the service to take over and track")
        t0 = time.monotonic()
        p.p.send_signal(signal.SIGTERM)
        rc, _ = p.finish(10)
        exit_wall = time.monotonic() - t0
        recv_until(notify, b"STOPPING=1", 2)
        wait_sim(srv, lambda: speed(srv.status()) < 0.1, 3.0, "the vehicle to stop")   # holds
        st = srv.status()
    assert rc == 0 and exit_wall < 1.0, exit_wall
    assert st.mode == "GUIDED" and st.armed and math.sqrt(sum(v * v for v in st.vel_ned)) < 0.1
    (tlog,) = tmp_path.glob("*/flight.tlog")
    sps = [m for m in tlog_messages(tlog) if m.get_type() == SP]
    assert any(m.vx or m.vy or m.vz for m in sps)                          # it was flying
    assert (sps[-1].vx, sps[-1].vy, sps[-1].vz, sps[-1].yaw_rate) == (0, 0, 0, 0)   # then held
    print(f"\namm serve: SIGTERM mid-track -> exit {exit_wall * 1000:.0f} ms wall")
