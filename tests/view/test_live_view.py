"""The live view in a real browser during ``amm fly --sim --view`` (system chromium, headless)."""

from __future__ import annotations

import bisect
import math
import os
import shutil
import time
from pathlib import Path

import pytest

from tests.support.helpers import Proc, one_json
from tests.support.viewhelpers import (Chromium, PageLog, chromium_path, free_tcp_port, image_diff,
                                       image_stats, read_cycles, wait_for)

pytestmark = pytest.mark.slow
ORDER = ["connect", "wait_healthy", "set_mode", "arm", "takeoff", "goto_start", "track", "hold",
         "land", "done"]


def fly_with_page(out: Path, kill_browser_in_track: bool = False) -> dict:
    """Fly the short mission at 2x with the view on and a page open; what was seen."""
    chromium_path()
    from playwright.sync_api import sync_playwright
    port = free_tcp_port()
    fly = Proc(["fly", "--sim", "--speedup", "2", "--mission", "short", "--view", f"127.0.0.1:{port}",
                "--out", str(out), "--json"])
    browser = Chromium()
    pw = sync_playwright().start()
    seen: dict = {"fps": [], "shots": []}
    try:
        assert fly.wait_line("live view: http://127.0.0.1:", 30), fly.lines
        page = pw.chromium.connect_over_cdp(browser.ws).new_context(
            viewport={"width": 1280, "height": 720}).new_page()
        log = PageLog(page)
        page.goto(f"http://127.0.0.1:{port}/")
        assert wait_for(page, "window.__view && window.__view.phases.includes('track')", 90), \
            (page.evaluate("window.__view && window.__view.phases"), fly.lines[-12:])
        if kill_browser_in_track:
            time.sleep(2.0)
            seen["killed_at_t"] = page.evaluate("window.__view.last.t")
            browser.kill()
        else:
            time.sleep(1.0)
            for _ in range(3):                       # the update rate while tracking, over 2 s each
                n0, w0 = page.evaluate("[window.__view.frames, performance.now()]")
                time.sleep(2.0)
                n1, w1 = page.evaluate("[window.__view.frames, performance.now()]")
                seen["fps"].append((n1 - n0) / ((w1 - w0) / 1000))
            seen["shots"] = [page.screenshot()]
            time.sleep(0.5)
            seen["shots"].append(page.screenshot())
        rc, stdout = fly.finish(120)
        seen["rc"], seen["summary"] = rc, one_json(stdout)
        if not kill_browser_in_track:
            seen["stale_after_end"] = wait_for(page, "window.__view.stale", 10)
            seen["view"] = page.evaluate("({phases: window.__view.phases, received: window.__view.received,"
                                         " status: window.__view.status, opens: window.__view.opens})")
            seen["errors"] = log.errors
            seen["requests"] = log.requests
    finally:
        fly.kill()
        try:
            pw.stop()
        finally:
            browser.close()
    return seen


@pytest.fixture(scope="module")
def flight(tmp_path_factory):
    out = tmp_path_factory.mktemp("viewflight")
    seen = fly_with_page(out)
    seen["out"] = out
    shot = os.environ.get("AMM_VIEW_SCREENSHOT")      # the README's picture: taken here
    if shot:
        Path(shot).write_bytes(seen["shots"][0])
    return seen


def test_page_loads_without_console_error_and_flight_completes(flight):
    assert flight["rc"] == 0, flight["summary"]
    assert flight["errors"] == []
    # offline: every asset came from the companion (no CDN), the vendored three.js among them
    urls = flight["requests"]
    assert all(u.startswith("http://127.0.0.1:") or u.startswith("data:") for u in urls), urls
    assert any(u.endswith("/static/three/three.module.min.js") for u in urls)


def test_scene_draws_and_moves(flight):
    a, b = flight["shots"]
    colours, spread = image_stats(a)
    assert colours > 50 and spread > 0.02, (colours, spread)       # not a blank canvas
    assert image_diff(a, b) > 0.001                                 # the vehicle moved between them


def test_status_shows_the_phases_in_order(flight):
    shown = flight["view"]["phases"]
    flown = flight["summary"]["phases"]
    assert [p for p in shown if p in flown] == shown                # nothing invented
    assert shown == [p for p in flown if p in shown]                # in the flight's order
    for p in ("takeoff", "goto_start", "track", "hold", "land"):
        assert p in shown, shown
    assert flight["stale_after_end"], "the page did not show 'stale' after the server went away"


