"""ArduCopter SITL flies the shipped missions; its figures grade the mock's prediction.

Each test starts ArduCopter SITL (quad ``+``, the copter defaults, ``-w``: fresh
parameters) on its own instance ports, flies ``amm fly --connect`` against it
in real time, reads the parameters back on a second link, and ends the
instance by its process group. Figures: rms / max by the autopilot's estimate
(what the law closes on), by SITL's truth (SIM_STATE), and the mock's
deterministic lockstep flight of the same mission.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pytest

from tests.support.sitl import (ROOT, Watcher, arducopter_paths, end_group, fly, fly_until_tracking,
                                free_arducopter_instance, mission_path, mock_prediction, start_arducopter)

FOUND = arducopter_paths()
if isinstance(FOUND, str):
    pytest.skip(FOUND, allow_module_level=True)

pytestmark = pytest.mark.timeout(900)

#: The mock's lockstep rms over SITL's (by the estimate) must lie in this band on these missions.
CALIBRATED = ("saddle", "circle_1mps")
RATIO_BAND = (0.8, 1.25)


@pytest.fixture
def copter(tmp_path):
    inst = start_arducopter(tmp_path / "arducopter", free_arducopter_instance())
    try:
        yield inst
    finally:
        inst.stop()
    assert not inst.alive()


def _watch(inst) -> Watcher:
    w = Watcher(inst.watch_url)
    w.heartbeat(60.0)
    return w


@pytest.mark.parametrize("mission", ["saddle", "short", "circle_1mps"])
def test_mission_on_arducopter_sitl(copter, tmp_path, record, mission):
    flight = fly(["--connect", copter.url, "--mission", mission_path(mission), "--plots", "no"], 600.0,
                 tmp_path / "run")
    s = flight.summary
    assert flight.rc == 0 and s.get("completed") and s.get("landed"), flight.why(copter)
    mock = mock_prediction(mission_path(mission), "ardupilot", tmp_path / "mock")
    row = {"autopilot": "ArduCopter", "mission": mission, "rms_m": s["rms_error_m"], "max_m": s["max_error_m"],
           "true_rms_m": s.get("true_rms_error_m"), "true_max_m": s.get("true_max_error_m"),
           "mock_rms_m": mock["rms_error_m"], "mock_max_m": mock["max_error_m"],
           "saturated_fraction": s.get("saturated_fraction"), "overruns": s.get("overruns"),
           "identified_lag": s.get("identified_lag")}
    record(row)
    print(f"figure: ArduCopter SITL {mission}: {row}")
    assert s["failsafes"] == [] and s["conflicts"] == [], (s["failsafes"], s["conflicts"])
    assert s.get("true_rms_error_m") is not None, "ArduCopter SITL sends SIM_STATE: the truth must be scored"

    # Every parameter we changed is back to what the fresh instance had.
    params = s["autopilot_params"]
    assert "GUID_TIMEOUT" in params, params
    w = _watch(copter)
    try:
        for name, p in params.items():
            assert p.get("restored"), (name, p)
            assert w.param(name) == pytest.approx(p["original"], abs=1e-6), (name, p)
        assert w.param("GUID_TIMEOUT") == pytest.approx(3.0)        # the copter default, from fresh
    finally:
        w.close()

    if mission in CALIBRATED:
        ratio = mock["rms_error_m"] / s["rms_error_m"]
        lo, hi = RATIO_BAND
        assert lo <= ratio <= hi, (f"the mock predicts {100 * mock['rms_error_m']:.2f} cm rms for {mission}, "
                                   f"SITL flew {100 * s['rms_error_m']:.2f} cm: ratio {ratio:.2f} outside {RATIO_BAND}")


#: Documented (docs/sitl.md, docs/safety.md): after SIGTERM mid-track at 1 m/s the vehicle
#: is stopped (< 0.1 m/s) within this distance of where it was at the signal.
SIGTERM_STOP_M = 1.0


def test_sigterm_mid_track_stops_the_vehicle_and_restores_parameters(copter, tmp_path):
    out = tmp_path / "run"
    proc, lines = fly_until_tracking(copter.url, mission_path("circle_1mps"), out, 300.0)
    w = None
    try:
        w = _watch(copter)
        w.stream_position(20.0)
        w.positions(15.0)                       # into the first lap: flying at 1 m/s
        before = w.positions(0.5)
        assert before and before[-1][2] > 0.6, f"not flying the circle at speed: {before[-3:]}"
        t_sig = time.monotonic()
        os.killpg(proc.pid, signal.SIGTERM)
        _, rest = proc.communicate(timeout=30.0)
        lines += rest.splitlines()
        exit_s = time.monotonic() - t_sig
        after = w.positions(8.0)
    finally:
        end_group(proc)
    assert after, "no LOCAL_POSITION_NED after the signal"
    p0 = before[-1][1]
    stopped = next((i for i, a in enumerate(after) if a[2] < 0.1), None)
    assert stopped is not None, f"still moving 8 s after SIGTERM: {after[-1]}"
    dist = max(sum((a - b) ** 2 for a, b in zip(a_[1], p0)) ** 0.5 for a_ in after[: stopped + 1])
    drift = max(sum((a - b) ** 2 for a, b in zip(a_[1], after[stopped][1])) ** 0.5 for a_ in after[stopped:])
    print(f"figure: ArduCopter SITL SIGTERM at {before[-1][2]:.2f} m/s: exit {exit_s:.2f} s, stopped "
          f"{after[stopped][0] - after[0][0]:.2f} s after, {dist:.2f} m from the signal's point; "
          f"held within {drift:.2f} m afterwards")
    assert proc.returncode is not None and exit_s < 5.0, exit_s
    assert dist < SIGTERM_STOP_M, (dist, " | ".join(lines[-10:]))
    assert drift < 0.3, drift
    assert w.conn.messages.get("HEARTBEAT") is not None
    try:
        assert w.param("GUID_TIMEOUT") == pytest.approx(3.0), "GUID_TIMEOUT not restored after SIGTERM"
    finally:
        w.close()


#: Issue 20's goal: after its autopilot reboots, the service is ready again within this many
#: seconds of the autopilot's own readiness to fly GUIDED: its position estimate back
#: (LOCAL_POSITION_NED, which ArduCopter sends only with an EKF position; its SYS_STATUS pre-arm
#: bit comes ~15 s earlier, for modes that need no position).
READY_AGAIN_S = 10.0


def _notified(notify, got, word: bytes, timeout_s: float) -> float:
    import socket as _socket
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        try:
            got.append((time.monotonic(), notify.recv(4096)))
        except _socket.timeout:
            continue
        if word in got[-1][1]:
            return got[-1][0]
    raise AssertionError(f"no {word!r} within {timeout_s} s; last: {[g for _t, g in got][-6:]}")


def _position_back_at(w: Watcher, timeout_s: float) -> float:
    """When the watcher's link first carries LOCAL_POSITION_NED (asked for every 2 s)."""
    end = time.monotonic() + timeout_s
    asked = 0.0
    while time.monotonic() < end:
        if time.monotonic() - asked > 2.0:
            w.stream_position(10.0)
            asked = time.monotonic()
        if w.conn.recv_match(type="LOCAL_POSITION_NED", blocking=True, timeout=0.5) is not None:
            return time.monotonic()
    raise AssertionError(f"ArduCopter sent no position estimate within {timeout_s} s of its reboot")


