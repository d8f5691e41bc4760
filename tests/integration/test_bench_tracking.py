"""amm bench --only tracking's own parts: the error spectrum, and that its last
cumulative row is the shipped defaults (so the table in docs/results.md ends on them)."""

from __future__ import annotations

import math

import pytest

from companion.cli import bench_tracking as bt
from companion.settings.config import load_config


def test_spectrum_finds_a_ringing_loop_and_a_slow_error():
    rate = 50.0
    ring = [(k / rate, None, None, None, (0.01 * math.sin(2 * math.pi * 1.5 * k / rate), 0.0, 0.0))
            for k in range(3000)]
    peak, share = bt.spectrum(ring, 0.0)
    assert peak == pytest.approx(1.5, abs=0.05) and share > 0.99
    slow = [(k / rate, None, None, None, (0.01 * math.sin(2 * math.pi * 0.1 * k / rate), 0.0, 0.0))
            for k in range(3000)]
    peak, share = bt.spectrum(slow, 0.0)
    assert peak == pytest.approx(0.1, abs=0.02) and share < 0.01
    assert all(math.isnan(x) for x in bt.spectrum(ring[:10], 0.0))


def test_the_last_cumulative_row_is_the_shipped_defaults():
    changes = bt.BASELINE
    for _name, delta in bt.ROWS:
        changes = bt._merge(changes, delta)
    shipped = load_config("missions/saddle.toml")
    row = load_config("missions/saddle.toml", changes)
    assert row.gains == shipped.gains
    assert (row.servos.max_rate_hz, row.servos.deadband_us) == (shipped.servos.max_rate_hz,
                                                                shipped.servos.deadband_us)
    assert load_config("missions/saddle.toml", bt.BASELINE).gains != shipped.gains
