"""What each mission phase does in a cycle: one small function per phase (pure).

``BEHAVIOURS[phase](ctx, memory, now, estimate) -> Output``. ``ctx``
(:class:`Ctx`) is what a phase may read this cycle: the configuration, the
autopilot view, the profile, the command tracker's answers, the arm and
trajectory; ``memory`` is the phase's own typed state (a dataclass made
when the phase is entered, :mod:`companion.flight.memory`), the only thing a
behaviour changes. The :class:`Output` is a decision: the setpoint (or None:
send nothing), maybe an :class:`~companion.flight.mission.Event` for the
mission table, the commands wanted (acknowledged, retried, bounded by the
tracker), other messages (stream and parameter requests), notes for the
log, the arm posture and the tracking sample. Behaviours never raise for
bad data (a missing estimate is a zero-velocity hold with its reason).
"""

from __future__ import annotations

import math

from companion.core import frames
from companion.core.control import reference
from companion.flight import preflight, servo
from companion.flight.decisions import Ctx, Forget, Output, TrackSample, Want
from companion.flight.memory import (ArmMemory, ConnectMemory, GotoMemory, IdleMemory, StopMemory, TakeoffMemory,
                                     TrackMemory)
from companion.flight.mission import COMMANDING, Event, FailsafeKind, Phase
from companion.flight.records import AckResult, CommandKind, Hold, Setpoint

__all__ = ["BEHAVIOURS", "COMMANDING", "Ctx", "Forget", "Output", "TrackSample", "Want"]
ARM, MODE, TAKEOFF = CommandKind.ARM, CommandKind.SET_MODE, CommandKind.TAKEOFF


def with_bias(vel_flu, state):
    """The vehicle's velocity command plus the autopilot's observed velocity-estimate bias
    (``gains.velocity_bias``; zero when off): its loop flies its velocity estimate, and this
    makes its position estimate move as the law asked (companion/flight/drift.py)."""
    b = state.vel_bias_enu
    if b == (0.0, 0.0, 0.0):
        return tuple(vel_flu)
    bf = frames.enu_to_flu(b, state.yaw_enu)
    return (vel_flu[0] + bf[0], vel_flu[1] + bf[1], vel_flu[2] + bf[2])


def zero(reason: str, hold: Hold) -> Setpoint:
    return Setpoint.zero(reason, hold)


# --- behaviours -----------------------------------------------------------------

def connect(c: Ctx, m: ConnectMemory, now: float, est) -> Output:
    """Wait for the autopilot's heartbeat, saying what we wait for and why it has not come:
    a line at the start, then one every ``link.wait_report_s``. ``amm fly`` gives up after
    ``failsafe.healthy_timeout_s``; the service waits for its first autopilot (systemd's
    start timeout bounds that) and gives up on one it had and lost after as long."""
    v, fs = c.vehicle, c.cfg.failsafe
    known = v.identity is not None
    if known and not c.hb_lost and v.heartbeat_age(now) <= fs.heartbeat_fresh_s:
        return Output(None, Event.GIVE_UP if c.profile is None else Event.HEARTBEAT)
    on = f" on {c.link_url}" if c.link_url else ""
    what = ("the autopilot to come back" if known else "an autopilot heartbeat") + on
    why = c.link_error or ("nothing from it" if known else f"{v.ignored} messages, none from an autopilot"
                           if v.ignored else "nothing received")
    if (known or not c.service) and c.timed_out(now, fs.healthy_timeout_s):
        who = "the autopilot" if known else "an autopilot"
        return Output(None, Event.GIVE_UP,
                      notes=(f"giving up: no heartbeat from {who}{on} in {c.in_phase(now):.0f} s ({why})",))
    if m.reported_t is None or now - m.reported_t >= c.cfg.link.wait_report_s:
        first, m.reported_t = m.reported_t is None, now
        text = f"waiting for {what}: {why}" if first else \
            f"still waiting for {what} ({c.in_phase(now):.0f} s): {why}"
        return Output(None, notes=(text,))
    return Output(None)


