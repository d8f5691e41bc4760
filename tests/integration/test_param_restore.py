"""Issue 9 item 6: the autopilot parameters a flight changes are restored, and a crash is told apart.

Lockstep flights against the mock, whose ``autopilot.param_file`` keeps
parameters across a restart of its process as PX4 and ArduPilot do. The
state file next to the logs remembers the operator's value until it is
restored, so the start after a crash does not take our value for theirs.
"""

from __future__ import annotations

import json
import math

import pytest

from companion.cli.lockstep import fly_lockstep
from companion.flight.intents import ParamWrite
from companion.flight.records import ParamValue
from companion.runtime import paramkeep
from companion.runtime.clock import ManualClock
from companion.runtime.paramkeep import ParamKeeper
from companion.settings.config import load_config
from pymavlink.dialects.v20 import ardupilotmega as M
from sitl_mock import MockConfig, with_changes

pytestmark = pytest.mark.timeout(120)


def _mock(profile="ardupilot", **ap):
    return with_changes(MockConfig(), "autopilot", profile=profile, origin_delay_s=1.0, prearm_delay_s=2.0,
                        **ap)


def _param(runner, name):
    return runner.link.lk.autopilot.params.get(name)


def test_normal_exit_restores_and_reports(tmp_path):
    state = tmp_path / "autopilot_params.json"
    runner = fly_lockstep(load_config("missions/short.toml"), _mock(), keeper=ParamKeeper(state))
    s = runner.summary()
    assert s["completed"] and s["landed"]
    assert s["autopilot_params"]["GUID_TIMEOUT"] == {"found": 3.0, "original": 3.0, "original_from": "autopilot",
                                                    "set": 0.5, "restored": True}
    assert _param(runner, "GUID_TIMEOUT") == pytest.approx(3.0)
    assert not state.exists()                        # nothing left to restore
    notes = [t for _, t in runner.tally.notes]
    assert any("GUID_TIMEOUT restored to 3" in t for t in notes), notes


def test_px4_restores_both_and_flies_with_land(tmp_path):
    cfg = load_config("missions/saddle_px4.toml", {"mission": {"duration_s": 15.0}})
    seen = []
    runner = fly_lockstep(cfg, _mock("px4", offboard_loss_action=5), keeper=ParamKeeper(tmp_path / "s.json"),
                          each=lambda r, lk: seen.append(lk.autopilot.cfg.autopilot.offboard_loss_action))
    s = runner.summary()
    kept = s["autopilot_params"]
    assert kept["COM_OF_LOSS_T"]["original"] == pytest.approx(1.0) and kept["COM_OF_LOSS_T"]["restored"]
    assert kept["COM_OBL_RC_ACT"] == {"found": 5.0, "original": 5.0, "original_from": "autopilot",
                                      "set": 4.0, "restored": True}
    assert 4 in seen                                 # flew with Land after a loss
    assert _param(runner, "COM_OBL_RC_ACT") == 5.0 and _param(runner, "COM_OF_LOSS_T") == pytest.approx(1.0)


def test_after_a_crash_the_state_file_gives_the_operators_value(tmp_path):
    """Run 1 dies before restoring (the autopilot keeps 0.5); run 2 finds 0.5 and knows it is ours."""
    state, pfile = tmp_path / "autopilot_params.json", str(tmp_path / "ap_params.json")
    cfg = load_config("missions/short.toml")
    fly_lockstep(cfg, _mock(param_file=pfile), keeper=ParamKeeper(state), until_s=15.0, restore=False)
    assert json.loads((tmp_path / "ap_params.json").read_text())["GUID_TIMEOUT"] == pytest.approx(0.5)
    assert json.loads(state.read_text())["GUID_TIMEOUT"] == {"original": 3.0, "ours": 0.5}
    runner = fly_lockstep(cfg, _mock(param_file=pfile), keeper=ParamKeeper(state))
    s = runner.summary()
    assert s["timeout_param"]["found"] == pytest.approx(0.5)              # what the autopilot said
    assert s["autopilot_params"]["GUID_TIMEOUT"]["original"] == 3.0
    assert s["autopilot_params"]["GUID_TIMEOUT"]["original_from"] == "state file"
    assert _param(runner, "GUID_TIMEOUT") == pytest.approx(3.0) and not state.exists()
    assert json.loads((tmp_path / "ap_params.json").read_text())["GUID_TIMEOUT"] == pytest.approx(3.0)


def test_without_a_state_file_a_crash_leaves_our_value_as_theirs(tmp_path):
    """What the state file is for: without it, run 2 takes our 0.5 for the operator's."""
    pfile = str(tmp_path / "ap_params.json")
    cfg = load_config("missions/short.toml")
    fly_lockstep(cfg, _mock(param_file=pfile), keeper=ParamKeeper(None), until_s=15.0, restore=False)
    runner = fly_lockstep(cfg, _mock(param_file=pfile), keeper=ParamKeeper(None))
    assert runner.summary()["autopilot_params"]["GUID_TIMEOUT"]["original"] == pytest.approx(0.5)
    assert _param(runner, "GUID_TIMEOUT") == pytest.approx(0.5)


def test_a_value_changed_by_the_operator_since_is_theirs(tmp_path):
    state = tmp_path / "s.json"
    state.write_text(json.dumps({"GUID_TIMEOUT": {"original": 2.0, "ours": 0.5}}))
    k = ParamKeeper(state)
    k.before_write(ParamWrite("GUID_TIMEOUT", 0.5), 1.5)             # 1.5 is not ours: the operator's
    assert k.kept["GUID_TIMEOUT"]["original"] == 1.5 and k.kept["GUID_TIMEOUT"]["original_from"] == "autopilot"
    assert json.loads(state.read_text())["GUID_TIMEOUT"]["original"] == 1.5


