"""The loop's side of the view (slots, the row tee, the status hook) and the replay's parsing."""

from __future__ import annotations

import math
from types import SimpleNamespace

from hypothesis import given, strategies as st

from companion.core import kinematics
from companion.runtime.flightlog import CycleCsv, TlogWriter
from companion.settings.config import load_config
from companion.flight.intents import CycleLog
from companion.view.feed import Slot, StatusBoard, StatusView, ViewSink, frame_dict
from companion.view import replay
from companion.view.replay import _track_end, _track_start


def test_slot_keeps_only_the_newest():
    s = Slot()
    assert s.get() == (0, None)
    for k in range(1000):
        s.put(k)
    assert s.get() == (1000, 999)


def test_sink_writes_the_same_row_to_the_csv_and_the_view(tmp_path):
    frames = Slot()
    csv = CycleCsv(tmp_path / "c.csv")
    sink = ViewSink(csv, frames)
    row = (1.25, "track", (1.0, 2.0, 3.0), (1.1, 2.1, 2.9), (-0.1, -0.1, 0.1), tuple(range(7)),
           (0.1, -0.5, 1.2), True, 0.02, "track")
    sink.write(CycleLog(*row))
    sink.close()
    assert frames.get()[1] == row
    text = (tmp_path / "c.csv").read_text().splitlines()
    assert len(text) == 2 and text[1].startswith("1.25,track,1,2,3,1.1,2.1,2.9")


@given(st.tuples(*[st.floats(-5, 5)] * 4), st.tuples(st.floats(-1.5, 1.5), st.floats(-1.5, 0.5),
                                                     st.floats(0, 2.5)))
def test_frame_draws_the_arm_with_the_companions_own_kinematics(pose, q_arm):
    arm = kinematics.ArmGeometry(0.15, 0.35, 0.30)
    h = kinematics.forward((*pose, *q_arm), arm)
    row = (0.0, "track", h, h, (0.0,) * 3, (0.0,) * 7, q_arm, False, 0.02, "track")
    f = frame_dict(row, pose, arm)
    assert math.dist(f["pts"][3], h) < 1e-4          # the drawn end effector is the logged h
    assert math.dist(f["pts"][0], pose[:3]) < 1e-4
    assert f["h"] == [round(x, 5) for x in h]


def test_the_replay_draws_each_cycle_from_what_that_cycle_had_received(tmp_path, monkeypatch):
    """A run directory's replay puts the vehicle where the flown cycle had it: the logged h is
    the drawn arm's end to the CSV's rounding. Each drain here takes 0.7 ms of the clock, as
    a real socket's read does (under load a late cycle reads its backlog just before it runs):
    the tlog's times cannot then tell which cycle a message reached, its order can."""
    from companion.cli.lockstep import fly_lockstep
    from companion.mavlink.lockstep_link import LockstepLink
    drain = LockstepLink.drain

    def slow_drain(link):
        link.clock.advance(0.0007)
        return drain(link)

    monkeypatch.setattr(LockstepLink, "drain", slow_drain)
    cfg = load_config("missions/short.toml")
    logs, tlog = CycleCsv(tmp_path / "cycles.csv"), TlogWriter(tmp_path / "flight.tlog")
    try:
        runner = fly_lockstep(cfg, logs=logs, tlog=tlog, until_s=200.0)
    finally:
        logs.close()
        tlog.close()
    assert runner.summary()["landed"]
    # the law's cycles (the first of tracking logs goto_start's h, of the target posture)
    frames = [f for f in replay.load(tmp_path, cfg)["frames"] if f["reason"] == "track"]
    drawn = [math.dist(f["pts"][3], f["h"]) for f in frames if "pts" in f and None not in f["h"]]
    assert len(drawn) == len(frames) > 500
    assert max(drawn) < 1e-4


