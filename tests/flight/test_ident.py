"""The inner-loop identifier (companion/flight/ident.py): a known FOPDT is recovered.

Tolerances are sized from a Monte Carlo of 160 random plants (G 0.5-1.5, tau
0.1-1.5 s, dead time 0-0.4 s, telemetry noise up to 0.03 m/s, random steps held
1-3 s, 30 s at 50 Hz): the worst errors were 2.1 % in G, 7.7 % in tau and
0.52 x (0.02 s + 0.05 tau) in the dead time (a long tau trades against the
dead time under noise). The bounds below are about twice those.
"""

import math
import random
import timeit

import pytest
from hypothesis import given, settings, strategies as st

from companion.flight import ident
from companion.flight.ident import AXES, LagIdentifier, fit_fopdt
from companion.flight.records import Attitude, LocalPosition, Setpoint

H = 0.02


def fly(g, tau, dead, noise, seed, *, duration=30.0, axis=0, amplitude=1.0, idt=None, t0=0.0):
    """A first-order-plus-dead-time plant driven by random steps at 50 Hz, simulated
    exactly per 2 ms (the delayed command held); measured at the end of each cycle."""
    rng = random.Random(seed)
    idt = idt or LagIdentifier(H)
    level, nxt, x, ci, cmds = 0.0, 0.0, 0.0, 0, []
    sub = 10
    dt = H / sub
    for k in range(int(round(duration / H))):
        tk = t0 + k * H
        if tk >= nxt:
            level, nxt = amplitude * rng.uniform(-1.0, 1.0), tk + rng.uniform(1.0, 3.0)
        cmds.append((tk, level))
        vel = [0.0, 0.0, 0.0]
        if axis < 3:
            vel[axis] = level
        idt.command(tk, tuple(vel), level if axis == 3 else 0.0)
        for s in range(sub):
            ts = tk + s * dt - dead + 1e-12
            while ci + 1 < len(cmds) and cmds[ci + 1][0] <= ts:
                ci += 1
            ud = cmds[ci][1] if cmds[ci][0] <= ts else 0.0
            x = g * ud + (x - g * ud) * math.exp(-dt / tau)
        meas = [rng.gauss(0.0, noise) for _ in range(3)]
        if axis < 3:
            meas[axis] += x
            idt.measure(tk + H, tuple(meas))
            idt.measure_yaw_rate(tk + H, rng.gauss(0.0, noise))
        else:
            idt.measure(tk + H, tuple(meas))
            idt.measure_yaw_rate(tk + H, x + rng.gauss(0.0, noise))
    return idt


@settings(max_examples=25, deadline=None)
@given(g=st.floats(0.5, 1.5), tau=st.floats(0.1, 1.5), dead=st.floats(0.0, 0.4),
       noise=st.floats(0.0, 0.03), axis=st.sampled_from([0, 1, 2, 3]), seed=st.integers(0, 10 ** 6))
def test_known_fopdt_is_recovered(g, tau, dead, noise, axis, seed):
    fits = fly(g, tau, dead, noise, seed, axis=axis).estimate()
    f = fits[AXES[axis]]
    assert f is not None
    assert f.gain == pytest.approx(g, rel=0.04)
    assert f.tau_s == pytest.approx(tau, rel=0.15)
    tol = 0.02 + 0.05 * tau
    assert abs(f.dead_s - dead) <= tol, (f, dead)
    lo, hi = f.dead_range_s
    assert lo <= f.dead_s <= hi and lo - tol <= dead <= hi + tol
    assert f.lag_s == pytest.approx(f.tau_s + f.dead_s)
    assert f.samples >= 1400 and f.fit_nrmse < 0.2
    # the other axes only saw noise: no command variance, not identified
    assert all(fits[a] is None for a in AXES if a != AXES[axis])


def test_noise_free_dead_time_on_the_grid_is_exact():
    f = fly(0.9, 0.5, 0.24, 0.0, 3).estimate()["n"]
    assert f.gain == pytest.approx(0.9, rel=1e-3)
    assert f.tau_s == pytest.approx(0.5, rel=0.01)
    assert f.dead_s == pytest.approx(0.24, abs=2e-3)


def test_steps_tell_the_split_a_slow_sinusoid_only_the_lag():
    """Random steps: the dead times that fit as well are a few grid steps. One sinusoid at
    0.5 rad/s (the 1 m/s circle's): tau + dead is found, the split is not (the phase is
    about w (tau + dead)), and dead_range_s says so."""
    f = fly(1.0, 0.4, 0.15, 0.0, 3).estimate()["n"]
    assert f.dead_range_s[1] - f.dead_range_s[0] <= 0.04
    idt = LagIdentifier(H)
    a, x, us = math.exp(-H / 0.4), 0.0, []
    for k in range(1500):
        u = 0.6 * math.sin(0.5 * k * H)
        us.append(u)
        idt.command(k * H, (u, 0.0, 0.0))
        x = a * x + (1 - a) * (us[k - 8] if k >= 8 else 0.0)      # dead time 8 steps, 0.16 s
        idt.measure((k + 1) * H, (x, 0.0, 0.0))
    f = idt.estimate()["n"]
    assert f.lag_s == pytest.approx(0.4 + 0.16, abs=0.01)
    assert f.dead_range_s[1] - f.dead_range_s[0] >= 0.2, f


