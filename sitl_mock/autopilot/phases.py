"""What the autopilot asks of its inner loop, tick by tick: boot stages, flight phases, timeouts.

Every 10 ms of simulated time :meth:`Phases.tick` turns the mode, the
phase of a take-off / RTL / landing and the external target into the
:class:`~sitl_mock.dynamics.Demand` the inner loop follows, applies the
setpoint-stream timeouts (ArduPilot ``GUID_TIMEOUT``: stop, keep the
position; PX4 ``COM_OF_LOSS_T``: ``COM_OBL_RC_ACT``'s failsafe, see
:meth:`Phases.offboard_lost`) and the
landing detection with auto-disarm.
"""

from __future__ import annotations

import math

from pymavlink.dialects.v20 import ardupilotmega as mavlink

import sitl_mock.autopilot.profiles as P
from sitl_mock.autopilot.modes import Modes
from sitl_mock.autopilot.setpoints import GuidedTarget
from sitl_mock.autopilot.state import RTL_PHASES, TAKEOFF_PHASES, Context
from sitl_mock.dynamics import Demand, VehicleTruth

__all__ = ["Phases", "AUTO_DISARM_S"]

M = mavlink
AUTO_DISARM_S = 10.0            # ArduPilot DISARM_DELAY / PX4 COM_DISARM_PRFLT
FACE_TRAVEL_MIN_SPEED = 0.1     # m/s of commanded velocity before the nose follows it
LAND_ALT_LOW_M = 10.0           # ArduPilot LAND_ALT_LOW: below it, descend at LAND_SPEED
TAKEOFF_TIMEOUT_S = 60.0


