"""The mock's declared parameters: every tunable once, with unit, default and bounds.

Sections mirror ``config/mock.toml``. The ones a ground station may change at
run time are also exposed as MAVLink parameters
(:data:`sitl_mock.autopilot.parameters.MAV_PARAMS`).
"""

from __future__ import annotations

from dataclasses import dataclass
from sitl_mock.config.declare import Invalid, param

__all__ = ["DynamicsParams", "Px4LoopParams", "WindParams", "NoiseParams", "ServoParams", "ArmParams", "AutopilotParams",
           "FaultParams", "MockConfig"]


@dataclass(frozen=True)
class DynamicsParams:
    """Rigid body, actuators and the autopilot's inner (velocity/attitude) loops."""
    physics_rate_hz: float = param(400.0, unit="Hz", min=50.0, max=2000.0,
                                   doc="fixed integration step rate (RK4)")
    mass_kg: float = param(2.5, unit="kg", gt=0.0, doc="vehicle mass incl. arm")
    gravity: float = param(9.80665, unit="m/s^2", gt=0.0)
    thrust_to_weight: float = param(2.0, unit="1", min=1.05, max=10.0,
                                    doc="maximum thrust / weight")
    motor_tau_s: float = param(0.147, unit="s", gt=0.0, max=1.0, doc="thrust first-order lag (motors + vertical accel loop)")
    att_omega_rad_s: float = param(19.8, unit="rad/s", gt=0.0, max=100.0,
                                   doc="attitude loop natural frequency (second order)")
    att_zeta: float = param(1.0, unit="1", min=0.3, max=3.0, doc="attitude loop damping")
    tilt_max_deg: float = param(30.0, unit="deg", gt=0.0, max=80.0, doc="ANGLE_MAX")
    yaw_omega_rad_s: float = param(5.58, unit="rad/s", gt=0.0, max=100.0,
                                   doc="yaw-rate loop natural frequency (second order)")
    yaw_zeta: float = param(0.43, unit="1", min=0.1, max=3.0, doc="yaw-rate loop damping")
    yaw_accel_max: float = param(10.1, unit="rad/s^2", gt=0.0, doc="ATC_ACCEL_Y_MAX")
    yaw_rate_max: float = param(3.14, unit="rad/s", gt=0.0, doc="yaw-rate command limit")
    drag_lin: float = param(0.25, unit="N/(m/s)", min=0.0, doc="linear drag coefficient")
    drag_quad: float = param(0.10, unit="N/(m/s)^2", min=0.0, doc="quadratic drag coefficient")
    # Inner loop (ArduCopter-like position controller + setpoint shaper).
    accel_xy_max: float = param(2.5, unit="m/s^2", gt=0.0, doc="WPNAV_ACCEL")
    jerk_xy_max: float = param(4.7, unit="m/s^3", gt=0.0, doc="PSC_JERK_XY")
    accel_z_max: float = param(1.07, unit="m/s^2", gt=0.0, doc="WPNAV_ACCEL_Z (guided vertical acceleration)")
    jerk_z_max: float = param(5.7, unit="m/s^3", gt=0.0, doc="PSC_JERK_Z")
    speed_xy_max: float = param(10.0, unit="m/s", gt=0.0, doc="horizontal speed limit")
    speed_up_max: float = param(2.5, unit="m/s", gt=0.0, doc="WPNAV_SPEED_UP")
    speed_dn_max: float = param(1.5, unit="m/s", gt=0.0, doc="WPNAV_SPEED_DN")
    kp_pos_xy: float = param(0.56, unit="1/s", min=0.0, doc="PSC_POSXY_P")
    kp_vel_xy: float = param(1.75, unit="1/s", min=0.0, doc="PSC_VELXY_P")
    ki_vel_xy: float = param(1.0, unit="1/s^2", min=0.0,
                             doc="PSC_VELXY_I (ArduCopter's default; the circle's steady radial error on SITL)")
    kp_pos_z: float = param(1.12, unit="1/s", min=0.0, doc="PSC_POSZ_P")
    kp_vel_z: float = param(1.35, unit="1/s", min=0.0, doc="PSC_VELZ_P")
    ki_vel_z: float = param(0.05, unit="1/s^2", min=0.0, doc="integrator of the vertical loop")
    land_speed: float = param(0.5, unit="m/s", gt=0.0, doc="LAND_SPEED")

    def __post_init__(self) -> None:
        if self.att_zeta < 1.0 and self.tilt_max_deg > 60.0:
            raise Invalid("att_zeta", "an underdamped attitude loop needs tilt_max_deg <= 60")


