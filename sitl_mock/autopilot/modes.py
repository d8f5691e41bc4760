"""Mode changes and arming, as each autopilot decides them.

A mode asked over MAVLink may be refused (unknown, needs a position
estimate the autopilot does not have yet, PX4's OFFBOARD without a recent
setpoint stream); arming is refused before the pre-arm checks pass or in a
mode one may not arm in, unless forced. Entering a mode ends what it
replaces (a take-off, an RTL), and ArduPilot's GUIDED starts by holding
where it is. The refusal codes and texts are the profile's.
"""

from __future__ import annotations

from pymavlink.dialects.v20 import ardupilotmega as mavlink

import sitl_mock.autopilot.profiles as P
from sitl_mock.autopilot.state import RTL_PHASES, TAKEOFF_PHASES, Context

__all__ = ["Modes"]

M = mavlink


class Modes:
    def __init__(self, ctx: Context) -> None:
        self.ctx = ctx

    def enter(self, name: str, t: float) -> None:
        """Switch to ``name`` (already allowed): end what it replaces, start what it starts."""
        ctx = self.ctx
        st, prof = ctx.state, ctx.profile
        prev = st.mode
        st.mode = name
        if name != prev:
            st.loiter_pos = None
        beh = prof.behaviour_of(name)
        if beh in (P.LAND, P.RTL) and prof.behaviour_of(prev) not in (P.LAND, P.RTL):
            st.mode_before_land = prev
        tr = ctx.vehicle.truth()
        if st.phase in TAKEOFF_PHASES and beh != P.TAKEOFF and name != prev:
            st.phase = "flying" if not tr.landed else ""
        if st.phase in RTL_PHASES:
            st.phase = "flying" if not tr.landed else ""
        if beh == P.GUIDED and name != prev and prof.is_ardupilot:
            st.guided = None                # GUIDED entry: hold where it is
        if beh == P.TAKEOFF and st.armed and tr.landed and st.phase not in TAKEOFF_PHASES:
            self.start_takeoff(ctx.cfg.autopilot.takeoff_alt_m, t)
        if not tr.landed and st.phase == "":
            st.phase = "flying"

    def request(self, name: str, t: float) -> int:
        """A mode change asked over MAVLink; returns the MAV_RESULT."""
        ctx = self.ctx
        prof, st = ctx.profile, ctx.state
        if name not in prof.modes:
            return prof.refuse
        if name == st.mode:
            return M.MAV_RESULT_ACCEPTED
        if name in prof.needs_position and not st.origin:
            ctx.outbox.text(M.MAV_SEVERITY_WARNING, f"Mode change to {name} failed: requires position"
                            if prof.is_ardupilot else "Switching to mode is currently not possible")
            return prof.refuse
        if name == "OFFBOARD" and not self.offboard_stream_ok(t):
            ctx.outbox.text(M.MAV_SEVERITY_CRITICAL, "Switching to Offboard is currently not available")
            return prof.refuse
        self.enter(name, t)
        return M.MAV_RESULT_ACCEPTED

    def offboard_stream_ok(self, t: float) -> bool:
        """PX4 (commander's offboard check): the newest setpoint is younger than COM_OF_LOSS_T.

        Nothing else: no warm-up and no rate. One setpoint and a mode request a millisecond
        later (MAVSDK's offboard example) enter OFFBOARD; a request with no setpoint ever
        sent, or with the stream older than the loss timeout, is refused."""
        times = self.ctx.state.sp_times
        return bool(times) and t - times[-1] <= self.ctx.cfg.autopilot.offboard_loss_s

    def arm_refusal(self) -> str | None:
        """Why an (unforced) arming would be refused now, in the profile's words; None
        when it would arm. SYS_STATUS's pre-arm bit reports the same (telemetry)."""
        prof, st = self.ctx.profile, self.ctx.state
        if not st.prearm_ok:
            if prof.is_ardupilot:
                return "PreArm: AHRS: waiting for home" if not st.origin else "PreArm: Need Position Estimate"
            return "Preflight Fail: ekf2 missing data"
        if st.mode not in prof.armable:
            return "Arm: Mode not armable" if prof.is_ardupilot else "Arming denied: not possible in this mode"
        return None

    def arm(self, t: float, force: bool) -> int:
        """Arm (checks skipped when forced); returns the MAV_RESULT."""
        ctx = self.ctx
        prof, st, say = ctx.profile, ctx.state, ctx.outbox.text
        if st.armed:
            return M.MAV_RESULT_ACCEPTED
        if not force:
            why = self.arm_refusal()
            if why is not None:
                say(M.MAV_SEVERITY_CRITICAL, why)
                return prof.refuse
        st.armed = True
        st.armed_s = t
        st.landed_s = None
        st.phase = ""
        tr = ctx.vehicle.truth()
        if not prof.is_ardupilot:
            st.home_ned = tr.pos_ned         # PX4 re-sets home at arming
        ctx.vehicle.inner.reset(tr.pos_ned, tr.yaw)
        if not prof.is_ardupilot:
            say(M.MAV_SEVERITY_INFO, "Armed by external command")
        return M.MAV_RESULT_ACCEPTED

    def disarm(self, t: float, text: str = "", landed: bool = False) -> None:
        """Disarm; ``landed``: by the landing detector, after which PX4 reports the
        mode from before the landing or failsafe again (OFFBOARD, say), disarmed."""
        st = self.ctx.state
        st.armed = False
        st.phase = ""
        st.guided = None
        if landed and not self.ctx.profile.is_ardupilot and st.mode_before_land is not None \
                and self.ctx.profile.behaviour_of(st.mode) in (P.LAND, P.RTL):
            st.mode = st.mode_before_land
        st.mode_before_land = None
        if text:
            self.ctx.outbox.text(M.MAV_SEVERITY_INFO, text)

    def start_takeoff(self, alt_rel: float, t: float) -> None:
        """Spool up, then climb to ``alt_rel`` m above home."""
        st = self.ctx.state
        st.phase = "takeoff_spool"
        st.phase_s = t
        st.takeoff_alt = alt_rel
        st.guided = None
