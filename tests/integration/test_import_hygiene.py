"""What ``amm fly`` loads: the flight path imports no plotting, no scipy, no sweep
machinery, no browser automation (issue 11: a companion computer runs light).

Checked in a fresh interpreter, after the fly command's module is imported, a
mission loaded, the core made (the control law run once), the mission checked
(``amm check``), a UDP link opened
and drained (everything a ``--connect`` flight does before its loop) and the
inner loop's lag fitted, as after the landing.
"""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

HEAVY = ("matplotlib", "scipy", "pyarrow", "dask", "playwright", "tqdm", "pandas")

PROBE = """
import json, sys
from companion.cli import fly
from companion.runtime import app
from companion.runtime.clock import MonotonicClock
from companion.mavlink.link import Link
args, _ = fly.parse(["--connect", "udpout:127.0.0.1:15999", "--mission", "short"])
cfg = fly.load(args)
core = app.make_core(cfg)
h_d, hdot_d = core.trajectory.at(0.0)
core.control((0.0, 0.0, 3.0, 0.0, *cfg.mission.arm_posture_rad), h_d, hdot_d, 0.02)
app.check_feasible(cfg, core, app.track_duration(cfg, core), False)     # amm check, as fly runs it
app.check_budget(cfg, app.endpoint_of(cfg, True))
link = Link(app.endpoint_of(cfg, True), MonotonicClock())
assert link.open(), link.last_error
link.drain()
link.close(linger_s=0.0)
from companion.flight.ident import LagIdentifier          # the lag fit after the landing
idt, v = LagIdentifier(0.02), 0.0
for k in range(400):
    u = 0.5 if k % 100 < 50 else -0.5
    idt.command(k * 0.02, (u, 0.0, 0.0), 0.0)
    v += (u - v) * 0.05
    idt.measure(k * 0.02 + 0.02, (v, 0.0, 0.0))
assert idt.estimate()["n"] is not None
print(json.dumps(sorted(m for m in sys.modules)))
"""


@pytest.fixture(scope="module")
def loaded() -> set:
    proc = subprocess.run([sys.executable, "-c", PROBE], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr[-2000:]
    return set(json.loads(proc.stdout))


@pytest.mark.timeout(90)
def test_the_fly_path_imports_nothing_heavy(loaded):
    heavy = sorted(m for m in loaded if m.split(".")[0] in HEAVY)
    assert not heavy, heavy
    assert "companion.view.server" not in loaded          # the live view only with --view
    assert "companion.runtime.plots" not in loaded        # plots only after a landing, when asked for


@pytest.mark.timeout(90)
def test_the_fly_path_does_not_load_numpy(loaded):
    """numpy is 15 MB of the flight's ~38 MB peak: the law's hot path is plain floats
    (numpy only in its reference, companion.core.lazy) and mavutil is imported with
    numpy hidden from its optional quaternion (companion.mavlink.lean)."""
    assert "numpy" not in loaded and "numpy._core" not in loaded