def test_nan_is_null_on_the_wire():
    nan3 = (math.nan,) * 3
    f = frame_dict((0.0, "connect", nan3, nan3, nan3, (math.nan,) * 7, (0, 0, 0), False, math.nan, ""),
                   None, kinematics.ArmGeometry(0.15, 0.35, 0.3))
    assert f["h"] == [None] * 3 and f["period_ms"] is None and "pose" not in f


def fake_runner(t, msgs):
    est = SimpleNamespace(state=SimpleNamespace(pos_enu=(1.0, 2.0, 3.0), yaw_enu=0.5))
    flight = SimpleNamespace(timing=SimpleNamespace(last_cycle_t=t, last_period_s=0.02),
                             estimator=SimpleNamespace(estimate=lambda _t: est),
                             vehicle=SimpleNamespace(mode=lambda: 4, armed=lambda: True,
                                                     position_rate_hz=lambda now: 40.0,
                                                     attitude_rate_hz=lambda now: 40.0))
    return SimpleNamespace(flight=flight, t_start=0.0, stop_reason="",
                           phase=SimpleNamespace(value="track"), profile=SimpleNamespace(name="ardupilot"),
                           link=SimpleNamespace(stats=SimpleNamespace(msgs_received=msgs, bad_frames=1, drops=0)),
                           tally=SimpleNamespace(failsafes=[]))


def test_status_rates_loss_p99_and_mode_name():
    slot, calls = Slot(), []
    board = StatusBoard(slot, then=lambda r, s: calls.append(1))
    view = StatusView(100.0, board.periods)
    sched = SimpleNamespace(overruns=2, cycles=0)
    out = None
    for k in range(200):                    # 4 s at 50 Hz, 80 messages/s of 100 expected
        board(fake_runner(k * 0.02, int(k * 0.02 * 80)), sched)
        out = view.dict(slot.get()[1])
    assert len(calls) == 200
    assert out["mode"] == "GUIDED" and out["armed"] and out["phase"] == "track"
    assert abs(out["msg_rate_hz"] - 80) < 2 and abs(out["loss"] - 0.2) < 0.02
    assert abs(out["period_p99_ms"] - 20.0) < 1e-6 and out["overruns"] == 2


def test_track_start_is_the_at_start_zero_one_duration_before_the_end():
    z = SimpleNamespace(vx=0.0, vy=0.0, vz=0.0, yaw_rate=0.0)
    n = SimpleNamespace(vx=0.1, vy=0.0, vz=0.0, yaw_rate=0.0)
    # goto (n), at start (z, k=4), tracking 1.0 s at 0.1 s with a stale zero inside, hold (n: it flies)
    kinds = [z, n, n, n, z] + [n, n, n, z, n, n, n, n, n] + [n] * 8
    sps = [(round(0.1 * k, 3), m) for k, m in enumerate(kinds)]
    assert _track_start(sps, 1.4, 1.0, 0.1) == 4          # the end: the land command less the hold
    assert _track_start(sps, 1.45, 1.0, 0.1) == 4         # the zero "at start" wins over the nearest
    assert _track_start(sps, math.inf, 1.0, 0.1) is None  # never landed
    # the tracking ended "trajectory done" (a zero, k=14) and the land command came late
    kinds = [z, n, n, n, z] + [n] * 9 + [z] + [n] * 8
    sps = [(round(0.1 * k, 3), m) for k, m in enumerate(kinds)]
    assert _track_end(sps, 2.4 + 0.25, 1.0, 0.1) == 1.4    # the hold's end 0.25 s late: the zero found
    assert _track_start(sps, _track_end(sps, 2.65, 1.0, 0.1), 1.0, 0.1) == 4
    assert _track_end(sps, math.inf, 1.0, 0.1) == math.inf
    # late by 0.3 s (3 cycles) with no zero within 1.5 cycles: the at-start zero within DRIFT_S
    assert _track_start(sps, 1.7, 1.0, 0.1) == 4


def test_view_section_declared_with_safe_defaults():
    v = load_config("missions/short").view
    assert (v.enabled, v.host, v.allow_remote) == (False, "127.0.0.1", False)
    assert v.frame_hz >= 20