def test_no_excitation_gives_none():
    idt = LagIdentifier(H)
    for k in range(2000):                      # hover: zero commands, noisy telemetry
        t = k * H
        idt.command(t, (0.0, 0.0, 0.0), 0.0)
        idt.measure(t + 0.01, (0.01 * math.sin(k), 0.0, 0.0))
    assert idt.estimate() == {a: None for a in AXES}
    assert idt.why["n"] == "not excited (30 s, command std 0.000 < 0.05)"     # the last 30 s
    # a command just under the threshold's standard deviation: still None
    small = fly(1.0, 0.5, 0.2, 0.0, 1, amplitude=0.05)
    assert small.estimate()["n"] is None
    # too short to fit (4 s < min_fit_s)
    short = fly(1.0, 0.5, 0.2, 0.0, 1, duration=4.0)
    assert short.estimate()["n"] is None and short.why["n"].startswith("not excited (4.0 s < 5 s)")


def test_a_fit_that_does_not_explain_the_telemetry_is_none():
    """Telemetry noise as large as the commands (the PX4 mock's estimate on the saddle):
    nrmse above max_nrmse, no estimate, and the note says why."""
    idt = fly(1.0, 0.5, 0.2, 0.6, 1)
    assert idt.estimate()["n"] is None
    assert idt.why["n"].startswith("not identified (nrmse ") and idt.why["n"].endswith(" > 0.3)")
    assert "north not identified (nrmse" in ident.describe(idt.estimate(), idt.why)
    lax = fly(1.0, 0.5, 0.2, 0.6, 1, idt=LagIdentifier(H, max_nrmse=math.inf)).estimate()["n"]
    assert lax is not None and lax.fit_nrmse > 0.3
    assert LagIdentifier(H).estimate() == {a: None for a in AXES}


def test_nan_and_out_of_order_input_is_ignored():
    clean = fly(1.0, 0.4, 0.2, 0.01, 7).estimate()["n"]
    idt = LagIdentifier(H)

    class Noisy:                               # the same stream with bad samples interleaved
        def command(self, t, vel, rate=None):
            idt.command(t, vel, rate)
            idt.command(t + 1e-4, (math.nan, 0.0, 0.0), 0.0)
            idt.command(t - 1.0, (5.0, 5.0, 5.0), 5.0)       # out of order
            idt.command(math.nan, (5.0, 5.0, 5.0))

        def measure(self, t, vel):
            idt.measure(t, vel)
            idt.measure(t + 1e-4, (math.inf, 0.0, 0.0))
            idt.measure(t - 0.5, (9.0, 9.0, 9.0))

        def measure_yaw_rate(self, t, r):
            idt.measure_yaw_rate(t, r)
            idt.measure_yaw_rate(t + 1e-4, math.nan)
    fly(1.0, 0.4, 0.2, 0.01, 7, idt=Noisy())
    assert idt.estimate()["n"] == clean


def test_memory_is_bounded_and_the_window_is_the_last():
    idt = fly(1.0, 0.4, 0.1, 0.0, 2, duration=30.0)         # an old plant ...
    fly(1.0, 0.8, 0.3, 0.0, 3, duration=40.0, idt=idt, t0=30.0)   # ... then the current one
    for s in (idt._cmd_v, idt._cmd_r, idt._meas_v, idt._meas_r):
        assert len(s) == len(s.rows()) == 3001
        times = s.columns()[0]
        assert times == sorted(times) == [r[0] for r in s.rows()]       # oldest first
    f = idt.estimate()["n"]
    assert f.tau_s == pytest.approx(0.8, rel=0.02) and f.dead_s == pytest.approx(0.3, abs=0.01)
    assert f.samples == pytest.approx(30.0 / H - 30, abs=3)


def test_a_telemetry_gap_restarts_the_window():
    idt = fly(1.0, 0.5, 0.2, 0.0, 4, duration=20.0)
    fly(1.0, 0.5, 0.2, 0.0, 5, duration=8.0, idt=idt, t0=21.0)       # 1 s without anything
    f = idt.estimate()["n"]
    assert f.samples < 8.0 / H                                        # only after the gap
    assert f.tau_s == pytest.approx(0.5, rel=0.05)


def test_estimate_is_cached_until_new_samples():
    idt = fly(1.0, 0.5, 0.2, 0.0, 4, duration=10.0)
    assert idt.fed
    first = idt.estimate()
    assert not idt.fed and idt.estimate() is first
    idt.command(100.0, (0.0, 0.0, 0.0))
    assert idt.fed
    idt.clear()
    assert idt.estimate() == {a: None for a in AXES}


