"""The inner loop identified in flight against the mock (ArduPilot profile), checked
against an offline fit of the same model to the mock's own step responses.

The step responses are flown over MAVLink in lockstep (``sitl_mock.calibration``'s
hover and setpoint helpers): from hover, +A, 0, -A, 0 m/s held 5 s each, setpoints
at 50 Hz, LOCAL_POSITION_NED at 50 Hz stamped on arrival, the same timing as the
companion's lockstep flight, which flies the saddle with the paper's law (the previous
defaults: no acceleration feedforward, split or null-space motion) for this comparison (with it, the velocity command sees the loop with its feedforward
acting: a far smaller effective lag, checked separately). The mock's loop is jerk-limited, so its FOPDT fit
depends on the amplitude (measured: north lag tau + dead 0.54 s at 0.02 m/s, 0.57 s
at 0.2 m/s, 0.71 s at 1 m/s; down 0.31 / 0.37 / 0.70 s); the saddle commands about
0.06-0.14 m/s, so the flight is compared with the fits at 0.05-0.2 m/s.

Tolerance, sized from what was measured (lockstep, deterministic): the step fits at
0.05-0.2 m/s spread by up to 0.05 s in dead time and 0.03 s in tau; the saddle's
north fit lands within 0.035 s of them in tau and dead time, its down fit 0.04 s
below them in tau and 0.06 s below in tau + dead (a slow sinusoid is not shaped by
the jerk limit, a step is). The slow saddle does not pin the split (its
dead_range_s, the dead times that fit as well on the same lag, is 0-0.36 s north),
the steps do (at most 0.06 s wide). 0.1 s on tau, dead time and their sum covers these and
still fails an axis swap (north 0.55 s against down 0.26 s), a sign or frame error
(no fit, or G near -1) and a time base off by more than five cycles.
"""

import pytest

from companion.flight.ident import AXES, LagIdentifier
from sitl_mock.calibration import _airborne, _velocity_setpoint
from companion.cli.lockstep import fly_lockstep
from sitl_mock.config import MockConfig, with_changes
from tests.integration.test_lockstep_mock import _cfg

#: The mock without its estimate's velocity error: the fit is checked against the dynamics
#: themselves (that error, about 0.006 m/s, is 5-10 % of the saddle's commands).
CLEAN = with_changes(MockConfig(), "noise", estimate="off")


def flown(name, variant):
    return fly_lockstep(_cfg(name, variant), CLEAN).summary()

TOL_S = 0.1
AMPLITUDES = (0.05, 0.1, 0.2)


def step_fits(axis: int, amplitude: float, hold_s: float = 5.0):
    """The FOPDT fit of the mock's response to +A, 0, -A, 0 on one axis (0 n, 1 e, 2 d)."""
    gcs = _airborne(CLEAN, 5.0)
    idt = LagIdentifier(0.02, min_command_std=0.0)
    for level in (amplitude, 0.0, -amplitude, 0.0):
        for _ in range(int(round(hold_s / 0.02))):
            v = [0.0, 0.0, 0.0]
            v[axis] = level
            idt.command(gcs.link.t, v, 0.0)
            gcs.send(_velocity_setpoint(*v, 0.0))
            for m in gcs.run(0.02, 0.02):
                if m.get_type() == "LOCAL_POSITION_NED":
                    idt.measure(m.rx_t, (m.vx, m.vy, m.vz))
    return idt.estimate()[AXES[axis]]


@pytest.fixture(scope="module")
def steps():
    return {(a, amp): step_fits(a, amp) for a in (0, 2) for amp in AMPLITUDES}


