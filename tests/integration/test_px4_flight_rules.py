"""Take-off, go-to-start and the hold as the companion flies them on both
mock profiles (lockstep; issue 9 items 1, 2, 14).

* NAV_TAKEOFF goes once per take-off (resent only while unacknowledged:
  PX4 restarts its take-off on every one); on PX4 param7 is the AMSL
  altitude of the HOME_POSITION seen after arming plus the take-off height.
* PX4 ends its take-off itself (AUTO.TAKEOFF -> AUTO.LOITER) where it judges
  it done; that is the end of our take-off too.
* Go-to-start on PX4's noisy estimate: arrival judged on window means.
* The hold keeps the end effector at the last point with the control law.
"""

from __future__ import annotations

import math

import pytest

from companion.cli.lockstep import fly_lockstep
from companion.cli.sweep_flight import build_mock
from companion.settings.config import load_config

pytestmark = pytest.mark.timeout(180)
MISSION = {"ardupilot": "missions/saddle.toml", "px4": "missions/saddle_px4.toml"}


class Sent:
    """A tlog stand-in: keeps what the companion sent."""

    def __init__(self) -> None:
        self.out: list = []

    def write(self, data: bytes, direction: str = "out", *a, **kw) -> None:
        pass


def fly(profile: str, companion: dict | None = None, mock: dict | None = None, each=None):
    cfg = load_config(MISSION[profile], companion)
    return cfg, fly_lockstep(cfg, build_mock(mock or {}, None, cfg, "test"), each=each)


def takeoff_commands(runner) -> list:
    return [c for c in runner.flight.tally.commands_sent if c[0] == "TAKEOFF"] \
        if hasattr(runner.flight.tally, "commands_sent") else None


@pytest.mark.parametrize("profile", ["ardupilot", "px4"])
def test_takeoff_command_sent_once(profile, monkeypatch):
    from companion.flight import commands as cmd_mod
    from companion.flight.records import CommandKind
    sent = []
    real_want = cmd_mod.CommandTracker.want

    def counting_want(self, now, command, make_msg, tag=None):
        msg = real_want(self, now, command, make_msg, tag)
        if msg is not None and command is CommandKind.TAKEOFF:
            sent.append((now, msg))
        return msg

    monkeypatch.setattr(cmd_mod.CommandTracker, "want", counting_want)
    cfg, runner = fly(profile)
    s = runner.summary()
    assert s["completed"] and s["landed"], s["failsafes"]
    print(f"\nfigure: {profile} NAV_TAKEOFF sent {len(sent)}")
    assert len(sent) == 1, [m.params for _t, m in sent]
    params = sent[0][1].params
    if profile == "px4":
        # the home PX4 reported (HOME_POSITION, in its estimate's frame: the mock's px4 profile
        # carries PX4's local height offset, so not the configured home's altitude)
        home_amsl = runner.flight.vehicle.home_amsl_m
        assert home_amsl != pytest.approx(runner_home(cfg), abs=0.01)
        assert params[6] == pytest.approx(home_amsl + cfg.mission.takeoff_alt_m, abs=0.01)
        assert all(math.isnan(p) for p in params[3:6])
    else:
        assert params[6] == cfg.mission.takeoff_alt_m


def runner_home(cfg) -> float:
    return build_mock({}, None, cfg, "test").autopilot.home[2]


def test_px4_takeoff_ends_where_px4_ends_it():
    """PX4 levels a little short of the target (here 5 cm, beyond a 1 cm
    tolerance) and switches to AUTO.LOITER: the take-off is over."""
    _cfg, runner = fly("px4", {"mission": {"takeoff_tolerance_m": 0.01}})
    s = runner.summary()
    assert s["completed"], s["failsafes"]
    assert "goto_start" in s["phases"]


