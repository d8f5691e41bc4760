"""The service's logs stay bounded (issue 20, item 9): a history of run folders kept by
count and total size (``[logs]``), a run folder that grows too big is closed and a new
one started while the service waits, and cycles.csv has one row per ``logs.idle_row_s``
while nothing flies (a row a cycle was 5 KB/s, 430 MB a day with the tlog)."""

from __future__ import annotations

import csv as csvmod
import time

import pytest

from companion.flight.intents import CycleLog
from companion.runtime.flightlog import CycleCsv
from tests.support.helpers import proc  # noqa: F401 (fixture)

pytestmark = pytest.mark.timeout(90)


def make_runs(root, names, size=1000):
    for name in names:
        d = root / name
        d.mkdir(parents=True)
        (d / "cycles.csv").write_bytes(b"x" * size)


def test_history_keeps_the_newest_runs_by_count_and_by_size_and_nothing_else(tmp_path):
    from companion.runtime.history import RunHistory
    names = [f"202401{d:02d}-120000" for d in range(1, 11)]          # 10 runs, 1000 B each
    make_runs(tmp_path, names)
    (tmp_path / "notes.txt").write_text("the operator's")             # not a run: never touched
    (tmp_path / "flights-archive").mkdir()
    hist = RunHistory(tmp_path, keep_runs=4, max_total_mb=1.0)
    current = hist.new_run()
    left = sorted(p.name for p in tmp_path.iterdir())
    assert left == sorted(names[-3:] + [current.name, "notes.txt", "flights-archive"])
    (current / "cycles.csv").write_bytes(b"x" * 1000)
    # by size: 2.5 kB allowed: the current run and the newest old one
    hist = RunHistory(tmp_path, keep_runs=100, max_total_mb=0.0025)
    current2 = hist.new_run()
    (current2 / "cycles.csv").write_bytes(b"y" * 100)
    hist.prune()
    runs = sorted(p.name for p in tmp_path.iterdir() if p.name[:1].isdigit())
    assert current2.name in runs and current.name in runs and len(runs) <= 3
    assert sum(f.stat().st_size for r in runs for f in (tmp_path / r).iterdir()) <= 2500


def _log(t, phase):
    return CycleLog(t, phase, (0.0,) * 3, (0.0,) * 3, (0.0,) * 3, (0.0,) * 7, (0.0, -0.5, 1.2), False, 0.02, "")


def test_idle_cycles_are_decimated_and_flying_ones_are_not(tmp_path):
    from companion.runtime.history import IdleDecimation
    out = CycleCsv(tmp_path / "cycles.csv")
    sink = IdleDecimation(out, every_s=1.0)
    t = 0.0
    for phase, seconds in (("connect", 5.0), ("wait_healthy", 3.0), ("idle", 100.0), ("track", 10.0),
                           ("hold", 2.0), ("idle", 20.0)):
        for _ in range(int(round(seconds * 50))):
            sink.write(_log(t, phase))
            t += 0.02
    out.close()
    rows = list(csvmod.DictReader((tmp_path / "cycles.csv").open()))
    by_phase = {}
    for r in rows:
        by_phase[r["phase"]] = by_phase.get(r["phase"], 0) + 1
    assert by_phase["track"] == 500 and by_phase["hold"] == 100          # every flying cycle
    assert 118 <= by_phase["idle"] <= 124                                # 120 s idle: one a second
    assert by_phase["connect"] <= 6 and by_phase["wait_healthy"] <= 4
    phases = [r["phase"] for r in rows]
    assert phases.index("track") > 0 and phases[phases.index("track") - 1] == "idle"   # changes kept


@pytest.mark.timeout(120)
def test_serve_keeps_a_bounded_history_of_run_folders(proc, tmp_path):
    """Five old runs, keep_runs = 3: at start the oldest go; a run folder over
    max_run_mb is closed while waiting and a new one started, still at most 3."""
    out = tmp_path / "logs"
    make_runs(out, [f"202401{d:02d}-120000" for d in range(1, 6)])
    cfg = tmp_path / "amm.toml"
    cfg.write_text('base = "missions/short.toml"\n[logs]\nkeep_runs = 3\nmax_run_mb = 0.002\nidle_row_s = 0.1\n')
    p = proc(["serve", "--config", str(cfg), "--connect", "udpout:127.0.0.1:15987", "--out", str(out)])
    try:
        end = time.monotonic() + 60
        while time.monotonic() < end:
            runs = sorted(d.name for d in out.iterdir())
            new = [r for r in runs if not r.startswith("202401")]
            if len(new) >= 2:
                break
            time.sleep(0.2)
        assert len(new) >= 2, (runs, p.lines[-5:])              # rotated while waiting
        assert len(runs) <= 3, runs                              # and the history stayed at 3
        assert any("new log folder" in line for line in p.lines), p.lines[-5:]
    finally:
        p.kill()
