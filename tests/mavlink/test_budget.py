"""The link-budget figures of docs/results.md, pinned to +-5 % (``python -m pytest -q -s
tests/mavlink/test_budget.py`` prints them).

Sizes are measured with pymavlink (:func:`companion.runtime.app.measured_sizes`,
what ``amm fly`` checks at start); the plans are those of docs/results.md: 50 Hz
setpoints, a 1 Hz heartbeat, three joints commanded every cycle (refused)
or at the bounded rate.
"""

from __future__ import annotations

import pytest

from companion.mavlink import budget
from companion.runtime.app import measured_sizes

TOL = 0.05


def _plan(arm_hz: float) -> budget.Plan:
    return budget.Plan(control_hz=50.0, heartbeat_hz=1.0, joints=3, joint_command_hz=arm_hz)


def test_setpoints_alone_are_57_percent_of_57600_baud():
    """docs/results.md: the command stream while tracking is 57 % of 57600 baud, 28 % of 115200
    (setpoints + heartbeat: the arm moves too little to be commanded often)."""
    s = measured_sizes()
    out, _back = budget.planned_bytes_per_s(_plan(0.0), s)
    f57, f115 = (budget.check(_plan(0.0), s, baud).fraction for baud in (57600, 115200))
    print(f"\nfigure: budget setpoints+heartbeat {out:.0f} B/s = {f57:.1%} of 57600, {f115:.1%} of 115200")
    assert out == pytest.approx(3280.0, rel=TOL)
    assert f57 == pytest.approx(0.57, rel=TOL) and f115 == pytest.approx(0.285, rel=TOL)


def test_arm_every_cycle_is_171_percent_and_refused():
    """docs/results.md: arm commands every cycle would be 9871 B/s: 171 % / 86 %, refused."""
    s = measured_sizes()
    v57, v115 = (budget.check(_plan(50.0), s, baud) for baud in (57600, 115200))
    print(f"\nfigure: budget arm every cycle {v57.bytes_per_s_out:.0f} B/s = {v57.fraction:.1%} of 57600, "
          f"{v115.fraction:.1%} of 115200")
    assert v57.bytes_per_s_out == pytest.approx(9871.0, rel=TOL)
    assert v57.fraction == pytest.approx(1.71, rel=TOL) and v115.fraction == pytest.approx(0.86, rel=TOL)
    assert v57.level == v115.level == "refuse"


def test_bounded_arm_rate_warns_at_57600_passes_at_115200():
    """The shipped bound (5 Hz per joint) is planned at 68 % of 57600 (warn: above
    50 %) and 34 % of 115200 (ok); refusal starts above 80 %."""
    s = measured_sizes()
    v57, v115 = (budget.check(_plan(5.0), s, baud) for baud in (57600, 115200))
    assert v57.fraction == pytest.approx(0.68, rel=TOL) and v57.level == "warn"
    assert v115.fraction == pytest.approx(0.34, rel=TOL) and v115.level == "ok"
    assert budget.check(_plan(0.0), s, 57600 * 0.57 / 0.81).level == "refuse"   # just above 80 %


@pytest.mark.parametrize("baud, expect", [(None, 50.0), (921600, 50.0), (57600, 2.0)])
def test_arm_rate_takes_what_the_link_leaves(baud, expect):
    """The arm's command rate: every cycle on a network or a fast serial link, the
    floor on 57600 baud (the setpoints alone are already above half of it)."""
    plan = budget.Plan(control_hz=50.0, heartbeat_hz=1.0, joints=3, joint_command_hz=50.0, telemetry_hz=25.0)
    assert budget.arm_rate_hz(plan, measured_sizes(), baud, 0.5, 2.0, 50.0) == expect


def test_arm_rate_on_115200_fills_the_link_to_the_warning_and_no_further():
    s = measured_sizes()
    plan = budget.Plan(control_hz=50.0, heartbeat_hz=1.0, joints=3, joint_command_hz=50.0, telemetry_hz=25.0)
    rate = budget.arm_rate_hz(plan, s, 115200, 0.5, 2.0, 50.0)
    print(f"\nfigure: arm commands on 115200 baud: {rate:.1f} Hz per joint")
    assert 2.0 < rate < 50.0
    at = budget.check(budget.Plan(50.0, 1.0, 3, rate, 25.0), s, 115200)
    assert at.fraction == pytest.approx(0.5, rel=1e-6) and at.level == "ok"
    assert budget.check(budget.Plan(50.0, 1.0, 3, rate * 1.05, 25.0), s, 115200).level == "warn"


def test_fit_arm_rate_keeps_the_config_on_a_network_link_and_lowers_it_on_57600():
    from companion.mavlink.link import parse_url
    from companion.runtime.app import fit_arm_rate
    from companion.settings.config import load_config
    cfg = load_config("missions/short.toml")
    assert fit_arm_rate(cfg, parse_url("udpin:127.0.0.1:15001")).servos.max_rate_hz == 50.0
    assert fit_arm_rate(cfg, None).servos.max_rate_hz == 50.0
    slow = fit_arm_rate(cfg, parse_url("/dev/ttyUSB0,57600"))
    assert slow.servos.max_rate_hz == cfg.servos.min_rate_hz == 2.0