def _at_start_samples(profile: str, companion: dict | None = None):
    """(t, |e|, |v|, e, v) of each cycle while the end effector holds the start (hover)."""
    samples = []

    def each(r, lk):
        f = r.flight
        if f.phase.value != "track":
            return
        est = f.estimator.estimate(r.clock.now())
        e = r.last_output.e if r.last_output is not None else None
        if est.state is None or e is None or not all(math.isfinite(x) for x in e):
            return
        samples.append((r.clock.now(), math.sqrt(sum(x * x for x in e)),
                        math.sqrt(sum(v * v for v in est.state.vel_enu)), e, est.state.vel_enu))

    hover = {"trajectory": {"name": "hover"}, "mission": {"duration_s": 20.0, "settle_s": 0.0}}
    for k, v in (companion or {}).items():
        hover.setdefault(k, {}).update(v)
    cfg, runner = fly(profile, hover, each=each)
    assert runner.summary()["completed"], runner.summary()["failsafes"]
    return cfg, samples


def test_goto_start_on_px4_judged_on_window_means():
    """Holding the start on the PX4 mock's estimate, the old criterion (every
    sample within 5 cm and below 0.1 m/s for 0.5 s) never holds (real PX4: in
    2.7 % of cycles); the window means with the PX4 mission's declared
    tolerances (saddle_px4.toml) hold nearly always. Flown with the vehicle
    doing the holding, as in the go-to-start (the arm at its posture): the
    paper's single weighting, no null space, K 1, L 0.5, no velocity-bias observer: the
    shipped law's light arm and the PX4 mission's observer (gains.velocity_bias) would
    cancel most of the estimate's wander at the end effector."""
    paper = {"gains": {"K": [1.0] * 3, "L": [0.5] * 3, "W_corr": [1.0] * 4 + [10.0] * 3,
                       "nullspace": {"enabled": False}, "accel_ff": False,
                       "velocity_bias": {"enabled": False}}}
    cfg, samples = _at_start_samples("px4", paper)
    ms = cfg.mission
    assert len(samples) > 500
    old_run = _longest_run(samples, lambda x: x[1] < 0.05 and x[2] < 0.1)
    means = _window_mean_passes(samples, ms.goto_settle_s, ms.goto_tolerance_m, ms.goto_settle_speed_mps)
    print(f"\nfigure: PX4 mock at the start: longest run of the old per-sample criterion {old_run:.2f} s "
          f"(needs 0.5 s); window means pass in {means:.0%} of cycles")
    assert old_run < 0.5
    assert means > 0.9


def test_ardupilot_at_start_unchanged_by_the_estimate_model():
    """ArduPilot's estimate is the truth: the shipped 5 cm / 0.1 m/s hold at once."""
    cfg, samples = _at_start_samples("ardupilot")
    assert _longest_run(samples, lambda x: x[1] < 0.05 and x[2] < 0.1) > 10.0


def test_goto_start_timeout_names_the_figure_that_failed():
    """PX4 mock with a tolerance tighter than its estimate gives (3 cm, 0.05 m/s): it times
    out, and says why. (At ArduPilot's 5 cm / 0.1 m/s the 1 s window means pass in about 2 %
    of cycles on the calibrated PX4 mock: rarely, but once in 20 s.)"""
    _cfg, runner = fly("px4", {"mission": {"goto_tolerance_m": 0.03, "goto_settle_speed_mps": 0.05,
                                           "goto_settle_s": 1.0},
                               "failsafe": {"phase_timeout_s": 20.0}})
    s = runner.summary()
    assert not s["completed"] and "track" not in s["phases"]
    reason = s["failsafes"][0]["reason"]
    print(f"\nfigure: {reason}")
    assert reason.startswith("go-to-start timed out: mean ") and "over 1 s" in reason


def _longest_run(samples, ok) -> float:
    best, start = 0.0, None
    for x in samples:
        if ok(x):
            start = x[0] if start is None else start
            best = max(best, x[0] - start)
        else:
            start = None
    return best