def wait_healthy(c: Ctx, m, now: float, est) -> Output:
    if c.vehicle.link_age(now) > c.cfg.failsafe.reboot_gap_s and \
            not c.timed_out(now, c.cfg.failsafe.healthy_timeout_s):
        return Output(None)     # the autopilot is silent (rebooting?): requests now would be lost
    bad = preflight.unreachable_joints(c)
    if bad:                                  # detected PX4 (profile auto): the arm could not move
        return Output(None, Event.GIVE_UP, notes=(bad,))
    streams_ok, sends = preflight.request_streams(c, now)
    param_done, more, notes = preflight.setpoint_timeout_param(c, now)
    sends += more
    if est.state is not None and streams_ok and param_done:
        return Output(None, Event.HEALTHY, sends=sends, notes=notes)
    if c.timed_out(now, c.cfg.failsafe.healthy_timeout_s):
        notes += (f"vehicle not healthy: {est.reason or 'streams missing'}; "
                  f"{c.vehicle.last_prearm_text()}",)
        return Output(None, Event.GIVE_UP, sends=sends, notes=notes)
    return Output(None, sends=sends, notes=notes)


def set_mode(c: Ctx, m, now: float, est) -> Output:
    """Ask for the control mode after the pre-stream. Already in it counts only
    when armed or pre-streamed: after a landing PX4 reports OFFBOARD disarmed,
    and arming in OFFBOARD needs the stream as much as entering it does."""
    p = c.profile
    prestreamed = c.vehicle.armed() or c.in_phase(now) >= p.prestream_s
    if p.is_control_mode(c.vehicle.mode() or 0) and prestreamed:
        return Output(zero("mode ok", Hold.PRESTREAM) if p.prestream_s else None, Event.MODE_OK)
    sp = zero(f"pre-stream for {p.control_mode_name}", Hold.PRESTREAM) if p.prestream_s else None
    wants = (c.mode_request(p.control_mode),) if c.in_phase(now) >= p.prestream_s \
        and not p.is_control_mode(c.vehicle.mode() or 0) else ()
    if c.timed_out(now, c.cfg.failsafe.phase_timeout_s):
        return Output(None, Event.GIVE_UP, commands=wants)
    return Output(sp, commands=wants)


def arm(c: Ctx, m: ArmMemory, now: float, est) -> Output:
    sp = zero("armed, on the ground", Hold.ON_GROUND) if c.profile.prestream_s else None
    if c.vehicle.armed():
        return Output(sp, Event.ARMED)
    fs = c.cfg.failsafe
    result = c.commands.result(ARM)
    p = c.commands.pending.get(ARM)
    notes, cmds = (), ()
    if result is not None and result is not AckResult.ACCEPTED:
        if m.noted != m.attempts:
            m.noted = m.attempts
            notes = (f"arming refused (result {p.code}, attempt {m.attempts}) "
                     f"{c.vehicle.last_prearm_text()}",)
        if m.attempts >= fs.arm_attempts:
            return Output(None, Event.GIVE_UP, notes=notes)
        if now - p.last_t >= fs.arm_retry_interval_s:
            cmds = (Forget(ARM),)
            m.attempts += 1
    elif (result is AckResult.ACCEPTED and now - p.last_t >= fs.arm_accepted_wait_s) or \
            c.commands.exhausted(ARM, now):
        cmds = (Forget(ARM),)            # accepted but never armed / never answered
        m.attempts += 1
        if m.attempts > fs.arm_attempts:
            return Output(None, Event.GIVE_UP, commands=cmds, notes=notes)
    return Output(sp, commands=cmds + (Want(ARM, (1.0,)),), notes=notes)


