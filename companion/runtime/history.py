"""The service's logs, bounded: a history of run folders, a new folder when one grows too
big, and one cycles.csv row per ``logs.idle_row_s`` while nothing flies.

``amm serve --out DIR`` writes each run into ``DIR/<UTC start>/``. :class:`RunHistory`
keeps at most ``logs.keep_runs`` of those folders and at most ``logs.max_total_mb``
of them together, removing the oldest first and never the current one; only folders
named like a run (``YYYYMMDD-HHMMSS[-N]``) are ever touched. :class:`LogRotation`
(an ``after_cycle`` hook) closes a run folder whose files passed ``logs.max_run_mb``
while the service waits (never mid-flight) and starts the next. :class:`IdleDecimation`
stands where cycles.csv stands and writes, in the phases in which nothing flies, the
first row of the phase and then one per ``logs.idle_row_s`` (a row every cycle was
5 KB/s while idle); every row of the others.
"""

from __future__ import annotations

import math
import re
import shutil
import time
from pathlib import Path

RUN_NAME = re.compile(r"\d{8}-\d{6}(-\d+)?")
#: Phases in which nothing flies: their cycles.csv rows are decimated, a log folder may rotate.
QUIET = ("connect", "wait_healthy", "idle")
MB = 1e6


def du(path: Path) -> int:
    return sum(f.stat().st_size for f in path.rglob("*") if f.is_file())


class RunHistory:
    def __init__(self, root: str | Path, keep_runs: int = 20, max_total_mb: float = 1000.0) -> None:
        self.root, self.keep_runs, self.max_total = Path(root), keep_runs, max_total_mb * MB
        self.current: Path | None = None
        self.removed: list[str] = []

    def runs(self) -> list[Path]:
        """The run folders, oldest first (their names are their UTC start)."""
        return sorted((d for d in self.root.iterdir() if d.is_dir() and RUN_NAME.fullmatch(d.name)),
                      key=lambda d: (d.name[:15], int(d.name[16:] or 0)))

    def new_run(self) -> Path:
        """A new run folder (the start's UTC time), then the history pruned."""
        stem = time.strftime("%Y%m%d-%H%M%S", time.gmtime())
        path, n = self.root / stem, 0
        while path.exists():
            n += 1
            path = self.root / f"{stem}-{n}"
        path.mkdir(parents=True)
        self.current = path
        self.prune()
        return path

    def prune(self) -> list[str]:
        """Remove the oldest runs beyond ``keep_runs`` or ``max_total_mb``; their names."""
        runs = self.runs()
        sizes = {r: du(r) for r in runs}
        total, gone = sum(sizes.values()), []
        for r in runs:
            if len(runs) - len(gone) <= self.keep_runs and total <= self.max_total:
                break
            if r == self.current:
                continue
            shutil.rmtree(r, ignore_errors=True)
            total -= sizes[r]
            gone.append(r.name)
        self.removed += gone
        return gone


class LogRotation:
    """``after_cycle``: a run folder past ``max_run_mb`` while nothing flies: a new one."""

    def __init__(self, history: RunHistory, tlog, csv, max_run_mb: float, then=None,
                 check_every: int = 50) -> None:
        self.history, self.tlog, self.csv, self.max = history, tlog, csv, max_run_mb * MB
        self.then, self.every, self.n = then, check_every, 0

    def __call__(self, runner, sched) -> None:
        self.n += 1
        if self.n % self.every == 0 and runner.phase.value in QUIET:
            size = self.tlog.size + self.csv.size
            if size >= self.max:
                old = self.history.current
                new = self.history.new_run()
                self.tlog.reopen(new / "flight.tlog")
                self.csv.reopen(new / "cycles.csv")
                gone = f"; removed {', '.join(self.history.removed[-3:])}" if self.history.removed else ""
                self.history.removed.clear()
                runner.note(f"new log folder {new} ({old.name} reached {size / MB:.1f} MB){gone}")
        if self.then is not None:
            self.then(runner, sched)


class IdleDecimation:
    """A cycles.csv sink that keeps every flying row and one quiet row per ``every_s``."""

    def __init__(self, inner, every_s: float) -> None:
        self.inner, self.every_s = inner, every_s
        self._last_t, self._last_phase = -math.inf, None
        self.skipped = 0

    def write(self, log) -> None:
        if log.phase not in QUIET or log.phase != self._last_phase or \
                log.t_s - self._last_t >= self.every_s - 1e-9:
            self.inner.write(log)
            self._last_t = log.t_s
        else:
            self.skipped += 1
        self._last_phase = log.phase

    def __getattr__(self, name):            # rows, path, close ... of the CSV
        return getattr(self.inner, name)