@dataclass(frozen=True)
class Px4LoopParams:
    """The px4 profile's vehicle: PX4's position/velocity controller on SIH's quadrotor.

    The loop gains default to PX4's parameters (names in the docs), drag and
    thrust lag to SIH's; the attitude and yaw-rate responses and the delay are
    fitted to the recorded velocity steps (``python -m sitl_mock.calibration_px4``).
    Mass, gravity and thrust-to-weight come from ``dynamics``.
    """
    kp_pos_xy: float = param(0.95, unit="1/s", min=0.0, doc="MPC_XY_P")
    kp_pos_z: float = param(1.0, unit="1/s", min=0.0, doc="MPC_Z_P")
    kp_vel_xy: float = param(1.8, unit="1/s", min=0.0, doc="MPC_XY_VEL_P_ACC")
    ki_vel_xy: float = param(0.4, unit="1/s^2", min=0.0, doc="MPC_XY_VEL_I_ACC")
    kd_vel_xy: float = param(0.2, unit="1", min=0.0, doc="MPC_XY_VEL_D_ACC")
    kp_vel_z: float = param(4.0, unit="1/s", min=0.0, doc="MPC_Z_VEL_P_ACC")
    ki_vel_z: float = param(2.0, unit="1/s^2", min=0.0, doc="MPC_Z_VEL_I_ACC")
    kd_vel_z: float = param(0.0, unit="1", min=0.0, doc="MPC_Z_VEL_D_ACC")
    veld_lp_hz: float = param(5.0, unit="Hz", gt=0.0, doc="MPC_VELD_LP: low-pass of the velocity derivative")
    tilt_max_deg: float = param(45.0, unit="deg", gt=0.0, max=80.0, doc="MPC_TILTMAX_AIR")
    speed_xy_max: float = param(12.0, unit="m/s", gt=0.0, doc="MPC_XY_VEL_MAX")
    speed_up_max: float = param(3.0, unit="m/s", gt=0.0, doc="MPC_Z_VEL_MAX_UP")
    speed_dn_max: float = param(1.5, unit="m/s", gt=0.0, doc="MPC_Z_VEL_MAX_DN")
    yaw_p: float = param(2.8, unit="1/s", min=0.0, doc="MC_YAW_P (heading setpoints)")
    yaw_rate_max: float = param(3.49, unit="rad/s", gt=0.0, doc="MC_YAWRATE_MAX (200 deg/s)")
    delay_s: float = param(0.0, unit="s", min=0.0, max=0.5,
                           doc="setpoint delay beyond the mock's 10 ms logic tick (fitted to the steps: none)")
    drag_per_s: float = param(1.0, unit="1/s", min=0.0,
                              doc="SIH linear drag per unit mass (SIH_KDV / SIH_MASS = 1.0 / 1.0)")
    att_omega_rad_s: float = param(10.0, unit="rad/s", gt=0.0, max=100.0,
                                   doc="attitude response natural frequency (MC_*_P 4 with the rate loop; fitted)")
    att_zeta: float = param(1.0, unit="1", min=0.3, max=3.0, doc="attitude response damping (fitted)")
    motor_tau_s: float = param(0.05, unit="s", gt=0.0, max=1.0, doc="thrust lag (SIH_T_TAU)")
    yaw_omega_rad_s: float = param(5.5, unit="rad/s", gt=0.0, max=100.0,
                                   doc="yaw-rate response natural frequency (fitted)")
    yaw_zeta: float = param(1.1, unit="1", min=0.1, max=3.0, doc="yaw-rate response damping (fitted)")

    def __post_init__(self) -> None:
        if self.att_zeta < 1.0 and self.tilt_max_deg > 60.0:
            raise Invalid("att_zeta", "an underdamped attitude loop needs tilt_max_deg <= 60")


@dataclass(frozen=True)
class WindParams:
    steady_ned: tuple[float, ...] = param((0.0, 0.0, 0.0), unit="m/s", length=3,
                                          doc="steady wind velocity, NED")
    gust_std: float = param(0.0, unit="m/s", min=0.0, doc="gust standard deviation per axis")
    gust_tau_s: float = param(2.0, unit="s", gt=0.0, doc="gust correlation time (Gauss-Markov)")
    seed: int = param(1, min=0)