def takeoff(c: Ctx, m: TakeoffMemory, now: float, est) -> Output:
    """The take-off command, sent once (resent only unacknowledged: PX4 restarts
    its take-off on each). ArduCopter climbs in GUIDED (no setpoint meanwhile);
    PX4 in AUTO.TAKEOFF to HOME_POSITION (as re-set at arming) + the height, and
    its switch to AUTO.LOITER within ``takeoff_end_tolerance_m`` ends it too;
    OFFBOARD is then taken back after a new pre-stream."""
    ms, p = c.cfg.mission, c.profile
    if c.timed_out(now, c.cfg.failsafe.phase_timeout_s):
        return Output(None, Event.GIVE_UP)
    posture = c.posture()
    prestream = zero(f"pre-stream for {p.control_mode_name}", Hold.PRESTREAM)
    mode = c.vehicle.mode() or 0
    if p.takeoff_modes and mode == p.takeoff_modes[0]:
        m.climbing_seen = True
    alt = est.state.pos_enu[2] if est.state is not None else -math.inf
    reached = alt >= ms.takeoff_alt_m - ms.takeoff_tolerance_m or (
        m.climbing_seen and len(p.takeoff_modes) > 1 and mode == p.takeoff_modes[1]
        and alt >= ms.takeoff_alt_m - ms.takeoff_end_tolerance_m)
    if reached or m.restream_t is not None:
        if p.is_control_mode(mode):
            return Output(None, Event.AIRBORNE, q_arm=posture)
        if m.restream_t is None:
            m.restream_t = now
        wants = (c.mode_request(p.control_mode),) if now - m.restream_t >= p.prestream_s else ()
        return Output(prestream, commands=wants, q_arm=posture)
    # Armed in OFFBOARD (PX4) and the take-off not engaged yet: keep the stream
    # alive, or PX4's offboard-loss failsafe takes the vehicle first.
    keep = zero("hold until the take-off is engaged", Hold.MODE_CHANGE) \
        if p.prestream_s and p.is_control_mode(mode) else None
    if m.params is None:
        home_fresh = c.vehicle.home_t is not None and c.vehicle.home_t >= c.phase_t0
        m.params = p.takeoff_params(ms.takeoff_alt_m, c.vehicle.home_amsl_m if home_fresh else None)
        if m.params is None:
            return Output(keep, q_arm=posture)  # AMSL wanted: wait for HOME_POSITION after arming
    notes = ()
    result = c.commands.result(TAKEOFF)
    if result is not None and result is not AckResult.ACCEPTED and not m.refusal_noted:
        m.refusal_noted = True
        notes = (f"take-off refused (result {c.commands.pending[TAKEOFF].code}) "
                 f"{c.vehicle.last_prearm_text()}",)
    return Output(keep, commands=(Want(TAKEOFF, m.params, False, p.takeoff_modes),), q_arm=posture,
                  notes=notes)


def goto_start(c: Ctx, m: GotoMemory, now: float, est) -> Output:
    """Fly the end effector to the start; arrived when, over the last
    ``goto_settle_s``, the mean error is within ``goto_tolerance_m`` and the
    mean velocity below ``goto_settle_speed_mps`` (means: a GNSS estimate
    jitters by more than the tolerance from sample to sample)."""
    ms = c.cfg.mission
    if est.state is None:
        return Output(zero(f"hold: {est.reason}", Hold.NO_ESTIMATE))
    posture = c.posture()
    h = c.core.forward(c.q_of(est.state, posture))
    h_d = c.trajectory.at(0.0)[0]
    err = tuple(a - b for a, b in zip(h_d, h))
    dist = math.sqrt(sum(x * x for x in err))
    mean_dist, mean_speed = m.add(now, err, tuple(est.state.vel_enu), ms.goto_settle_s)
    full = now - c.phase_t0 >= ms.goto_settle_s
    if full and mean_dist < ms.goto_tolerance_m and mean_speed < ms.goto_settle_speed_mps:
        return Output(zero("at start", Hold.AT_START), Event.AT_START, h_d, h, err, q_arm=posture)
    if c.timed_out(now, c.cfg.failsafe.phase_timeout_s):
        over = f"{ms.goto_settle_s:g} s"
        why = (f"mean distance {mean_dist:.2f} m > {ms.goto_tolerance_m:g} m over {over}"
               if mean_dist >= ms.goto_tolerance_m else
               f"mean speed {mean_speed:.2f} m/s > {ms.goto_settle_speed_mps:g} m/s over {over}")
        return Output(zero(f"go-to-start timed out: {why}", Hold.TIMED_OUT), Event.GIVE_UP, h_d, h, err,
                      q_arm=posture)
    gain = ms.goto_gain * min(1.0, ms.goto_speed_mps / max(ms.goto_gain * dist, 1e-9))
    # no velocity-bias compensation here: with the vehicle alone at gain 1 /s it made PX4 SIH's
    # go-to-start ring (13, 21 s and a 60 s time-out in three flights; 5 and 12 s without)
    vel = tuple(gain * x for x in err)
    return Output(Setpoint.from_enu(vel, 0.0, est.state.yaw_enu, "goto start"), None, h_d, h, err,
                  q_arm=posture)


