"""``amm serve`` over months: an autopilot that reboots or is replaced while the service
waits, and no autopilot at all (issue 20, items 1, 2 and 12).

Lockstep (deterministic, a manual clock) for the decisions; one socket test runs
``amm serve`` as a process against a mock that is stopped and started afresh on the same
port, with a fake NOTIFY_SOCKET (systemd's protocol). Every wait polls with a deadline.
"""

from __future__ import annotations

import socket
import time

import pytest
from pymavlink.dialects.v20 import ardupilotmega as M

from companion.flight.mission import SERVICE
from companion.runtime import app
from companion.runtime.clock import ManualClock
from companion.runtime.loop import FlightLoop
from tests.support.helpers import (mock_server, pilot_hands_over, proc, serve_with_pilot,  # noqa: F401
                                   wait)
from tests.support.relhelpers import fast_mock, fly, mission, moving

pytestmark = pytest.mark.timeout(120)


def pilot_takes_off(lk, t):
    """The pilot arms and takes off (in GUIDED: the mock's take-off needs it); the test then
    switches the flying vehicle to LOITER and back to GUIDED, the hand-over."""
    from sitl_mock.autopilot.commands import run_command
    ap = lk.autopilot
    ap.pilot_mode("GUIDED", t)                  # take-off needs GUIDED in the mock
    run_command(ap, M.MAV_CMD_COMPONENT_ARM_DISARM, (1, 0, 0, 0, 0, 0, 0), t)
    run_command(ap, M.MAV_CMD_NAV_TAKEOFF, (0, 0, 0, 0, 0, 0, 3.0), t)


def reboot_as_a_new_autopilot(lk, _runner):
    """The autopilot reboots (2 s of silence, a fresh boot: streams forgotten); its
    GUID_TIMEOUT is back at ArduPilot's 3 s, as on a replaced flight controller."""
    ap = lk.autopilot
    ap.reboot(lk.t)
    ap.apply_config(ap.params.set("GUID_TIMEOUT", 3.0))


class Watch:
    """Per cycle: when the service was ready, when the mock's own pre-arm checks passed."""

    def __init__(self):
        self.ready, self.ap_ready = [], []

    def __call__(self, f):
        t = f.runner.clock.now()
        self.ready.append((t, f.runner.flight.ready))
        self.ap_ready.append((t, f.lk.autopilot.state.prearm_ok))

    def first(self, series, value, after):
        return next((t for t, v in series if t > after and v is value), None)


def test_service_after_an_autopilot_reboot_while_idle_redoes_its_setup_and_takes_the_next_hand_over():
    cfg = mission()
    watch = Watch()
    t_reboot, t_pilot = 30.0, 60.0
    steps = [(t_reboot, reboot_as_a_new_autopilot),
             (t_pilot, lambda lk, r: pilot_takes_off(lk, lk.t)),
             (t_pilot + 10.0, lambda lk, r: lk.autopilot.pilot_mode("LOITER", lk.t)),
             (t_pilot + 14.0, lambda lk, r: lk.autopilot.pilot_mode("GUIDED", lk.t))]
    f = fly(cfg, fast_mock(), table=SERVICE, at=steps, each=watch, until_s=t_pilot + 30.0)
    # ready before; not ready once the fresh autopilot's telemetry is missing; ready again
    assert watch.first(watch.ready, True, 0.0) < t_reboot
    lost = watch.first(watch.ready, False, t_reboot)
    back = watch.first(watch.ready, True, lost)
    ap_back = watch.first(watch.ap_ready, True, t_reboot)
    assert lost is not None and back is not None and ap_back is not None
    assert lost <= t_reboot + 1.0
    assert back - ap_back <= 10.0, (back, ap_back)
    # the setup was redone: streams asked for again, GUID_TIMEOUT set again on the new autopilot
    intervals = [t for t, m in f.commands(M.MAV_CMD_SET_MESSAGE_INTERVAL) if t > t_reboot]
    assert intervals, "no stream request after the reboot"
    assert f.lk.autopilot.params.get("GUID_TIMEOUT") == pytest.approx(cfg.failsafe.setpoint_timeout_s)
    # and the next hand-over (LOITER -> GUIDED of the armed, flying vehicle) is taken
    track = [t for t, p in f.phases if p == "track" and t > t_pilot + 14.0]
    assert track, f.phases
    assert any(moving(m) for _t, m in f.setpoints(after=track[0]))
    assert f.runner.flight.vehicle.reboots >= 1
    print(f"\nreboot at {t_reboot} s: not ready at {lost:.2f} s, the mock's pre-arm passed at {ap_back:.2f} s, "
          f"ready again at {back:.2f} s ({back - ap_back:.2f} s after the autopilot)")


