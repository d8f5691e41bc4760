"""The runner against sitl_mock's own lockstep harness (no sockets): deterministic.

These flights pin the flown figures of docs/results.md (``python -m pytest -q -s
tests/integration/test_lockstep_mock.py`` prints them). A lockstep flight is a
pure function of the configuration, so the tolerance is a few percent: wide
enough for a change of platform's floating point, far inside the effects the
figures stand for (K lowered from 1 to 0.6 raises the error by ~60 %, the lead
divides it by ~2.7).
"""

import dataclasses

import pytest

from companion.cli.lockstep import fly_lockstep
from companion.settings.config import load_config

REL = 0.03          # deterministic lockstep: a few percent

#: the missions of docs/results.md (shipped names)
MISSIONS = {"saddle": "missions/saddle.toml", "short": "missions/short.toml",
            "circle_021": "sweeps/missions/circle_021.toml", "lemniscate": "sweeps/missions/lemniscate.toml",
            "circle_1mps": "sweeps/missions/circle_1mps.toml", "waypoints": "sweeps/missions/waypoints.toml"}

#: (mission, variant) -> docs/results.md's figures with the shipped defaults, metres (and B/s while tracking)
PINNED = {
    ("saddle", ""): {"rms_error_m": 0.001816, "max_error_m": 0.003822, "physical_rms_error_m": 0.001855,
                     "true_rms_error_m": 0.005021, "true_max_error_m": 0.010491},
    ("short", ""): {"rms_error_m": 0.002132, "max_error_m": 0.003711},
    ("circle_021", ""): {"rms_error_m": 0.001842, "max_error_m": 0.003907},
    ("lemniscate", ""): {"rms_error_m": 0.002062, "max_error_m": 0.004899},
    ("circle_1mps", ""): {"rms_error_m": 0.016051, "max_error_m": 0.030827, "physical_rms_error_m": 0.01597},
    ("waypoints", ""): {"rms_error_m": 0.008015, "final_error_m": 0.002784},
    ("saddle", "no_accel_ff"): {"rms_error_m": 0.004497},
    ("circle_1mps", "no_accel_ff"): {"rms_error_m": 0.139748},
    ("saddle", "57600"): {"bytes_per_s_tracking": 3563.6},
}

#: the variants: changes on top of the shipped defaults
VARIANTS = {"": {}, "no_accel_ff": {"gains": {"accel_ff": False}},
            # the paper's law with the previous defaults (the identifier's comparison flight)
            "paper": {"gains": {"K": [1.0] * 3, "accel_ff": False, "W_corr": [1.0] * 4 + [10.0] * 3,
                                "nullspace": {"enabled": False}}},
            # what a 57600-baud link leaves the arm (servos.min_rate_hz, by amm fly's budget fit)
            "57600": {"servos": {"max_rate_hz": 5.0}}}


def _cfg(name, variant="", frame=None):
    cfg = load_config(MISSIONS[name], VARIANTS[variant] or None)
    if frame is not None:
        cfg = dataclasses.replace(cfg, profile=dataclasses.replace(cfg.profile, setpoint_frame=frame))
    return cfg


_flown: dict = {}


def flown(name, variant="", frame=None) -> dict:
    """One lockstep flight per (mission, variant, frame) per test session (~2 s each)."""
    key = (name, variant, frame)
    if key not in _flown:
        _flown[key] = fly_lockstep(_cfg(name, variant, frame)).summary()
    return _flown[key]


@pytest.mark.parametrize("name, variant", sorted(PINNED))
def test_flown_figures_pinned(name, variant):
    s = flown(name, variant)
    assert s["completed"] and s["landed"] and s["failsafes"] == []
    for key, claim in PINNED[(name, variant)].items():
        print(f"\nfigure: lockstep {name} {variant or 'shipped'} {key} = {s[key]:.6g} (results {claim:g}, +-{REL:.0%})")
        assert s[key] == pytest.approx(claim, rel=REL), (key, s[key], claim)


def test_the_tracking_goals_hold_with_one_set_of_shipped_defaults():
    """The tracking issue's goals on the mock (ArduCopter dynamics), every mission
    with the same defaults: saddle <= 0.35 cm rms, the slow circle and the
    lemniscate <= 0.6 cm, the 1 m/s circle <= 2 cm, the waypoints ending within
    1 cm of the last point; no saturation while scored."""
    goals = {"saddle": 0.0035, "circle_021": 0.006, "lemniscate": 0.006, "circle_1mps": 0.02}
    for name, bound in goals.items():
        s = flown(name)
        print(f"\ngoal: {name} rms {s['rms_error_m'] * 100:.3f} cm <= {bound * 100:g} cm, "
              f"saturated {s['saturated_fraction']:.3f}")
        assert s["rms_error_m"] <= bound and s["saturated_fraction"] == 0.0, (name, s["rms_error_m"])
    w = flown("waypoints")
    assert w["final_error_m"] <= 0.01 and w["saturated_fraction"] == 0.0


def test_acceleration_feedforward_ratio_pinned():
    """docs/results.md: the acceleration feedforward alone divides the saddle's error by
    about 2.5 (the rest is the EKF velocity error the mock now carries, as ArduCopter
    SITL's) and the 1 m/s circle's by about 9 (the rest of the defaults kept)."""
    for name, claim in (("saddle", 0.404), ("circle_1mps", 0.1149)):
        ratio = flown(name)["rms_error_m"] / flown(name, "no_accel_ff")["rms_error_m"]
        print(f"\nfigure: {name} accel_ff on / off rms ratio = {ratio:.4f} (results.md {claim:g})")
        assert ratio == pytest.approx(claim, rel=REL)


def test_tracking_stream_fraction_of_57600_baud():
    """docs/results.md: 3583 B/s while tracking with the arm at a 57600-baud link's rate,
    62 % of 57600 baud, 31 % of 115200 (flown, counted)."""
    rate = flown("saddle", "57600")["bytes_per_s_tracking"]
    assert rate is not None, flown("saddle", "57600")["phases"]          # it did track
    assert rate / 5760.0 == pytest.approx(0.622, rel=0.05)
    assert rate / 11520.0 == pytest.approx(0.311, rel=0.05)


@pytest.mark.parametrize("name", ["short", "saddle"])
def test_body_ned_frame_flies_the_same(name):
    """BODY_NED setpoints (rotated by the heading) fly the LOCAL_NED figures: the
    two differ only by the rounding of the rotation, which now and then moves a
    joint's integer PWM by 1 us a cycle earlier or later (measured 1.5e-3 to 5.4e-3
    relative on the rms); a sign or axis error in either conversion wrecks the
    tracking, by far more than these tolerances."""
    a, b = flown(name), flown(name, frame="BODY_NED")
    assert a["completed"] and a["landed"] and a["failsafes"] == []
    assert b["completed"] and b["landed"] and b["failsafes"] == []
    # rms over the scored samples to 1 %; max and final are single samples, which a
    # PWM microsecond a cycle apart moves more (measured 3.9 %): 10 %
    for key, rel in (("rms_error_m", 1e-2), ("max_error_m", 0.1), ("final_error_m", 0.1)):
        print(f"\nfigure: {name} {key} LOCAL_NED {a[key]:.8f} BODY_NED {b[key]:.8f}")
        assert b[key] == pytest.approx(a[key], rel=rel), key