def track(c: Ctx, m: TrackMemory, now: float, est) -> Output:
    t = now - m.t0
    if t >= c.track_duration():
        return Output(zero("trajectory done", Hold.TRACK_DONE), Event.TRACK_DONE, tracked_to_end=True)
    if est.state is None:
        return Output(zero(f"hold: {est.reason}", Hold.NO_ESTIMATE))
    dt = c.control_dt()
    q = c.q_of(est.state)
    # Lead compensation (gains.t_lead_s) is in the feedforward only: the
    # error is always against h_d(t).
    h_ref, hdot_c = reference(c.trajectory, t, c.cfg.gains.t_lead_s)
    out = c.core.control(q, h_ref, hdot_c, dt)
    v = tuple(float(x) for x in out.v)
    h = tuple(float(x) for x in out.h)
    if not all(math.isfinite(x) for x in v + h):
        return Output(zero("hold: controller output not finite", Hold.NOT_FINITE))
    e = tuple(a - b for a, b in zip(h_ref, h))
    err = math.sqrt(sum(x * x for x in e))
    sample = TrackSample(t, h_ref, h, q, e, err, t >= c.cfg.mission.settle_s)
    q_arm = servo.integrate(c.q_target or c.q_arm, v[4:7], dt, c.cfg.servos.joints)
    acc = None
    if c.core.accel is not None:
        a = c.core.accel(q, c.trajectory.accel(t + c.cfg.gains.t_lead_s))
        if all(math.isfinite(x) for x in a):
            # scaled with the velocity when the limiter cut it, and never beyond accel_ff_max
            k = out.scale * min(1.0, c.cfg.limits.accel_ff_max / max(math.hypot(*a), 1e-12))
            acc = (a[0] * k, a[1] * k, a[2] * k)
    return Output(Setpoint(with_bias(v[0:3], est.state), v[3], "track", accel_flu=acc), None, h_ref, h, e, v,
                  bool(out.saturated), q_arm=q_arm, sample=sample)


def hold(c: Ctx, m, now: float, est) -> Output:
    """Hold the end effector at the trajectory's last point: the control law
    on that point with no feedforward, so the error left at the end of
    tracking keeps closing (a zero-velocity stream would keep it)."""
    if not c.service and c.in_phase(now) >= c.cfg.mission.hold_s:
        return Output(zero("hold done", Hold.HOLDING), Event.HOLD_DONE)
    if est.state is None:
        return Output(zero(f"hold: {est.reason}", Hold.NO_ESTIMATE))
    dt = c.control_dt()
    q = c.q_of(est.state)
    h_end = tuple(c.trajectory.at(c.track_duration())[0])
    out = c.core.control(q, h_end, (0.0, 0.0, 0.0), dt)
    v = tuple(float(x) for x in out.v)
    h = tuple(float(x) for x in out.h)
    if not all(math.isfinite(x) for x in v + h):
        return Output(zero("hold: controller output not finite", Hold.NOT_FINITE))
    e = tuple(a - b for a, b in zip(h_end, h))
    q_arm = servo.integrate(c.q_arm, v[4:7], dt, c.cfg.servos.joints)
    return Output(Setpoint(with_bias(v[0:3], est.state), v[3], "hold at the last point"), None, h_end, h, e, v,
                  bool(out.saturated), q_arm=q_arm)


def land(c: Ctx, m, now: float, est) -> Output:
    if c.landed(now):
        return Output(None, Event.LANDED)
    action = "rtl" if c.cfg.mission.end_action == "rtl" else "land"
    wants = (c.mode_request(c.profile.modes[action]),)
    if c.timed_out(now, c.cfg.failsafe.phase_timeout_s * c.cfg.failsafe.land_timeout_periods):
        return Output(None, Event.GIVE_UP, commands=wants)
    # PX4 leaves OFFBOARD for its loss failsafe if the stream stops before
    # the mode change took effect (slow on a lossy link): keep holding.
    if c.profile.prestream_s and c.profile.is_control_mode(c.vehicle.mode() or 0):
        return Output(zero(f"hold until {action} is engaged", Hold.MODE_CHANGE), commands=wants)
    return Output(None, commands=wants)


