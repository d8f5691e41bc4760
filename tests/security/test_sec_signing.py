"""MAVLink 2 signing end to end, over real UDP sockets on 127.0.0.1.

The mock runs with a key; a legitimate peer signs with it; an intruder on
another socket sends to the same UDP port unsigned frames, frames signed
with a wrong key (spoofing the legitimate peer's ids, with a far-future
timestamp) and replays of frames the legitimate peer sent earlier. The
vehicle must not arm, change mode or move; each dropped frame is counted.
Then the companion: a signed flight of ``amm fly --sim``, and unsigned
telemetry spoofing the autopilot that must not change what it believes.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import time

import pytest
from pymavlink.dialects.v20 import ardupilotmega as M

from companion.runtime import app
from companion.settings.config import load_config
from companion.mavlink.signing import SigningSession, TimestampStore, unix_to_ticks
from tests.support.sechelpers import (KEY, WRONG_KEY, fly_inprocess, from_the_mock, setpoint_msg,  # noqa: F401
                                       signed_mock, signing_ticks, udp_peer, wait_for, write_key)

pytestmark = pytest.mark.timeout(60)
ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
AP = (1, 1)                             # the mock's sysid / compid
US = (1, 191)                           # the legitimate companion
FORCE = 21196                           # MAV_CMD_COMPONENT_ARM_DISARM param2: skip checks
MODE_IDS = {"ardupilot": {"GUIDED": 4, "LOITER": 5, "LAND": 9},
            "px4": {"OFFBOARD": 6 << 16, "LOITER": (4 << 16) | (3 << 24), "LAND": (4 << 16) | (6 << 24)}}


def intruders(make, port, flavour: str):
    """Who may write to the port without the key: unsigned, and a forger with a wrong key
    and a timestamp a day ahead (it must not poison the replay check of our stream)."""
    if flavour == "unsigned":
        return make(port, *US)
    return make(port, *US, key=WRONG_KEY, timestamp=signing_ticks(time.time() + 86400))


def hostile_commands(peer, profile: str) -> int:
    """Arm (forced), mode changes by SET_MODE and DO_SET_MODE, take-off, land: frames sent."""
    modes = MODE_IDS[profile]
    guided = modes["GUIDED" if profile == "ardupilot" else "OFFBOARD"]
    peer.command(AP, M.MAV_CMD_COMPONENT_ARM_DISARM, 1, FORCE)
    peer.send(M.MAVLink_set_mode_message(AP[0], M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, guided))
    peer.command(AP, M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, guided & 0xFFFF,
                 guided >> 16 if profile == "px4" else 0)
    peer.send(M.MAVLink_set_mode_message(AP[0], M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, modes["LAND"]))
    peer.command(AP, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 3.0)
    return 5


@pytest.mark.parametrize("profile", ["ardupilot", "px4"])
@pytest.mark.parametrize("flavour", ["unsigned", "wrong_key"])
def test_commands_without_the_key_are_rejected(signed_mock, udp_peer, profile, flavour):
    srv = signed_mock(profile)
    legit = udp_peer(srv.port, *US, key=KEY)
    legit.send(M.MAVLink_heartbeat_message(18, 8, 0, 0, 4, 3))
    bad = intruders(udp_peer, srv.port, flavour)
    boot_mode = srv.status().mode
    sent = 0
    for _ in range(30):                                     # 3 simulated seconds
        sent += hostile_commands(bad, profile)
        time.sleep(0.01)
    assert wait_for(lambda: srv.vehicle.rx_rejected_signature >= sent, 2.0)
    st = srv.status()
    assert not st.armed and st.mode == boot_mode and st.landed
    assert not [m for m in bad.recv() if m.get_type() == "COMMAND_ACK"]
    # The same commands signed with the key are obeyed: the check above can fail.
    hostile_commands(legit, profile)
    assert wait_for(lambda: srv.status().armed, 2.0)


def _hover(srv, legit) -> None:
    """Signed: GUIDED, arm, take off to 3 m; wait until there (bounded)."""
    legit.send(M.MAVLink_set_mode_message(AP[0], M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4))
    assert wait_for(lambda: srv.status().armed, 5.0, 0.05,
                    each=lambda: legit.command(AP, M.MAV_CMD_COMPONENT_ARM_DISARM, 1))
    legit.command(AP, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 3.0)
    assert wait_for(lambda: -srv.status().pos_ned[2] > 2.85 and
                    math.hypot(*srv.status().vel_ned[:2]) < 0.05, 10.0, 0.05)


def test_setpoints_and_commands_unsigned_forged_or_replayed_do_not_move_it(signed_mock, udp_peer):
    srv = signed_mock("ardupilot")
    legit = udp_peer(srv.port, *US, key=KEY)
    legit.send(M.MAVLink_heartbeat_message(18, 8, 0, 0, 4, 3))
    # Captured off the air before take-off: a fast setpoint (ignored on the
    # ground) and a forced disarm (a no-op while disarmed). Lethal in flight.
    captured = [legit.send(setpoint_msg(AP, (2.0, 0.0, 0.0))),
                legit.command(AP, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, FORCE)]
    time.sleep(0.1)
    _hover(srv, legit)
    unsigned = udp_peer(srv.port, *US)
    forger = intruders(udp_peer, srv.port, "wrong_key")
    replayer = udp_peer(srv.port, 77, 77)
    before, rejected0 = srv.status(), srv.vehicle.rx_rejected_signature
    n = 0
    t_end = time.monotonic() + 0.3                          # 3 simulated seconds at 50 Hz
    while time.monotonic() < t_end:
        for peer in (unsigned, forger):
            peer.send(setpoint_msg(AP, (2.0, 2.0, -1.0)))
            peer.send(M.MAVLink_set_mode_message(AP[0], M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 9))
            peer.command(AP, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, FORCE)
            n += 3
        for buf in captured:
            replayer.send_raw(buf)
            n += 1
        time.sleep(0.02)
    assert wait_for(lambda: srv.vehicle.rx_rejected_signature - rejected0 >= n, 2.0)
    after = srv.status()
    assert after.armed and after.mode == "GUIDED" and not after.landed
    moved = math.dist(before.pos_ned, after.pos_ned)
    assert moved < 0.2, (before, after)
    assert srv.vehicle.rx_rejected_signature - rejected0 == n          # each one counted
    # The legitimate peer's fresh frames still pass (the forger's future
    # timestamp did not poison our stream): the same setpoint, signed now, moves it.
    wait_for(lambda: False, 0.3, 0.02, each=lambda: legit.send(setpoint_msg(AP, (2.0, 0.0, 0.0))))
    assert srv.status().pos_ned[0] - after.pos_ned[0] > 0.5


def test_signing_session_timestamps_persist_across_restarts(tmp_path):
    write_key(tmp_path / "key")
    cfg = load_config("missions/short.toml", {"signing": {"enabled": True, "key_file": str(tmp_path / "key")}})
    first = app.open_signing(cfg)
    mav = M.MAVLink(None, 1, 191)
    first.attach(mav)
    for _ in range(50):
        mav.heartbeat_encode(18, 8, 0, 0, 4).pack(mav)     # each signed frame: +1 tick
    first.close()
    sent_last = mav.signing.timestamp
    assert TimestampStore(tmp_path / "key.timestamp").load() == sent_last
    assert oct(os.stat(tmp_path / "key.timestamp").st_mode & 0o777) == "0o600"
    again = SigningSession.open(cfg.signing, time.time() - 3600)    # a clock an hour behind
    assert again.initial_timestamp > sent_last


def _signed_frames(path, key):
    """(srcComponent, signed) of each frame of a .tlog (8-byte time before each frame)."""
    mav = M.MAVLink(None)
    mav.robust_parsing = True
    mav.signing.secret_key = key         # lets the parser verify; every frame of the tlog is kept
    mav.signing.allow_unsigned_callback = lambda *_: True
    data = path.read_bytes()
    out, i = [], 0
    while i + 8 < len(data):
        i += 8
        msgs = []
        j = i + 1
        while j <= len(data) and not msgs:
            msgs = [m for m in (mav.parse_buffer(data[j - 1:j]) or []) if m.get_type() != "BAD_DATA"]
            j += 1
        if not msgs:
            break
        out += [(m.get_srcComponent(), m.get_signed()) for m in msgs]
        i = j - 1
    return out


@pytest.mark.timeout(90)
def test_signed_flight_with_amm_fly_sim(tmp_path):
    key = write_key(tmp_path / "key")
    env = dict(os.environ, PYTHONPATH=ROOT)
    t0 = unix_to_ticks(time.time())
    p = subprocess.run([sys.executable, "-m", "companion", "fly", "--sim", "--mission", "short",
                        "--speedup", "10", "--signing-key", str(key), "--out", str(tmp_path / "out"),
                        "--json"], cwd=ROOT, env=env, capture_output=True, text=True, timeout=80)
    assert p.returncode == 0, p.stderr[-2000:]
    s = json.loads(p.stdout)
    assert s["completed"] and s["landed"] and s["rms_error_m"] < 0.05
    assert s["rejected"]["unsigned"] == 0 and s["conflicts"] == []
    frames = _signed_frames(tmp_path / "out" / "flight.tlog", KEY)
    ours = [signed for comp, signed in frames if comp == 191]
    theirs = [signed for comp, signed in frames if comp == 1]
    # every frame we sent is signed but one: the unsigned probe (does the autopilot answer it?)
    assert len(ours) > 100 and ours.count(False) == 1, "every frame we sent is signed"
    assert s["unsigned_answered"] is False              # the mock's signed port ignored it
    assert len(theirs) > 100 and all(theirs), "and every frame we accepted was signed"
    assert TimestampStore(tmp_path / "key.timestamp").load() > t0


def test_companion_ignores_unsigned_telemetry_claiming_to_be_the_autopilot(signed_mock, udp_peer, tmp_path):
    """Spoofed unsigned HEARTBEAT (LOITER: 'the pilot took over') and LOCAL_POSITION_NED
    (20 m away) from the autopilot's ids, aimed at our own UDP port mid-track from the
    autopilot's own address (from anywhere else the connected socket drops them unread)."""
    write_key(tmp_path / "key")
    cfg = load_config("missions/short.toml", {"signing": {"enabled": True, "key_file": str(tmp_path / "key")}})
    srv = signed_mock("ardupilot", speedup=10.0)
    spoofed = {"n": 0, "peer": None}

    def spoof(r):
        if r.phase.value != "track":
            return
        if spoofed["peer"] is None:
            spoofed["peer"] = udp_peer(r.link.conn.port.getsockname()[1], *AP, via=from_the_mock(srv))
        peer = spoofed["peer"]
        peer.send(M.MAVLink_heartbeat_message(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_ARDUPILOTMEGA,
                                              M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | M.MAV_MODE_FLAG_SAFETY_ARMED,
                                              5, M.MAV_STATE_ACTIVE, 3))
        peer.send(M.MAVLink_local_position_ned_message(2**31, 20.0, 20.0, -10.0, 5.0, 5.0, 0.0))
        spoofed["n"] += 2

    runner, link = fly_inprocess(cfg, srv.port, spoof, signing=app.open_signing(cfg))
    s = runner.summary()
    assert spoofed["n"] > 100
    assert s["completed"] and s["landed"] and not s["failsafes"], s
    assert s["max_error_m"] < 0.1
    assert link.stats.unsigned_rejected >= spoofed["n"]
    assert app.conflicts(runner) == []           # rejected frames are never seen as a conflict
