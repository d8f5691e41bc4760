"""The SITL tier: real ArduCopter SITL and PX4 SITL (SIH) fly our missions.

Every test here skips, saying why, unless ``AMM_ARDUCOPTER`` / ``AMM_PX4`` name
the autopilots (docs/sitl.md). Each test starts its own instance on its own
ports from fresh parameters, ends it by its process group, and bounds its own
time. The figures each flight gives (by the autopilot's estimate, by SITL's
truth where it sends one, and the mock's lockstep prediction of the same
mission) are printed at the end of the run and written, one JSON object a
line, to ``$AMM_SITL_REPORT`` (default ``runs/sitl/report.jsonl``).
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

from tests.support.sitl import ROOT

ROWS: list[dict] = []


def report_path() -> Path:
    return Path(os.environ.get("AMM_SITL_REPORT", str(ROOT / "runs" / "sitl" / "report.jsonl")))


@pytest.fixture
def record():
    """record(row): one flight's figures, for the run's table and the report file."""
    def add(row: dict) -> None:
        ROWS.append(row)
        path = report_path()
        path.parent.mkdir(parents=True, exist_ok=True)
        with open(path, "a") as f:
            f.write(json.dumps(row) + "\n")
    return add


def _cm(x) -> str:
    return "-" if x is None else f"{100 * x:.2f}"


def pytest_terminal_summary(terminalreporter):
    if not ROWS:
        return
    tr = terminalreporter
    tr.section("SITL tier: rms / max error, cm (estimate: the autopilot's; truth: SIM_STATE; mock: lockstep)")
    tr.write_line(f"{'autopilot':<12} {'mission':<22} {'estimate':>15} {'truth':>15} {'mock':>15} {'mock/est':>9}")
    for r in ROWS:
        est = f"{_cm(r.get('rms_m'))} / {_cm(r.get('max_m'))}"
        tru = f"{_cm(r.get('true_rms_m'))} / {_cm(r.get('true_max_m'))}"
        mock = f"{_cm(r.get('mock_rms_m'))} / {_cm(r.get('mock_max_m'))}"
        ratio = "-" if not (r.get("mock_rms_m") and r.get("rms_m")) else f"{r['mock_rms_m'] / r['rms_m']:.2f}"
        tr.write_line(f"{r['autopilot']:<12} {r['mission']:<22} {est:>15} {tru:>15} {mock:>15} {ratio:>9}")