def test_service_that_cannot_get_ready_again_gives_up_with_exit_1():
    """The rebooted autopilot's position never becomes valid (NaN): no readiness within
    failsafe.healthy_timeout_s, so the service ends; its exit code is 1 (systemd restarts it)."""
    cfg = mission(failsafe={"healthy_timeout_s": 20.0})
    steps = [(30.0, lambda lk, r: lk.autopilot.reboot(lk.t)),
             (32.5, lambda lk, r: lk.autopilot.fail_estimate("nan", lk.t))]
    f = fly(cfg, fast_mock(), table=SERVICE, at=steps, until_s=120.0)
    from companion.cli.serve import exit_code
    r = f.runner
    assert r.finished and not r.stop_reason
    assert exit_code(r) == 1
    assert f.phases[-1][0] < 30.0 + 2 * 20.0 + 5.0
    assert any(text.startswith("giving up") or "not healthy" in text for _t, text in r.tally.notes)


class SilentLink:
    """A link on which nothing ever arrives (no autopilot), with a link error to report."""

    def __init__(self, error=""):
        from companion.mavlink.link import LinkStats
        self.stats, self.last_error, self.up = LinkStats(), error, True

    def drain(self):
        return []

    def send(self, _msg):
        return True

    def set_source_system(self, _sysid):
        pass


@pytest.mark.parametrize("table", ["service", "mission"])
def test_no_autopilot_is_said_once_then_summed_up_at_most_every_5_s(table):
    """No autopilot for 300 s (the service flooded from failsafe.healthy_timeout_s on,
    one line a cycle). At most one line per 5 s, each saying what it waits for and why."""
    cfg = mission()
    clock = ManualClock()
    lines = []
    runner = FlightLoop(cfg, app.make_core(cfg), SilentLink("cannot open tcp:127.0.0.1:1: connection refused"),
                        clock, on_note=lambda t, text: lines.append((t, text)),
                        **({"table": SERVICE} if table == "service" else {}))
    until = 300.0
    while clock.now() < until and not runner.finished:
        runner.step()
        clock.advance(1.0 / cfg.rate.control_hz)
    runner.flush_notes()
    assert lines and "connection refused" in lines[0][1] and "waiting for" in lines[0][1], lines[:3]
    span = (until if table == "service" else cfg.failsafe.healthy_timeout_s) + 1
    assert len(lines) <= span / 5.0 + 2, [text for _t, text in lines[:20]]
    times = [t for t, _x in lines]
    assert all(b - a >= 4.99 or "giving up" in text or "connect -> done" in text
               for (a, _), (b, text) in zip(lines, lines[1:])), lines
    if table == "service":
        assert not runner.finished                   # the service waits for its first autopilot
        assert times[-1] > until - cfg.link.wait_report_s - 1     # and keeps saying so
    else:
        assert runner.finished and any("giving up" in text for _t, text in lines)


@pytest.mark.timeout(90)
def test_fly_to_a_closed_tcp_port_says_what_it_waits_for_and_why(proc, tmp_path):
    """tcp:127.0.0.1:1 (nothing listens): a line at once naming the link and the refusal,
    then one every link.wait_report_s (10 s of the clock: 2 s at --speedup 5)."""
    p = proc(["fly", "--connect", "tcp:127.0.0.1:1", "--mission", "short", "--speedup", "5",
              "--out", str(tmp_path / "o")])
    try:
        assert p.wait_line("waiting for an autopilot heartbeat on tcp:127.0.0.1:1", 30), p.lines
        first = next(line for line in p.lines if "waiting for an autopilot heartbeat" in line)
        assert "refused" in first, first
        assert p.wait_line("still waiting for an autopilot heartbeat on tcp:127.0.0.1:1", 30), p.lines
    finally:
        p.kill()