def test_saddle_flight_identifies_the_mock_step_lag(steps):
    # the plain velocity loop, as the steps fly it: the paper's law (no acceleration
    # feedforward, no split, no null-space motion of the arm exciting the vertical)
    s = flown("saddle", "paper")
    lag = s["identified_lag"]
    assert set(lag) == set(AXES)
    # east: the saddle's constant 0.07 m/s (no variance): not identified
    assert lag["e"] is None, lag["e"]
    for axis in (0, 2):
        got = lag[AXES[axis]]
        assert got is not None, lag
        fits = [steps[(axis, amp)] for amp in AMPLITUDES]
        print(f"\nfigure: saddle {AXES[axis]} identified tau {got['tau_s']:.3f} dead {got['dead_s']:.3f} "
              f"{got['dead_range_s']} lag {got['lag_s']:.3f} G {got['gain']:.3f}; steps " +
              ", ".join(f"{amp:g} m/s tau {f.tau_s:.3f} dead {f.dead_s:.3f} {f.dead_range_s}"
                        for amp, f in zip(AMPLITUDES, fits)))
        for key, of in (("tau_s", lambda f: f.tau_s), ("dead_s", lambda f: f.dead_s),
                        ("lag_s", lambda f: f.lag_s)):
            lo, hi = min(of(f) for f in fits), max(of(f) for f in fits)
            assert lo - TOL_S <= got[key] <= hi + TOL_S, (AXES[axis], key, got[key], lo, hi)
        assert got["gain"] == pytest.approx(fits[1].gain, abs=0.05)
        lo, hi = got["dead_range_s"]
        # the steps' split fits the flight (measured: down 0.04 s outside the flight's range with K 4)
        assert lo - 0.05 <= fits[1].dead_s <= hi + 0.05
        assert all(f.dead_range_s[1] - f.dead_range_s[0] <= 0.1 for f in fits)    # steps tell the split
        assert got["fit_nrmse"] < 0.1 and got["samples"] >= 1400


def test_with_the_acceleration_feedforward_the_velocity_command_sees_little_lag():
    """Shipped defaults: the setpoint's acceleration primes the autopilot's shaper, so the
    velocity the vehicle flies follows the velocity command with a small effective lag
    (measured 0.04 s north against 0.55 s without): what the feedforward buys, identified."""
    plain, fed = (flown("saddle", v)["identified_lag"]["n"] for v in ("paper", ""))
    print(f"\nfigure: saddle north effective lag {fed['lag_s']:.3f} s with the acceleration, "
          f"{plain['lag_s']:.3f} s without")
    assert fed["lag_s"] < 0.15 and fed["lag_s"] < 0.2 * plain["lag_s"]
    assert fed["gain"] == pytest.approx(1.0, abs=0.05)


def test_step_fits_match_the_calibration():
    """The offline fit of the 1 m/s north step: 63 % in about 0.74 s with 0.2-0.3 s dead
    time (the mock's calibration to ArduCopter SITL): tau + dead 0.65-0.8 s."""
    f = step_fits(0, 1.0)
    print(f"\nfigure: mock 1 m/s north step tau {f.tau_s:.3f} dead {f.dead_s:.3f} lag {f.lag_s:.3f}")
    assert 0.2 <= f.dead_s <= 0.3 and 0.65 <= f.lag_s <= 0.8 and f.gain == pytest.approx(1.0, abs=0.02)


def test_wiring_fed_while_going_to_the_start_and_tracking_noted_once():
    """The short mission: the identifier is fed from the go-to-start to the end of tracking
    only, is fitted after the flight loop (never inside a cycle: the fit and numpy's
    import took 50 cycles at --speedup 10, enough for PX4's offboard-loss failsafe),
    notes once; the summary carries the same figures."""
    from companion.cli.lockstep import fly_lockstep
    from companion.settings.config import load_config
    runner = fly_lockstep(load_config("missions/short.toml"))
    assert not any(text.startswith("inner loop identified:") for _t, text in runner.tally.notes)
    lag = runner.summary()["identified_lag"]
    notes = runner.tally.notes
    t_goto = next(t for t, text in notes if text.startswith("takeoff -> goto_start"))
    t_end = next(t for t, text in notes if text.startswith("track -> hold"))
    t_land = next(t for t, text in notes if text.startswith("hold -> land"))
    found = [(t, text) for t, text in notes if text.startswith("inner loop identified:")]
    assert len(found) == 1, found
    t_note, text = found[0]
    assert t_note >= t_land and runner.finished                  # after the flight
    assert runner.summary()["identified_lag"] == lag              # fitted once
    assert lag["n"] is not None and lag["e"] is None
    assert f"north G {lag['n']['gain']:.2f} tau {lag['n']['tau_s']:.2f} s" in text
    assert lag["n"]["samples"] <= (t_end - t_goto) / 0.02 + 1   # nothing from before or after
    print(f"\nfigure: short mission: {text}")