def test_update_rate_at_least_20_hz(flight):
    """Frames received per second by the page while tracking (the server paces 25 Hz)."""
    fps = sorted(flight["fps"])
    assert fps[len(fps) // 2] >= 20.0, fps


def test_frames_are_the_rows_of_cycles_csv(flight):
    rows = read_cycles(flight["out"] / "cycles.csv")
    times = [float(r["t_s"]) for r in rows]
    got = [f for f in flight["view"]["received"] if f[1] == "track"]
    assert len(got) > 100
    matched = 0
    for t, phase, h, hd in got:
        # the row of the frame's cycle: the nearest time, within the two roundings (the frame's
        # 5 decimals, the CSV's 6 significant digits); matching the text missed 5-13 % of them
        k = bisect.bisect_left(times, t)
        near = [i for i in (k - 1, k) if 0 <= i < len(times) and abs(times[i] - t) <= 6e-5]
        if not near:
            continue
        r = rows[min(near, key=lambda i: abs(times[i] - t))]
        matched += 1
        assert r["phase"] == phase
        for i, ax in enumerate("xyz"):
            for got_v, logged in ((h[i], r[f"h_{ax}"]), (hd[i], r[f"hd_{ax}"])):
                if got_v is None:                        # NaN in the log is null on the wire
                    assert logged == "nan"
                else:
                    assert math.isclose(got_v, float(logged), abs_tol=2e-5)
    assert matched >= 0.9 * len(got), (matched, len(got))


def test_killing_the_browser_mid_flight_changes_nothing(tmp_path):
    """The flight does not notice: it completes, every tracking deadline is a cycle
    (or a counted overrun), and the loop does not stall after the kill.

    What the kill could do to the loop is a stall: the view's thread blocked on
    the dead page's socket while holding what the loop needs. So the longest gap
    between tracking cycles in the 3 s after the kill must be no longer than the
    longest in the 3 s before it, or 0.25 s (12 cycles) at most. Single late
    cycles are the machine's load (2 shared cores: chromium's software WebGL
    before the kill, its teardown right after it; the same flight without any
    browser shows them too), so they are not counted against the kill: counted,
    they made this test fail on an idle machine as well as a loaded one."""
    seen = fly_with_page(tmp_path, kill_browser_in_track=True)
    s = seen["summary"]
    assert seen["rc"] == 0 and s["completed"], s
    rows = read_cycles(tmp_path / "cycles.csv")
    track = [float(r["t_s"]) for r in rows if r["phase"] == "track"]
    period = 1.0 / 50
    # 15 s of tracking at 50 Hz: every deadline ran a cycle, but for the overruns counted
    assert 750 - s["overruns"] - 1 <= len(track) <= 751, (len(track), s["overruns"])
    t_kill = seen["killed_at_t"]

    def gaps(t0, t1):
        return [b - a for a, b in zip(track, track[1:]) if t0 <= a < t1]
    before, after = gaps(t_kill - 3.0, t_kill), gaps(t_kill, t_kill + 3.0)
    assert len(before) > 100 and len(after) > 100, (len(before), len(after))
    # no stall after the kill: its longest gap is within what the load gave before it
    assert max(after) <= max(max(before), 0.25), (max(before), max(after), period)


def open_replay(browser, source, tmp_name):
    port = free_tcp_port()
    view = Proc(["view", str(source), "--mission", "short", "--port", str(port)])
    assert view.wait_line(f"view: http://127.0.0.1:{port}/", 60), view.lines
    page = browser.new_context(viewport={"width": 1280, "height": 720}).new_page()
    log = PageLog(page)
    page.goto(f"http://127.0.0.1:{port}/")
    assert wait_for(page, "window.__view.replay && window.__view.rp", 30)
    return view, page, log


@pytest.fixture
def cdp_browser():
    chromium_path()
    from playwright.sync_api import sync_playwright
    proc = Chromium()
    pw = sync_playwright().start()
    try:
        yield pw.chromium.connect_over_cdp(proc.ws)
    finally:
        pw.stop()
        proc.close()


def track_of(frames):
    return [f for f in frames if f["phase"] == "track"]


def test_replay_of_the_run_shows_the_flown_path(flight, cdp_browser):
    """The page gets exactly the cycles.csv rows behind fig6_path.png; the slider and play work."""
    view, page, log = open_replay(cdp_browser, flight["out"], "run")
    try:
        frames = page.evaluate("window.__view.replay.frames")
        rows = [r for r in read_cycles(flight["out"] / "cycles.csv") if r["phase"] == "track"]
        got = track_of(frames)
        assert len(got) == len(rows) > 100
        for f, r in zip(got, rows):
            for i, ax in enumerate("xyz"):
                for got_v, logged in ((f["h"][i], r[f"h_{ax}"]), (f["hd"][i], r[f"hd_{ax}"])):
                    assert logged == "nan" if got_v is None else math.isclose(got_v, float(logged),
                                                                              abs_tol=1e-5)
            # the vehicle and arm drawn end where the logged h is (pose from the tlog, arm_points)
            if "pts" in f and None not in f["h"]:
                assert math.dist(f["pts"][3], f["h"]) < 0.01
        shot = page.screenshot()
        colours, spread = image_stats(shot)
        assert colours > 50 and spread > 0.02
        out = os.environ.get("AMM_VIEW_SCREENSHOT")
        if out:
            Path(out).with_name(Path(out).stem + "-replay.png").write_bytes(shot)
        # play at 8x from the start: the replay clock runs about 8x the wall clock
        page.select_option("#r-speed", "8")
        page.evaluate("window.__view.rp.t = window.__view.rp.t0")
        page.click("#r-play")
        t_a, w_a = page.evaluate("[window.__view.rp.t, performance.now()]")
        time.sleep(1.5)
        t_b, w_b = page.evaluate("[window.__view.rp.t, performance.now()]")
        rate = (t_b - t_a) / ((w_b - w_a) / 1000)
        assert 6.0 < rate < 8.5, rate
        page.fill("#r-slider", "500")
        page.dispatch_event("#r-slider", "input")
        t_mid = page.evaluate("window.__view.rp.t - window.__view.rp.t0")
        t_all = page.evaluate("window.__view.rp.t1 - window.__view.rp.t0")
        assert abs(t_mid / t_all - 0.5) < 0.05 or page.evaluate("window.__view.rp.playing")
        assert log.errors == []
    finally:
        view.kill()


def test_replay_of_a_bare_tlog_rebuilds_the_same_path(flight, cdp_browser):
    """From flight.tlog alone (companion's estimator, servo calibration, kinematics):
    the same tracking cycles, the flown path within 5 cm at worst (measured: 4.2 cm
    in the worst of 3000 cycles of this socket flight, 1.0 cm in lockstep; the
    replay's pose is the telemetry carried forward, the companion's its
    estimator's, and the shipped law moves the vehicle more briskly; the
    arm agrees to a PWM microsecond), h_d within 1 mm."""
    view, page, log = open_replay(cdp_browser, flight["out"] / "flight.tlog", "tlog")
    try:
        got = track_of(page.evaluate("window.__view.replay.frames"))
        rows = [r for r in read_cycles(flight["out"] / "cycles.csv") if r["phase"] == "track"]
        assert abs(len(got) - len(rows)) <= 1, (len(got), len(rows))
        worst_h = worst_hd = 0.0
        times = [float(r["t_s"]) for r in rows]
        t_shift = times[0] - got[0]["t"]                         # the replay counts from its first setpoint
        paired = 0
        for f in got[1:]:
            k = min(range(len(times)), key=lambda i: abs(times[i] - f["t"] - t_shift))
            r = rows[k] if abs(times[k] - f["t"] - t_shift) < 0.003 else None   # the tlog's clock is in ms
            if r is None or None in f["h"] or "nan" in (r["h_x"], r["hd_x"]):
                continue                                          # a stale estimate: no h either side
            paired += 1
            worst_h = max(worst_h, math.dist(f["h"], [float(r[f"h_{a}"]) for a in "xyz"]))
            worst_hd = max(worst_hd, math.dist(f["hd"], [float(r[f"hd_{a}"]) for a in "xyz"]))
        assert paired > 0.9 * len(rows), (paired, len(rows))
        assert worst_h < 0.05 and worst_hd < 0.001, (worst_h, worst_hd)
        colours, spread = image_stats(page.screenshot())
        assert colours > 50 and spread > 0.02
        assert log.errors == []
    finally:
        view.kill()