def test_restore_never_hangs_on_a_silent_autopilot(tmp_path):
    clock, sent, notes = ManualClock(), [], []
    k = ParamKeeper(tmp_path / "s.json", notes.append)
    k.before_write(ParamWrite("GUID_TIMEOUT", 0.5), 3.0)
    paramkeep.restore(k, sent.append, lambda: [], clock, clock.advance, timeout_s=2.0)
    assert clock.now() == pytest.approx(2.0, abs=0.05)
    assert 6 <= len(sent) <= 10 and all(i == ParamWrite("GUID_TIMEOUT", 3.0) for i in sent)   # every 0.25 s
    assert "could not restore GUID_TIMEOUT" in notes[-1] and (tmp_path / "s.json").exists()
    # an autopilot that echoes the old value refuses the write: also reported, also bounded
    k2 = ParamKeeper(None, notes.append)
    k2.before_write(ParamWrite("X", 0.5, True), 4.0)
    paramkeep.restore(k2, lambda i: None, lambda: [ParamValue(clock.now(), "X", 0.5)], clock, clock.advance, 1.0)
    assert "still says 0.5" in notes[-1] and not k2.kept["X"]["restored"]
    assert math.isfinite(clock.now())


class _Died(Exception):
    """The companion process dies (SIGKILL): nothing more is sent, nothing restored."""


@pytest.mark.parametrize("action,mode", [(4, "AUTO.LAND"), (5, "AUTO.LOITER")])
def test_px4_dead_companion_runs_the_action_we_set(action, mode):
    """Item 5: the companion dies mid-track; PX4 runs COM_OBL_RC_ACT as we set it, not the
    mock's default (0: Return, without RC), and says "Failsafe activated" first."""
    cfg = load_config("missions/saddle_px4.toml", {"mission": {"duration_s": 15.0},
                                                   "failsafe": {"px4_offboard_loss_action": action}})
    box = {}

    def each(runner, lk):
        box["lk"] = lk
        if runner.phase.value == "track":
            box.setdefault("t", runner.clock.now())
            if runner.clock.now() > box["t"] + 3.0:
                raise _Died()
    with pytest.raises(_Died):
        fly_lockstep(cfg, _mock("px4"), until_s=120.0, each=each)
    lk = box["lk"]
    ap = lk.autopilot
    assert ap.cfg.autopilot.offboard_loss_action == action and ap.mode == "OFFBOARD"
    parser = M.MAVLink(None)
    parser.robust_parsing = True
    z0, texts = ap.truth().pos_ned[2], []
    for _ in range(150):                             # 3 s with nobody sending
        for m in parser.parse_buffer(lk.step(0.02)) or ():
            if m.get_type() == "STATUSTEXT":
                texts.append(m.text)
    assert ap.mode == mode and "Failsafe activated" in texts
    if mode == "AUTO.LAND":
        assert ap.truth().pos_ned[2] > z0 + 0.5     # descending


@pytest.mark.parametrize("stop", ["SIGINT", "SIGTERM"])
def test_a_stop_request_mid_track_restores_too(tmp_path, stop):
    """What the signal handlers do (``request_stop``): failsafe, land or hold, then the restore."""
    box = {}

    def each(r, _lk):
        if r.phase.value == "track":
            box.setdefault("t", r.clock.now())
            if r.clock.now() > box["t"] + 1.0:
                r.request_stop(stop)
    runner = fly_lockstep(load_config("missions/short.toml"), _mock(), keeper=ParamKeeper(tmp_path / "s.json"),
                          each=each)
    s = runner.summary()
    assert s["failsafes"] and s["failsafes"][0]["reason"] == stop
    assert s["autopilot_params"]["GUID_TIMEOUT"]["restored"] and _param(runner, "GUID_TIMEOUT") == 3.0


def test_px4_sigterm_mid_track_leaves_the_vehicle_holding_not_returning(tmp_path):
    """SIGTERM on PX4: the restore puts the operator's COM_OBL_RC_ACT back (0: Return without
    RC), so the stream's end must not be what stops the vehicle: the companion asks for
    AUTO.LOITER before it goes, and the vehicle holds where it was, 5 s after."""
    cfg = load_config("missions/saddle_px4.toml", {"mission": {"duration_s": 30.0}})
    box = {}

    def each(r, lk):
        box["lk"] = lk
        if r.phase.value == "track":
            box.setdefault("t", r.clock.now())
            if r.clock.now() > box["t"] + 3.0:
                r.request_stop("SIGTERM")
                box.setdefault("pos", lk.autopilot.truth().pos_ned)
    runner = fly_lockstep(cfg, _mock("px4"), keeper=ParamKeeper(tmp_path / "s.json"), each=each)
    s = runner.summary()
    assert s["failsafes"][0]["reason"] == "SIGTERM"
    assert all(p["restored"] for p in s["autopilot_params"].values()), s["autopilot_params"]
    lk = box["lk"]
    ap = lk.autopilot
    assert ap.cfg.autopilot.offboard_loss_action == 0           # the operator's (PX4's default) again
    for _ in range(250):                                        # 5 s with nobody sending
        lk.step(0.02)
    assert ap.mode == "AUTO.LOITER" and ap.state.armed
    moved = math.dist(ap.truth().pos_ned, box["pos"])
    assert moved < 0.5 and math.hypot(*ap.truth().vel_ned[:2]) < 0.1, (moved, ap.truth().vel_ned)