def failsafe(c: Ctx, m: StopMemory, now: float, est) -> Output:
    reason = m.reason.text
    stop = zero(f"failsafe: {reason}", Hold.FAILSAFE)
    if c.service:
        # Stop motion, then wait for the pilot to take control back (MODE_LOST).
        if m.zero_left is None:
            m.zero_left = c.cfg.failsafe.zero_velocity_cycles
        if m.zero_left > 0 and m.was_commanding:
            m.zero_left -= 1
            return Output(stop)
        return Output(None)
    if c.landed(now) and not c.hb_lost:
        return Output(None, Event.LANDED)
    if c.timed_out(now, c.cfg.failsafe.phase_timeout_s * c.cfg.failsafe.failsafe_timeout_periods):
        return Output(None, Event.GIVE_UP)
    if m.reason.kind is FailsafeKind.MODE_CHANGED:
        return Output(None)                 # the pilot has it: send nothing
    if m.zero_left is None:
        m.zero_left = c.cfg.failsafe.zero_velocity_cycles if m.was_commanding else 0
    if m.zero_left > 0:
        m.zero_left -= 1
        return Output(stop)
    if c.hb_lost or c.profile is None:
        return Output(None)
    action = c.cfg.failsafe.action
    if action == "hold" and c.in_phase(now) < c.cfg.failsafe.phase_timeout_s \
            and c.profile.is_control_mode(c.vehicle.mode() or 0):
        return Output(zero(f"failsafe hold: {reason}", Hold.FAILSAFE))
    if c.vehicle.armed():
        mode = c.profile.modes["rtl" if action == "rtl" else "land"]
        if (c.vehicle.mode() or 0) != mode:
            return Output(None, commands=(c.mode_request(mode),))
    return Output(None)


def idle(c: Ctx, m: IdleMemory, now: float, est) -> Output:
    """Service: wait for the pilot to switch *to* GUIDED/OFFBOARD (an edge, so a
    restarted service does not grab a vehicle that was left in GUIDED) with
    the vehicle armed and in the air (never fight a take-off).

    An autopilot that needs a setpoint stream before it allows its control
    mode (PX4: OFFBOARD is refused without one) gets a zero-velocity stream
    meanwhile: ignored outside OFFBOARD, a hover in it, so the pilot can hand
    over control; nothing once the heartbeat is lost."""
    mode = c.vehicle.mode()
    in_control = c.profile is not None and mode is not None and c.profile.is_control_mode(mode)
    keep = zero(f"idle: keeping {c.profile.control_mode_name} available", Hold.IDLE) \
        if c.profile is not None and c.profile.prestream_s and not c.hb_lost else None
    if est.state is None:       # a rebooted or restarted autopilot forgot our streams: set up again
        m.no_state_since = now if m.no_state_since is None else m.no_state_since
        if now - m.no_state_since > c.cfg.failsafe.telemetry_timeout_s:
            return Output(keep, Event.RESET,
                          notes=(f"the autopilot's telemetry stopped ({est.reason}): not ready; "
                                 f"redoing the setup",))
    else:
        m.no_state_since = None
    if not in_control:
        m.seen_other_mode = True
        return Output(keep)
    if m.seen_other_mode and c.vehicle.armed() and c.vehicle.in_air() \
            and est.state is not None and not c.hb_lost:
        return Output(keep, Event.MODE_GAINED)
    return Output(keep)


def done(c: Ctx, m: StopMemory, now: float, est) -> Output:
    """Stopping (SIGTERM, the end): one zero-velocity setpoint if we were commanding. An
    autopilot whose control mode lives on our stream (PX4's OFFBOARD) is also asked to
    hold (AUTO.LOITER): once we are gone its stream-loss action would run, and that is the
    operator's own COM_OBL_RC_ACT again (restored at exit), by default Return."""
    if m.was_commanding and not m.zero_sent:
        m.zero_sent = True
        hold = ()
        if c.profile is not None and c.profile.prestream_s and not c.hb_lost \
                and c.profile.is_control_mode(c.vehicle.mode() or 0) and c.vehicle.armed():
            hold = (c.mode_request(c.profile.modes["hold"]),)
        return Output(zero(f"stopping: {m.reason.text}", Hold.STOPPING), commands=hold)
    return Output(None)


BEHAVIOURS = {
    Phase.CONNECT: connect, Phase.WAIT_HEALTHY: wait_healthy, Phase.SET_MODE: set_mode,
    Phase.ARM: arm, Phase.TAKEOFF: takeoff, Phase.GOTO_START: goto_start, Phase.TRACK: track,
    Phase.HOLD: hold, Phase.LAND: land, Phase.FAILSAFE: failsafe, Phase.IDLE: idle,
    Phase.DONE: done,
}