class Phases:
    def __init__(self, ctx: Context, modes: Modes) -> None:
        self.ctx = ctx
        self.modes = modes

    def boot_stages(self, t: float) -> None:
        """The estimator's origin (home set), then the pre-arm checks passing."""
        ctx = self.ctx
        st, ap = ctx.state, ctx.cfg.autopilot
        up = t - st.boot_s
        if not st.origin and up >= ap.origin_delay_s:
            st.origin = True
            st.home_ned = ctx.vehicle.truth().pos_ned
            ctx.outbox.text(M.MAV_SEVERITY_INFO, "EKF3 IMU0 origin set" if ctx.profile.is_ardupilot
                            else "home set")
        if not st.prearm_ok and up >= ap.prearm_delay_s and st.origin:
            st.prearm_ok = True
            if ctx.profile.is_ardupilot:
                ctx.outbox.text(M.MAV_SEVERITY_INFO, "EKF3 IMU0 is using GPS")

    def tick(self, t: float, tr: VehicleTruth) -> Demand:
        """Timeouts, this tick's demand, landing and auto-disarm."""
        ctx = self.ctx
        st, ap, prof = ctx.state, ctx.cfg.autopilot, ctx.profile
        beh = prof.behaviour_of(st.mode)
        if beh == P.GUIDED and st.guided is not None:
            age = t - st.last_sp_s
            if prof.is_ardupilot:
                if st.guided.kind in ("vel", "accel", "posvel") and age > ap.guid_timeout_s:
                    st.guided = GuidedTarget(kind="stop")   # zero the velocity, keep the position
            elif age > ap.offboard_loss_s:
                beh = self.offboard_lost(t)
        demand = self.demand(beh, tr, t)
        if st.armed:
            if tr.landed and st.phase not in TAKEOFF_PHASES:
                if st.landed_s is None:
                    st.landed_s = t
                wait = ap.disarm_delay_s if beh in (P.LAND, P.RTL) else AUTO_DISARM_S
                if t - st.landed_s >= wait:
                    landing = beh in (P.LAND, P.RTL)
                    self.modes.disarm(t, "Disarming motors" if prof.is_ardupilot
                                      else "Disarmed by landing" if landing
                                      else "Disarmed by auto preflight disarming", landed=landing)
            else:
                st.landed_s = None
        return demand

    def offboard_lost(self, t: float) -> str:
        """PX4 after COM_OF_LOSS_T: COM_OBL_RC_ACT's action, without RC. Position,
        Altitude and Stabilized need the sticks, so they fall back to NAV_RCL_ACT
        (Return); 3 Return, 4 Land, 5 Hold; 6 Terminate and 7 Disarm stop the motors."""
        ctx = self.ctx
        prof, action = ctx.profile, ctx.cfg.autopilot.offboard_loss_action
        ctx.outbox.text(M.MAV_SEVERITY_CRITICAL, "Failsafe activated")
        if action >= 6:
            self.modes.disarm(t, "Disarmed by failsafe")
            return prof.behaviour_of(ctx.state.mode)
        mode = {4: prof.land_mode, 5: prof.hold_mode}.get(action, prof.rtl_mode)
        self.modes.enter(mode, t)
        return prof.behaviour_of(mode)

    def demand(self, beh: str, tr: VehicleTruth, t: float) -> Demand:
        ctx = self.ctx
        st, ap = ctx.state, ctx.cfg.autopilot
        if not st.armed:
            return Demand(kind="off")
        if st.phase == "takeoff_spool":
            if t - st.phase_s >= ap.takeoff_spool_s:
                st.phase = "takeoff"
                ctx.vehicle.inner.reset(tr.pos_ned, tr.yaw)
                st.takeoff_pos = (tr.pos_ned[0], tr.pos_ned[1], -st.takeoff_alt + st.home_ned[2])
            return Demand(kind="ground")
        if st.phase == "takeoff":
            px4 = not ctx.profile.is_ardupilot
            rad = ap.takeoff_alt_rad_m if px4 else 0.05
            if -tr.pos_ned[2] >= st.takeoff_alt - st.home_ned[2] - rad or \
                    t - st.phase_s > TAKEOFF_TIMEOUT_S:
                st.phase = "flying"
                if ctx.profile.takeoff_mode == st.mode:
                    self.modes.enter(ctx.profile.hold_mode, t)
                    if px4:     # navigator's takeoff.cpp: loiter at the take-off's own setpoint
                        st.loiter_pos = st.takeoff_pos
            return Demand(kind="pos", pos_ned=st.takeoff_pos, climb_max=ap.takeoff_speed, yaw_rate_ned=0.0)
        if tr.landed and beh not in (P.LAND, P.RTL) and st.phase != "flying":
            return Demand(kind="ground")
        if beh == P.GUIDED:
            return self.guided_demand(tr)
        if beh == P.LAND:
            return self._descend(tr)
        if beh == P.RTL:
            return self.rtl_demand(tr, t)
        if st.loiter_pos is not None and beh == P.HOLD:
            return Demand(kind="pos", pos_ned=st.loiter_pos)    # PX4's loiter after its take-off
        return Demand(kind="vel")        # HOLD / MANUAL with centred sticks: hold position

    def _descend(self, tr: VehicleTruth) -> Demand:
        dyn = self.ctx.cfg.dynamics
        rate = dyn.land_speed if -tr.pos_ned[2] < LAND_ALT_LOW_M else dyn.speed_dn_max
        return Demand(kind="vel", vel_ned=(0.0, 0.0, rate), descent_max=rate)

    def guided_demand(self, tr: VehicleTruth) -> Demand:
        """The external target as a demand (ArduPilot groups, PX4 per axis)."""
        g = self.ctx.state.guided
        if g is None or g.kind == "stop":
            return Demand(kind="vel")
        yaw = g.yaw_ned
        if g.face_travel:
            vn, ve = g.vel_ned[0], g.vel_ned[1]
            if g.kind == "pos" and g.pos_ned is not None:
                vn, ve = g.pos_ned[0] - tr.pos_ned[0], g.pos_ned[1] - tr.pos_ned[1]
                if math.hypot(vn, ve) < 2.0:
                    vn = ve = 0.0
            yaw = math.atan2(ve, vn) if math.hypot(vn, ve) > FACE_TRAVEL_MIN_SPEED else None
        kind = {"posvel": "pos", "pos": "pos", "vel": "vel", "accel": "accel"}[g.kind]
        pos = g.pos_ned
        if not self.ctx.profile.is_ardupilot and any(g.pos_axes) and not all(g.pos_axes):
            # PX4 per axis: position on some axes, velocity on the others.
            pt = self.ctx.vehicle.inner.pt
            pos = tuple(g.pos_ned[i] if g.pos_axes[i] else pt[i] for i in range(3))
            kind = "pos"
        return Demand(kind=kind, pos_ned=pos, vel_ned=g.vel_ned, accel_ned=g.accel_ned,
                      yaw_ned=yaw, yaw_rate_ned=g.yaw_rate_ned, stamp=self.ctx.state.last_sp_s)

    def rtl_demand(self, tr: VehicleTruth, t: float) -> Demand:
        """Climb to RTL_ALT (or stay higher), fly home, land."""
        st = self.ctx.state
        hn, he, hd = st.home_ned
        if st.phase not in RTL_PHASES:
            st.phase = "rtl_climb"
            st.rtl_alt = max(self.ctx.cfg.autopilot.rtl_alt_m, -tr.pos_ned[2])
        if st.phase == "rtl_climb":
            if -tr.pos_ned[2] >= st.rtl_alt - 0.2:
                st.phase = "rtl_return"
            return Demand(kind="pos", pos_ned=(tr.pos_ned[0], tr.pos_ned[1], hd - st.rtl_alt))
        if st.phase == "rtl_return":
            if math.hypot(tr.pos_ned[0] - hn, tr.pos_ned[1] - he) < 0.5 and \
                    math.hypot(tr.vel_ned[0], tr.vel_ned[1]) < 0.2:
                st.phase = "land"
            return Demand(kind="pos", pos_ned=(hn, he, hd - st.rtl_alt))
        return self._descend(tr)
