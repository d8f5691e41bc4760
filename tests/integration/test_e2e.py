"""End to end against sitl_mock over real sockets on 127.0.0.1 (and a pty pair)."""

from __future__ import annotations

import os
import select
import threading
import time

import pytest
from tests.support.helpers import (mock_server, one_json, proc, tlog_messages,  # noqa: F401 (fixtures)
                                  wait_tracking)


PHASES = ["connect", "wait_healthy", "set_mode", "arm", "takeoff", "goto_start", "track",
          "hold", "land", "done"]


@pytest.mark.timeout(180)
def test_saddle_sim_all_phases_landed_under_2cm(proc, tmp_path):
    p = proc(["fly", "--sim", "--speedup", "5", "--out", str(tmp_path), "--json"])
    rc, out = p.finish(160)
    s = one_json(out)
    assert rc == 0, "\n".join(p.lines[-30:])
    assert s["phases"] == PHASES and s["landed"] is True and s["failsafes"] == []
    assert s["rms_error_m"] < 0.02 and s["max_error_m"] < 0.04, s
    for key in ("final_error_m", "overruns", "period_p99_ms", "bytes_per_s_sent"):
        assert key in s
    for name in ("flight.tlog", "cycles.csv", "fig6_path.png", "fig7_error.png"):
        assert (tmp_path / name).stat().st_size > 1000
    msgs = tlog_messages(tmp_path / "flight.tlog")
    sps = [m for m in msgs if m.get_type() == "SET_POSITION_TARGET_LOCAL_NED"]
    assert sps and all(m.type_mask in (0x05C7, 0x0407) for m in sps)    # (+ the acceleration while tracking)
    ours = [m for m in msgs if m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 191]
    assert ours and all(m.type == 18 and m.autopilot == 8 for m in ours)
    assert any(m.get_type() == "COMMAND_LONG" and m.command == 183 for m in msgs)   # arm servos
    assert (tmp_path / "cycles.csv").read_text().count(",track,") > 1000