def test_serve_is_ready_again_after_arducopter_reboots(copter, tmp_path):
    import socket as _socket
    notify = _socket.socket(_socket.AF_UNIX, _socket.SOCK_DGRAM)
    notify.bind(str(tmp_path / "notify.sock"))
    notify.settimeout(0.2)
    cmd = [sys.executable, "-m", "companion", "serve", "--config", "missions/short.toml", "--connect",
           copter.url, "--out", str(tmp_path / "serve")]
    proc = subprocess.Popen(cmd, cwd=ROOT, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                            stderr=open(tmp_path / "serve.log", "w"), start_new_session=True,
                            env=dict(os.environ, NOTIFY_SOCKET=str(tmp_path / "notify.sock")))
    got: list = []
    w = None
    try:
        _notified(notify, got, b"READY=1", 180.0)            # SITL's EKF takes ~45 s from boot
        w = _watch(copter)
        ack = None
        for _ in range(5):                                # PREFLIGHT_REBOOT_SHUTDOWN, until acked
            w.conn.mav.command_long_send(*w.target, 246, 0, 1, 0, 0, 0, 0, 0, 0)
            ack = w.conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=2.0)
            if ack is not None and ack.command == 246:
                break
        assert ack is not None and ack.result == 0, f"reboot not accepted: {ack}"
        t_reboot = time.monotonic()
        w.close()
        t_not = _notified(notify, got, b"STATUS=not ready", 60.0)
        time.sleep(3.0)                                   # SITL re-executes itself: reconnect after
        w = _watch(copter)
        t_ap = _position_back_at(w, 180.0)
        t_ready = _notified(notify, got, b"READY=1", 120.0)
        between = [g for t, g in got if t_not <= t < t_ready]
        assert not any(b"WATCHDOG=1" in g for g in between), between
        assert proc.poll() is None, "the service exited"
        print(f"figure: ArduCopter SITL reboot: serve not ready {t_not - t_reboot:.1f} s after the reboot "
              f"command, its position estimate back {t_ap - t_reboot:.1f} s after, serve READY=1 again "
              f"{t_ready - t_ap:+.1f} s from the autopilot's readiness")
        assert t_ready - t_ap <= READY_AGAIN_S, (t_ready - t_ap, (tmp_path / "serve.log").read_text()[-1500:])
        assert w.param("GUID_TIMEOUT") == pytest.approx(0.5)          # its setup, kept or redone
    finally:
        if w is not None:
            w.close()
        end_group(proc)
        notify.close()
