"""The follow watch of a bus that reports positions (companion/flight/servo.py FollowWatch), pure."""

from __future__ import annotations

import math

from companion.flight.intents import JointFeedback
from companion.flight.servo import FollowWatch
from companion.settings.config import load_config

SERVOS = load_config("default.toml", {"servos": {"joints": [{"channel": 9 + i, "id": i + 1} for i in range(3)]}}).servos
DT = 0.02


def run(watch, target, measured, t0=0.0, cycles=100, errors=(0, 0, 0)):
    """Feed ``measured(k)`` for ``cycles``; the first failsafe text and its time, or ('', None)."""
    for k in range(cycles):
        now = t0 + k * DT
        watch.feedback(JointFeedback(now, measured(k), errors))
        why = watch.check(now, target)
        if why:
            return why, now
    return "", None


def test_a_joint_on_its_way_is_not_stalled_a_frozen_one_is():
    target = (0.0, -0.5, 1.2)
    watch = FollowWatch(SERVOS, 0.0)
    # q3 comes from 0 at 0.5 rad/s (profile-limited): far off, but getting closer
    why, _ = run(watch, target, lambda k: (0.0, -0.5, min(1.2, 0.5 * k * DT)), cycles=200)
    assert why == ""
    watch = FollowWatch(SERVOS, 0.0)
    why, t = run(watch, target, lambda k: (0.0, -0.5, 0.3))          # stuck 0.9 rad short
    assert "joint q3 (id 3) stalled: commanded 1.200 rad, at 0.300 rad" in why
    assert SERVOS.follow_timeout_s < t <= SERVOS.follow_timeout_s + 2 * DT


def test_no_answer_and_an_error_bit():
    target = (0.0, -0.5, 1.2)
    watch = FollowWatch(SERVOS, 0.0)
    why, t = run(watch, target, lambda k: (0.0, math.nan if k > 10 else -0.5, 1.2))
    assert why.startswith("servo bus: no answer from joint q2 (id 2) for") and t > 10 * DT + SERVOS.follow_timeout_s
    watch = FollowWatch(SERVOS, 0.0)
    why, t = run(watch, target, lambda k: target, errors=(0, 0, 0x21))
    assert why == "servo bus: joint q3 (id 3) reports a hardware error (status 0x21)" and t == 0.0
    assert watch.check(1.0, target) == ""               # once; restart() arms it again
    watch.restart(2.0)
    assert "hardware error" in watch.check(2.0, target)


def test_a_lost_answer_now_and_then_is_tolerated():
    target = (0.0, -0.5, 1.2)
    why, _ = run(FollowWatch(SERVOS, 0.0), target, lambda k: (math.nan,) * 3 if k % 10 == 0 else target,
                 cycles=300)
    assert why == ""