@dataclass(frozen=True)
class NoiseParams:
    pos_std: float = param(0.0, unit="m", min=0.0)
    vel_std: float = param(0.0, unit="m/s", min=0.0)
    att_std: float = param(0.0, unit="rad", min=0.0)
    seed: int = param(2, min=0)
    estimate: str = param("auto", choices=("auto", "off", "px4", "ardupilot"),
                          doc="the estimate's error model: auto = the profile's own (PX4 SIH's for px4, "
                              "ArduCopter SITL's EKF velocity error for ardupilot)")
    ap_vel_err_std_ned: tuple[float, ...] = param((0.006, 0.006, 0.003), unit="m/s", length=3, min=0.0,
                                                  doc="ArduPilot estimate: velocity error its loop regulates "
                                                      "(fitted: the lockstep saddle's rms to ArduCopter SITL's; "
                                                      "its position rate - velocity on SITL 0.0105 / 0.0042 / "
                                                      "0.0046 std)")
    ap_vel_err_tau_s: tuple[float, ...] = param((10.0, 10.0, 1.5), unit="s", length=3, gt=0.0,
                                                doc="ArduPilot estimate: that error's correlation time per axis "
                                                    "(SITL: 1/e of the autocorrelation 14 / 6 / 1.4 s)")
    px4_vel_std_ned: tuple[float, ...] = param((0.01, 0.046, 0.034), unit="m/s", length=3, min=0.0,
                                               doc="PX4 estimate: fast velocity error per axis (with the flown "
                                                   "drift's residual: SIH at rest 0.028 / 0.055 / 0.034 std)")
    px4_vel_tau_s: tuple[float, ...] = param((0.9, 0.35, 0.2), unit="s", length=3, gt=0.0,
                                             doc="PX4 estimate: velocity error correlation time per axis "
                                                 "(SIH hover: 1/e of the autocorrelation 0.88 / 0.34 / 0.22 s)")
    px4_pos_std: float = param(0.08, unit="m", min=0.0,
                               doc="PX4 estimate: position error per axis (Gauss-Markov; SIH 0.06-0.10)")
    px4_drift_std: float = param(0.08, unit="m/s", min=0.0,
                                 doc="PX4 estimate: velocity error its loops fly on; the estimate shows "
                                     "only the loop's residual of it (SIH estimate - truth 0.08-0.11 std; "
                                     "vertical 0.3x)")
    px4_drift_tau_s: float = param(8.0, unit="s", gt=0.0,
                                   doc="PX4 estimate: that error's correlation time (SIH: offsets lasting "
                                       "seconds; with 0.08 m/s its residual is SIH's 0.028 m/s north at rest)")
    px4_pos_tau_s: float = param(30.0, unit="s", gt=0.0,
                                 doc="PX4 estimate: position error correlation time (SIH: many seconds)")
    px4_z_offset_std: float = param(0.3, unit="m", min=0.0, max=5.0,
                                    doc="PX4 estimate: its local frame's height offset from the truth, one "
                                        "seeded draw per boot (SIH reads -0.6 to +0.56 m on the ground before "
                                        "arming); home and every reported height carry it")


@dataclass(frozen=True)
class ServoParams:
    slew_pwm_s: float = param(2000.0, unit="us/s", gt=0.0, doc="servo slew-rate limit")
    tau_s: float = param(0.02, unit="s", gt=0.0, doc="servo first-order lag")
    update_hz: float = param(50.0, unit="Hz", gt=0.0, doc="output update rate")


@dataclass(frozen=True)
class ArmParams:
    """The 3-DOF arm as the mock sees it: servo outputs -> joint angles -> reaction on the body.

    Joint 1 turns about the body's vertical axis, joints 2 and 3 about the
    horizontal one; link masses sit at link midpoints.
    """
    enabled: bool = param(True, doc="apply the arm's reaction acceleration to the body")
    outputs: tuple[int, ...] = param((9, 10, 11), length=3, min=1, max=16, doc="servo outputs of joints 1-3")
    pwm_zero: tuple[float, ...] = param((1500.0, 1500.0, 1500.0), unit="us", length=3, min=500.0, max=2500.0,
                                        doc="PWM at joint angle 0")
    rad_per_us: tuple[float, ...] = param((0.0031416, 0.0031416, 0.0031416), unit="rad/us", length=3,
                                          doc="joint angle per microsecond (sign = direction)")
    l1_m: float = param(0.10, unit="m", min=0.0, doc="shoulder below the centre of gravity")
    l2_m: float = param(0.25, unit="m", min=0.0, doc="upper-arm length")
    l3_m: float = param(0.20, unit="m", min=0.0, doc="forearm length")
    m2_kg: float = param(0.15, unit="kg", min=0.0, doc="upper-arm mass")
    m3_kg: float = param(0.10, unit="kg", min=0.0, doc="forearm + gripper mass")
    reaction_max: float = param(30.0, unit="m/s^2", gt=0.0, doc="clamp of the reaction acceleration (guards against jumps)")


