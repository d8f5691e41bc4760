"""``amm bench --quick --json`` runs in the suite: its ratios have floors, its
deterministic figures are pinned (``python -m pytest -q -s tests/integration/test_bench.py``
prints them). No absolute time is asserted: the machine is shared.

Floors: the controller's closed-form step against the numpy ``pinv`` baseline
timed interleaved in the same run (docs/results.md 10.5-10.8x; load slows both alike,
the floor at half the claim leaves room for the spread of a quick run); the
mock's lockstep real-time factor (docs/results.md 81-107 idle; the floor of 15 holds
with the other core saturated and still means a 60 s flight in 4 s).

The light section flies the short mission in real time against ``amm sitl``
(about 40 s of the quick run): its keys exist and are sane, and the peak
RSS, which load does not change, stays inside issue 11's 50 MB. The bare
pymavlink loop beside it (the floor) receives the flight's telemetry and
costs less than the flight.
"""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from tests.integration.test_lockstep_mock import PINNED, REL

SPEEDUP_FLOOR = 5.0
MOCK_RTF_FLOOR = 15.0


@pytest.fixture(scope="module")
def bench():
    # the tracking section (16 lockstep flights) has its own pins in test_lockstep_mock.py
    proc = subprocess.run([sys.executable, "-m", "companion", "bench", "--quick", "--json", "--skip", "tracking"],
                          capture_output=True, text=True, timeout=400)
    assert proc.returncode == 0, proc.stderr[-2000:]
    lines = [line for line in proc.stdout.splitlines() if line.strip()]
    assert len(lines) == 1, proc.stdout
    return json.loads(lines[0])


@pytest.mark.slow
@pytest.mark.timeout(420)
def test_bench_ratio_floors(bench):
    sp, rtf = bench["controller_speedup_vs_pinv"], bench["mock_realtime_factor"]
    print(f"\nfigure: bench controller {bench['controller_step_us']:.2f} us vs pinv "
          f"{bench['pinv_baseline_step_us']:.2f} us: {sp:.1f}x (floor {SPEEDUP_FLOOR}x); "
          f"mock real-time factor {rtf:.0f} (floor {MOCK_RTF_FLOOR})")
    assert sp >= SPEEDUP_FLOOR
    assert rtf >= MOCK_RTF_FLOOR
    assert bench["controller_calls_timed"] >= 4000


@pytest.mark.slow
@pytest.mark.timeout(420)
def test_bench_deterministic_figures_match_the_pins(bench):
    """The bench's budget and flown rows are the figures docs/results.md's benchmark
    table quotes: the same as the pinned lockstep flights and budget."""
    assert bench["budget.arm_every_cycle.57600.fraction_of_link"] == pytest.approx(1.71, rel=0.05)
    assert bench["budget.arm_every_cycle.57600.level"] == "refuse"
    assert bench["budget.no_arm.57600.fraction_of_link"] == pytest.approx(0.57, rel=0.05)
    for row, key in (("saddle", ("saddle", "")), ("short", ("short", "")), ("saddle_arm_5hz", ("saddle", "57600"))):
        assert bench[f"flown.{row}.landed"] is True
        for name, claim in PINNED[key].items():
            if f"flown.{row}.{name}" in bench:
                assert bench[f"flown.{row}.{name}"] == pytest.approx(claim, rel=REL), (row, name)
    assert bench["flown.saddle_arm_5hz.fraction_of_57600"] == pytest.approx(0.622, rel=0.05)


RSS_BOUND_MB = 50.0     # issue 11's goal; measured 40 MB (the lag fit after the landing is plain Python)


@pytest.mark.slow
@pytest.mark.timeout(420)
def test_bench_light_cpu_and_memory_next_to_the_baseline(bench):
    keys = ("cpu_per_cycle_us", "cpu_fraction_of_core", "peak_rss_mb", "baseline_cpu_per_cycle_us",
            "baseline_cpu_fraction_of_core", "baseline_peak_rss_mb", "cpu_per_cycle_vs_baseline",
            "peak_rss_vs_baseline", "floor_cpu_per_cycle_us", "floor_cpu_fraction_of_core", "cpu_per_cycle_vs_floor")
    print("\nfigure: bench light " + ", ".join(f"{k} {bench[k]:.4g}" for k in keys)
          + f" (load {bench['load_avg_1min']:.2f})")
    assert all(bench[k] > 0 for k in keys), {k: bench[k] for k in keys}
    assert bench["light_completed"] is True and bench["light_cycles"] > 1000
    assert bench["cpu_fraction_of_core"] < 0.5          # sane: a 50 Hz loop, not a spinning one
    assert bench["cpu_per_cycle_vs_baseline"] == pytest.approx(
        bench["cpu_per_cycle_us"] / bench["baseline_cpu_per_cycle_us"])
    assert bench["peak_rss_mb"] == pytest.approx(bench["peak_rss_vs_baseline"] * bench["baseline_peak_rss_mb"])
    assert bench["baseline_peak_rss_mb"] < bench["peak_rss_mb"] < RSS_BOUND_MB
    # the bare pymavlink loop took the flight's telemetry (87 messages/s measured) and costs less
    assert 60.0 < bench["floor_msgs_per_s"] < 120.0
    assert 0.0 < bench["floor_cpu_fraction_of_core"] < bench["cpu_fraction_of_core"]
    assert bench["cpu_per_cycle_vs_floor"] == pytest.approx(bench["cpu_per_cycle_us"] / bench["floor_cpu_per_cycle_us"])