@pytest.fixture
def unanswered_port():
    """A TCP port on 127.0.0.1 whose listen queue is full: a SYN gets no answer, as from
    an unreachable host."""
    lsock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    lsock.bind(("127.0.0.1", 0))
    lsock.listen(0)
    fillers = []
    for _ in range(4):
        c = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        c.setblocking(False)
        c.connect_ex(lsock.getsockname())
        fillers.append(c)
    yield lsock.getsockname()[1]
    for c in fillers:
        c.close()
    lsock.close()


@pytest.mark.timeout(90)
def test_fly_to_a_host_that_does_not_answer_says_so_and_keeps_cycling(proc, tmp_path, unanswered_port):
    """A connect that gets no answer used to block the process in the kernel's SYN retries
    (about 2 minutes of silence); it is given up after 5 s, said, and retried, while the
    loop runs (its periodic line comes)."""
    url = f"tcp:127.0.0.1:{unanswered_port}"
    p = proc(["fly", "--connect", url, "--mission", "short", "--out", str(tmp_path / "o")])
    try:
        assert p.wait_line(f"waiting for an autopilot heartbeat on {url}", 30), p.lines
        assert p.wait_line("no answer within 5 s", 40), p.lines
        assert p.wait_line(f"still waiting for an autopilot heartbeat on {url}", 40), p.lines
    finally:
        p.kill()


@pytest.mark.timeout(150)
def test_serve_after_its_autopilot_is_replaced_is_ready_again_and_flies_the_hand_over(proc, mock_server,
                                                                                     tmp_path):
    """The issue's probe over sockets: the mock (the autopilot) is stopped and a new one
    started on the same port while the service idles. The service stops WATCHDOG=1 and
    says why, is READY=1 again, and takes the pilot's next hand-over."""
    from sitl_mock import MockServer
    from tests.support.mockhelpers import fast_config
    with serve_with_pilot(proc, mock_server, tmp_path) as (srv, p, notify, gcs):
        got = []

        def notified(word, timeout):
            end = time.monotonic() + timeout
            while time.monotonic() < end:
                try:
                    got.append((time.monotonic(), notify.recv(4096)))
                except socket.timeout:
                    continue
                if word in got[-1][1]:
                    return got[-1][0]
            raise AssertionError(f"no {word!r} in {[g for _t, g in got][-10:]}")

        notified(b"READY=1", 40)
        notified(b"WATCHDOG=1", 10)
        ports = srv.addresses
        srv.stop()                                            # the old autopilot is gone ...
        t_down = time.monotonic()
        t_not_ready = notified(b"STATUS=not ready", 30)
        new = MockServer([f"udpin:127.0.0.1:{ports[0][1]}", f"udpin:127.0.0.1:{ports[1][1]}"],
                         fast_config(), speedup=5.0).start()   # ... a new one on the same ports
        try:
            t_ready = notified(b"READY=1", 60)
            between = [g for t, g in got if t_not_ready <= t < t_ready]
            assert not any(b"WATCHDOG=1" in g for g in between), between
            notified(b"WATCHDOG=1", 10)
            assert new.call(lambda ap, now: ap.params.get("GUID_TIMEOUT")) == pytest.approx(0.5)
            pilot_hands_over(gcs, new)
            wait(lambda: new.call(lambda ap, now: len(ap.sp_times)) > 25, 40, "the service to track")
            assert p.p.poll() is None
            print(f"\nautopilot replaced: not ready {t_not_ready - t_down:.2f} s after it went, "
                  f"READY=1 again {t_ready - t_not_ready:.2f} s later (wall, mock at 5x)")
        finally:
            new.stop()