@dataclass(frozen=True)
class AutopilotParams:
    profile: str = param("ardupilot", choices=("ardupilot", "px4"))
    sysid: int = param(1, min=1, max=255)
    compid: int = param(1, min=1, max=255)
    home: tuple[float, ...] = param((-35.363261, 149.165230, 584.0), length=3,
                                    doc="home latitude deg, longitude deg, altitude m AMSL")
    origin_delay_s: float = param(20.0, unit="s", min=0.0,
                                  doc="boot to estimator origin (LOCAL_POSITION_NED starts)")
    prearm_delay_s: float = param(27.0, unit="s", min=0.0, doc="boot to pre-arm checks passing")
    guid_timeout_s: float = param(3.0, unit="s", min=0.1, max=5.0, doc="GUID_TIMEOUT (ArduPilot)")
    offboard_loss_s: float = param(1.0, unit="s", min=0.0, max=60.0, doc="COM_OF_LOSS_T (PX4)")
    offboard_loss_action: int = param(0, min=0, max=7,
                                      doc="COM_OBL_RC_ACT (PX4, no RC): 0-3 Return, 4 Land, 5 Hold, 6-7 motors off")
    param_file: str = param("", doc="keep PARAM_SET values in this JSON file across restarts ('' off)")
    channel0_unsigned: bool = param(False, doc="ArduPilot: with signing on, the first endpoint (MAVLink "
                                              "channel 0: USB, SITL tcp 5760) still accepts every unsigned message")
    disarm_delay_s: float = param(1.0, unit="s", min=0.0, doc="landed to auto-disarm")
    takeoff_spool_s: float = param(1.5, unit="s", min=0.0, doc="motor spool-up before a take-off climbs")
    takeoff_speed: float = param(1.0, unit="m/s", gt=0.0, doc="take-off climb rate")
    takeoff_alt_rad_m: float = param(0.8, unit="m", min=0.0, max=5.0,
                                     doc="PX4 NAV_MC_ALT_RAD: its take-off is done (AUTO.LOITER) this far "
                                         "below the altitude; the loiter climbs the rest (ArduPilot: 0.05 m)")
    takeoff_alt_m: float = param(2.5, unit="m", gt=0.0,
                                 doc="PX4 MIS_TAKEOFF_ALT: a take-off without an altitude climbs this far above home")
    rtl_alt_m: float = param(15.0, unit="m", min=0.0, doc="RTL_ALT")
    reboot_gap_s: float = param(2.0, unit="s", min=0.0, doc="heartbeat gap of a reboot")


@dataclass(frozen=True)
class FaultParams:
    """Link and vehicle faults (all off by default). Times are simulated seconds."""
    seed: int = param(3, min=0)
    loss: float = param(0.0, min=0.0, max=1.0, doc="packet loss probability, each direction")
    delay_s: float = param(0.0, unit="s", min=0.0, doc="fixed one-way delay")
    jitter_s: float = param(0.0, unit="s", min=0.0, doc="uniform extra delay 0..jitter")
    duplicate: float = param(0.0, min=0.0, max=1.0, doc="duplication probability")
    corrupt: float = param(0.0, min=0.0, max=1.0, doc="probability of one bit flipped")
    cut_at_s: float = param(-1.0, unit="s", doc="link cut at (negative: never)")
    restore_at_s: float = param(-1.0, unit="s", doc="link restored at (negative: never)")
    reboot_at_s: float = param(-1.0, unit="s", doc="autopilot reboot at (negative: never)")
    pilot_mode_at_s: float = param(-1.0, unit="s", doc="pilot changes mode at (negative: never)")
    pilot_mode: str = param("LOITER", doc="mode the pilot selects")
    estimate_fail_at_s: float = param(-1.0, unit="s", doc="position estimate fails at")
    estimate_fail: str = param("stale", choices=("stale", "nan"))


@dataclass(frozen=True)
class MockConfig:
    dynamics: DynamicsParams = param(DynamicsParams())
    px4: Px4LoopParams = param(Px4LoopParams())
    wind: WindParams = param(WindParams())
    noise: NoiseParams = param(NoiseParams())
    servo: ServoParams = param(ServoParams())
    arm: ArmParams = param(ArmParams())
    autopilot: AutopilotParams = param(AutopilotParams())
    faults: FaultParams = param(FaultParams())