@pytest.mark.timeout(60)
def test_bad_input_exits_2(proc, tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('base = "missions/saddle.toml"\n[mission]\ntakeoff_alt_m = -3\n')
    p = proc(["fly", "--sim", "--mission", str(bad), "--json"])
    rc, out = p.finish(30)
    assert rc == 2 and out == "" and any("mission.takeoff_alt_m" in l for l in p.lines)
    fence = tmp_path / "fence.toml"
    fence.write_text('base = "missions/saddle.toml"\n[geofence]\nmax_enu_m = [2.0, 10.0, 8.0]\n')
    p = proc(["fly", "--sim", "--mission", str(fence)])
    rc, _ = p.finish(30)
    assert rc == 2 and any("leaves the fence" in l for l in p.lines)
    p = proc(["fly", "--connect", "ftp:nowhere", "--mission", "short"])
    assert p.finish(30)[0] == 2


@pytest.mark.timeout(120)
def test_px4_profile_offboard_prestream_and_actuators(proc, tmp_path):
    mission = tmp_path / "px4.toml"
    mission.write_text('base = "missions/saddle_px4.toml"\n[mission]\nduration_s = 15.0\n'
                       'settle_s = 5.0\nhold_s = 1.0\n')
    p = proc(["fly", "--sim", "--profile", "px4", "--mission", str(mission), "--speedup", "10",
              "--out", str(tmp_path), "--json"])
    rc, out = p.finish(100)
    s = one_json(out)
    assert rc == 0, "\n".join(p.lines[-30:])
    assert s["profile"] == "px4" and s["phases"] == PHASES and s["landed"]
    # the mock's PX4 estimate error (as SIH's) sets this error, not the controller
    assert s["rms_error_m"] < 0.25
    assert s["timeout_param"]["name"] == "COM_OF_LOSS_T"
    msgs = tlog_messages(tmp_path / "flight.tlog")
    sent = [m for m in msgs if m.get_srcComponent() == 191]
    first_sp = next(i for i, m in enumerate(sent) if m.get_type() == "SET_POSITION_TARGET_LOCAL_NED")
    offboard = next(i for i, m in enumerate(sent) if m.get_type() == "COMMAND_LONG"
                    and m.command == 176 and m.param2 == 6)
    # at least ~1 s of setpoints at 50 Hz before asking for OFFBOARD
    n_before = sum(1 for m in sent[first_sp:offboard] if m.get_type() == "SET_POSITION_TARGET_LOCAL_NED")
    assert n_before >= 45
    assert any(m.get_type() == "COMMAND_LONG" and m.command == 187 for m in sent)   # DO_SET_ACTUATOR
    assert not any(m.get_type() == "COMMAND_LONG" and m.command == 183 for m in sent)


class ThrottledPtyBridge:
    """Two pty pairs joined by a thread that moves at most baud/10 bytes per
    simulated second each way: a 57600-baud serial cable under --speedup."""

    def __init__(self, baud: int, speedup: float):
        self.a_master, self.a_slave = os.openpty()
        self.b_master, self.b_slave = os.openpty()
        self.rate = baud / 10.0 * speedup
        self.moved = {"ab": 0, "ba": 0}
        self._stop = threading.Event()
        self._t = threading.Thread(target=self._run, daemon=True)

    @property
    def paths(self):
        return os.ttyname(self.a_slave), os.ttyname(self.b_slave)

    def start(self):
        import tty
        for fd in (self.a_slave, self.b_slave):
            tty.setraw(fd)
        self._t.start()
        return self

    def _run(self):
        budget = {"ab": 0.0, "ba": 0.0}
        pending = {"ab": b"", "ba": b""}
        last = time.monotonic()
        while not self._stop.is_set():
            r, _, _ = select.select([self.a_master, self.b_master], [], [], 0.002)
            for fd, key in ((self.a_master, "ab"), (self.b_master, "ba")):
                if fd in r:
                    try:
                        pending[key] += os.read(fd, 4096)
                    except OSError:
                        pass
            now = time.monotonic()
            for key, dst in (("ab", self.b_master), ("ba", self.a_master)):
                budget[key] = min(budget[key] + (now - last) * self.rate, self.rate * 0.05)
                n = int(min(budget[key], len(pending[key])))
                if n > 0:
                    try:
                        os.write(dst, pending[key][:n])
                    except OSError:
                        pass
                    pending[key] = pending[key][n:]
                    budget[key] -= n
                    self.moved[key] += n
                if len(pending[key]) > 4096:        # a real UART overflows: drop
                    pending[key] = pending[key][-4096:]
            last = now

    def stop(self):
        self._stop.set()
        self._t.join(2.0)
        for fd in (self.a_master, self.a_slave, self.b_master, self.b_slave):
            os.close(fd)


@pytest.mark.timeout(120)
def test_short_mission_over_a_57600_baud_pty_pair(proc, mock_server, tmp_path):
    speedup = 10.0
    bridge = ThrottledPtyBridge(57600, speedup).start()
    try:
        mock_dev, our_dev = bridge.paths
        srv = mock_server(speedup=speedup, endpoints=(f"{mock_dev},57600",))
        p = proc(["fly", "--connect", f"{our_dev},57600", "--mission", "short", "--speedup",
                  str(speedup), "--out", str(tmp_path), "--json"])
        rc, out = p.finish(100)
        s = one_json(out)
        assert rc == 0, "\n".join(p.lines[-30:])
        assert s["phases"] == PHASES and s["landed"] and s["rms_error_m"] < 0.03
        assert any("of 5760 B/s at 57600 baud" in l for l in p.lines)      # the budget was checked
        # what went through the cable stayed inside 57600 baud (in simulated time)
        assert s["bytes_per_s_sent"] < 5760
        assert srv.error is None
    finally:
        bridge.stop()


@pytest.mark.timeout(120)
def test_heartbeat_loss_failsafe_and_no_blind_resume(proc, mock_server, tmp_path):
    speedup = 10.0
    srv = mock_server(speedup=speedup)
    p = proc(["fly", "--connect", f"udpout:127.0.0.1:{srv.port}", "--mission", "short",
              "--speedup", str(speedup), "--out", str(tmp_path), "--json"])
    assert p.wait_line("goto_start -> track", 60), "\n".join(p.lines[-20:])
    wait_tracking(srv)                                      # 1 s of tracking setpoints
    srv.up_faults.cut(); srv.down_faults.cut()             # the radio link dies
    assert p.wait_line("-> failsafe", 30)
    assert p.wait_line("heartbeat lost", 60)                # the heartbeat is lost too
    srv.up_faults.restore(); srv.down_faults.restore()
    rc, out = p.finish(100)
    s = one_json(out)
    assert rc == 1                                          # mission not completed
    assert s["failsafes"] and s["failsafes"][0]["phase"] == "track"
    assert s["failsafes"][0]["reason"].startswith(("telemetry", "autopilot heartbeat"))
    assert s["phases"][-2:] == ["failsafe", "done"] and s["landed"]
    assert any("heartbeat back; not resuming" in l for l in p.lines)
    msgs = tlog_messages(tmp_path / "flight.tlog")
    # once the failsafe started, only zero-velocity setpoints ever left
    t_fs = s["t_start_s"] + s["failsafes"][0]["time"]       # on the clock that stamps time_boot_ms
    sps = [m for m in msgs if m.get_type() == "SET_POSITION_TARGET_LOCAL_NED"]
    late = [m for m in sps if m.time_boot_ms / 1000.0 > t_fs - 0.005]     # from the failsafe's cycle on
    assert all((m.vx, m.vy, m.vz, m.yaw_rate) == (0, 0, 0, 0) for m in late)
    assert any(m.get_type() == "COMMAND_LONG" and m.command == 176 and m.param2 == 9 for m in msgs)


@pytest.mark.timeout(30)
def test_link_budget_refusal_exits_2(proc):
    # 50 Hz setpoints cannot fit a 9600-baud radio: refused before anything is opened or sent
    p = proc(["fly", "--connect", "/dev/null,9600", "--mission", "short", "--json"])
    rc, out = p.finish(20)
    assert rc == 2 and out == ""
    assert any("refusing to start" in l and "9600 baud" in l for l in p.lines)


@pytest.mark.timeout(90)
def test_sigint_mid_track_stops_holds_and_lands(proc, mock_server, tmp_path):
    import signal
    speedup = 10.0
    srv = mock_server(speedup=speedup)
    p = proc(["fly", "--connect", f"udpout:127.0.0.1:{srv.port}", "--mission", "short",
              "--speedup", str(speedup), "--out", str(tmp_path), "--json"])
    assert p.wait_line("goto_start -> track", 60), "\n".join(p.lines[-20:])
    wait_tracking(srv)
    p.p.send_signal(signal.SIGINT)
    rc, out = p.finish(60)
    s = one_json(out)
    assert rc == 1 and s["landed"] and s["failsafes"][0]["reason"] == "SIGINT"
    assert s["phases"][-2:] == ["failsafe", "done"]
    sps = [m for m in tlog_messages(tmp_path / "flight.tlog")
           if m.get_type() == "SET_POSITION_TARGET_LOCAL_NED"]
    # from the failsafe's cycle on (time_boot_ms is on the companion's clock, the summary's
    # times after t_start_s: the flight starts later on it, the more so under load)
    t_fs = s["t_start_s"] + s["failsafes"][0]["time"]
    late = [m for m in sps if m.time_boot_ms / 1000.0 > t_fs - 0.005]
    assert late and all((m.vx, m.vy, m.vz) == (0, 0, 0) for m in late)   # zero velocity, then LAND


@pytest.mark.timeout(90)
def test_tcp_like_sitl_5760_with_a_dropped_connection(proc, mock_server, tmp_path):
    """The SITL path (tcp:HOST:PORT): the connection dropped mid-track is reopened;
    the telemetry gap is a failsafe, and after the reconnect the vehicle lands."""
    import socket as so
    speedup = 10.0
    srv = mock_server(speedup=speedup, endpoints=("tcpin:127.0.0.1:0",))
    # Reopen after 2 s: the gap then always outlasts the telemetry failsafe
    # (2 x 0.5 s); with the default 1 s the two raced and the test was flaky.
    mission = tmp_path / "short_slow_reopen.toml"
    mission.write_text('base = "missions/short.toml"\n[link]\nreconnect_interval_s = 2.0\n')
    p = proc(["fly", "--connect", f"tcp:127.0.0.1:{srv.port}", "--mission", str(mission),
              "--speedup", str(speedup), "--out", str(tmp_path), "--json"])
    assert p.wait_line("goto_start -> track", 60), "\n".join(p.lines[-20:])
    wait_tracking(srv)
    with srv.lock:
        srv.endpoints[0].tcp_client.shutdown(so.SHUT_RDWR)
    rc, out = p.finish(60)
    s = one_json(out)
    assert any("link dropped" in l for l in p.lines) and any("link reopened" in l for l in p.lines)
    assert rc == 1 and s["landed"] and s["failsafes"][0]["phase"] == "track"
    assert s["phases"][-2:] == ["failsafe", "done"]
