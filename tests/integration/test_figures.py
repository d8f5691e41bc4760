"""The mock's calibration figures in docs/results.md, pinned (sitl_mock's public
calibration API; ``python -m pytest -q -s tests/integration/test_figures.py``
prints them).

The replay is deterministic (lockstep over MAVLink), so the scores are held
to a few percent of docs/results.md's table, well inside the limit the mock's own
calibration test allows (0.10) and far from a lag-free mock (0.36-0.53).
The step timings come from telemetry sampled every 0.02 s: they are held to
one sample of docs/results.md's values.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from sitl_mock.calibration import load_recording, replay_mavlink, score, step_figures

REC = Path(__file__).resolve().parents[1] / "data" / "arducopter_sitl_steps.csv"
pytestmark = [pytest.mark.timeout(120)]

#: docs/results.md: RMS(mock - real) / RMS(command), calibrated mock
SCORES = {"vn": 0.038, "ve": 0.064, "vd": 0.040, "yaw_rate": 0.046}
#: docs/results.md: a 1 m/s step reaches 10/50/63/90 % at (mock) ... (ArduCopter SITL ...)
STEP_MOCK = {"step_t10_s": 0.30, "step_t50_s": 0.60, "step_t63_s": 0.72, "step_t90_s": 1.24}
STEP_SITL = {"step_t10_s": 0.32, "step_t50_s": 0.62, "step_t63_s": 0.74, "step_t90_s": 1.24}
SAMPLE_S = 0.02


def test_calibration_scores_pinned():
    s = score(load_recording(REC), replay_mavlink(load_recording(REC)))
    for axis, claim in SCORES.items():
        print(f"\nfigure: calibration {axis} RMS(mock-real)/RMS(cmd) = {s[axis]:.4f} (results.md {claim})")
        # docs/results.md rounds to 3 decimals: within rounding plus 3 %
        assert s[axis] == pytest.approx(claim, rel=0.03, abs=0.0005), (axis, s)


def test_step_timings_pinned_to_one_sample():
    f = step_figures()
    for key, claim in STEP_MOCK.items():
        print(f"\nfigure: mock {key} = {f[key]:.3f} s (results.md {claim}, ArduCopter SITL {STEP_SITL[key]})")
        assert abs(f[key] - claim) <= SAMPLE_S / 2 + 1e-9, (key, f[key])
        assert abs(f[key] - STEP_SITL[key]) <= 0.05, (key, f[key])    # the mock vs the real autopilot
    assert f["step_overshoot"] <= 0.03