def _window_mean_passes(samples, window, tol, speed) -> float:
    n_ok = n = 0
    for i, x in enumerate(samples):
        win = [y for y in samples[max(0, i - 200):i + 1] if y[0] >= x[0] - window]
        if x[0] - samples[0][0] < window:
            continue
        me = [sum(y[3][k] for y in win) / len(win) for k in range(3)]
        mv = [sum(y[4][k] for y in win) / len(win) for k in range(3)]
        n += 1
        n_ok += math.sqrt(sum(a * a for a in me)) < tol and math.sqrt(sum(a * a for a in mv)) < speed
    return n_ok / max(n, 1)


def _hold_end_error(profile: str, mission: dict, mock: dict | None = None) -> tuple[float, float]:
    last = {}

    def each(r, lk):
        f = r.flight
        if f.phase.value not in ("track", "hold"):
            return
        est = f.estimator.estimate(r.clock.now())
        if est.state is None:
            return
        end = f.trajectory.at(f._ctx().track_duration())[0]
        last[f.phase.value] = math.dist(f.core.forward(f.q_of(est.state)), end)

    companion = {"trajectory": {"name": "waypoints"}, "mission": mission}
    _cfg, runner = fly(profile, companion, mock, each=each)
    assert runner.summary()["landed"]
    return last["track"], last["hold"]


@pytest.mark.parametrize("profile, mock, within", [("ardupilot", None, 0.015),
                                                   ("px4", {"noise": {"estimate": "off"}}, 0.025)])
def test_waypoints_hold_closes_the_gap(profile, mock, within):
    """Tracking cut while the vehicle still moves leaves a gap to the last point
    (about 1.2 cm on ArduPilot with the shipped law, 12 cm with the paper's
    previous defaults; real ArduCopter ended its waypoints 9.7 cm short); the hold flies
    the end effector onto it. On ArduPilot the stop from 0.3 m/s overshoots by
    about 13 cm and, with the shipped K 3, rings by 1-3.5 cm for seconds (K 1
    did not; found here, open in the tracking issue): within 1.5 cm after 4 s
    (measured 1.26 cm; a mission that ends at rest ends within 0.2 cm). On PX4, whose
    velocity loop gives 0.64-0.85 of its command for seconds (SIH's drag against
    a slow integrator), within 2.5 cm (measured 2.11 cm)."""
    end_track, end_hold = _hold_end_error(profile, {"duration_s": 5.5, "hold_s": 4.0}, mock)
    print(f"\nfigure: {profile} waypoints end of tracking {end_track * 100:.2f} cm, "
          f"after the hold {end_hold * 100:.2f} cm")
    assert end_track > 0.005                    # the gap is there to close
    assert end_hold < within


def test_waypoints_mission_ends_at_its_last_point():
    end_track, end_hold = _hold_end_error("ardupilot", {})
    assert end_hold < 0.01


def _px4_saddle_rms(companion: dict, seed: int) -> float:
    cfg = load_config(MISSION["px4"], companion)
    runner = fly_lockstep(cfg, build_mock({"noise": {"px4_drift_std": 0.25}}, seed, cfg, "test"))
    s = runner.summary()
    assert s["completed"] and s["landed"], s["failsafes"]
    return s["rms_error_m"]


@pytest.mark.parametrize("seed", [1, 2])
def test_px4_velocity_bias_observer_takes_out_the_flown_drift(seed):
    """The PX4 mission's observer (gains.velocity_bias) on the mock's PX4 estimate with SIH's
    flown velocity error as measured in flight (0.25 m/s std, against the truth of the flight
    logs): the saddle's rms by the estimate falls by a third or more (measured 4.4 -> 3.0 cm and
    5.6 -> 3.8 cm; PX4 SIH itself: 12 and 22 cm without, a median of 6.3 cm over five flights
    with it)."""
    on = _px4_saddle_rms({}, seed)
    off = _px4_saddle_rms({"gains": {"velocity_bias": {"enabled": False}}}, seed)
    print(f"\nfigure: mock px4 saddle, drift 0.25 m/s, seed {seed}: rms {100 * off:.1f} cm without the "
          f"observer, {100 * on:.1f} cm with it")
    assert on < 0.75 * off