def test_new_samples_after_an_estimate_refit_all_of_them():
    idt = fly(1.0, 0.5, 0.2, 0.0, 4, duration=10.0)
    whole = LagIdentifier(H)
    fly(1.0, 0.5, 0.2, 0.0, 4, duration=10.0, idt=whole)
    first = idt.estimate()
    assert first == whole.estimate()
    fly(1.0, 0.5, 0.2, 0.0, 5, duration=5.0, idt=idt, t0=10.0)
    fly(1.0, 0.5, 0.2, 0.0, 5, duration=5.0, idt=whole, t0=10.0)
    assert idt.fed
    again = idt.estimate()
    assert again is not first and again == whole.estimate() and not idt.fed


def test_bad_arguments():
    with pytest.raises(ValueError):
        LagIdentifier(0.0)
    with pytest.raises(ValueError):
        LagIdentifier(H, window_s=-1.0)


def test_fit_fopdt_on_arrays():
    """The fit alone, on a grid: a pure delay of 5 steps and tau = 0 + one step."""
    rng = random.Random(1)
    u = [rng.choice((-1.0, 1.0)) for _ in range(50) for _ in range(20)]
    a = math.exp(-H / 0.3)
    x, y = 0.0, []
    for k in range(len(u)):
        y.append(1.2 * x)
        x = a * x + (1 - a) * u[k - 5] if k >= 5 else 0.0
    f = fit_fopdt(u, y, H)
    assert f.gain == pytest.approx(1.2, rel=1e-3) and f.tau_s == pytest.approx(0.3, rel=0.01)
    assert f.dead_s == pytest.approx(5 * H, abs=2e-3) and f.fit_nrmse < 0.01


# --- the wiring helpers ------------------------------------------------------------------

def test_feed_setpoint_turns_flu_to_ned_as_the_encoder_does():
    idt = LagIdentifier(H)
    # facing north (ENU yaw pi/2): forward is north, left is west; up is -down; ENU rate +0.1 -> NED -0.1
    ident.feed_setpoint(idt, 1.0, Setpoint((1.0, 0.5, 0.2), 0.1), math.pi / 2)
    assert idt._cmd_v.rows()[-1] == pytest.approx((1.0, 1.0, -0.5, -0.2))
    assert idt._cmd_r.rows()[-1] == pytest.approx((1.0, -0.1))
    ident.feed_setpoint(idt, 1.02, Setpoint((math.nan, 0.0, 0.0), 0.0), 0.0)   # leaves as zero
    ident.feed_setpoint(idt, 1.04, Setpoint((1.0, 0.0, 0.0), 0.0), math.nan)   # no heading: zero
    assert idt._cmd_v.rows()[1:] == [(1.02, 0.0, 0.0, 0.0), (1.04, 0.0, 0.0, 0.0)]


def test_feed_telemetry_takes_ned_velocity_and_yaw_rate():
    idt = LagIdentifier(H)
    ident.feed_telemetry(idt, LocalPosition(2.0, 0, (0.0, 0.0, 3.0), (0.3, 0.7, 0.1)))   # ENU
    ident.feed_telemetry(idt, Attitude(2.0, 0, 0.0, 0.0, 0.0, 0.25))
    assert idt._meas_v.rows()[-1] == pytest.approx((2.0, 0.7, 0.3, -0.1))
    assert idt._meas_r.rows()[-1] == pytest.approx((2.0, -0.25))


def test_summary_and_note():
    fits = fly(1.0, 0.5, 0.2, 0.0, 4).estimate()
    s = ident.summary(fits)
    assert set(s) == set(AXES) and s["e"] is None and s["d"] is None and s["yaw"] is None
    assert set(s["n"]) == {"gain", "tau_s", "dead_s", "fit_nrmse", "samples", "command_std", "dead_range_s",
                          "lag_s"}
    assert ident.summary(None) == {a: None for a in AXES}
    text = ident.describe(fits)
    assert text.startswith("inner loop identified: north G 1.00 tau 0.50 s dead 0.20 s (0.20-0.20) "
                           "lag 0.70 s (nrmse 0.00)"), text
    assert "east not excited" in text


def test_intake_is_cheap():
    """The per-cycle cost: one setpoint, one LOCAL_POSITION_NED, one ATTITUDE (measured
    3-8 us on the 2-core test machine under load; the loop's budget is hundreds)."""
    idt = LagIdentifier(H)
    sp = Setpoint((0.3, 0.1, 0.05), 0.01, "track")
    clock = [0.0]

    def cycle():
        clock[0] += H
        now = clock[0]
        ident.feed_telemetry(idt, LocalPosition(now, 0, (1.0, 2.0, 3.0), (0.1, 0.2, 0.0)))
        ident.feed_telemetry(idt, Attitude(now, 0, 0.0, 0.0, 0.3, 0.01))
        ident.feed_setpoint(idt, now, sp, 0.3)
    n = 5000
    per_cycle = min(timeit.repeat(cycle, number=n, repeat=3)) / n
    print(f"\nfigure: identifier intake {per_cycle * 1e6:.1f} us per cycle")
    assert per_cycle < 100e-6
