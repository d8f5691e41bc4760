"""The controller's configuration: typed, immutable, validated.

A file is TOML with the tables below; every key is declared once here with
its unit, default and bounds (``companion.settings.params``). A file may name a
``base`` file (relative to itself, or a shipped name) whose values it
overrides table by table: missions build on ``default.toml`` this way. The
base is validated on its own first, so an error names the file it is in.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path


from companion.settings.sections import (SigningConfig, ConflictConfig, FailsafeConfig, GeofenceConfig, LinkConfig,
                                     LogConfig, MissionConfig, ProfileConfig, RateConfig, ServoConfig, ViewConfig)
from companion.core.kinematics import ArmGeometry
from companion.settings.params import ConfigError, Invalid, build, param
from companion.settings import trajdata
from companion.settings.tomlfile import read_toml, resolve

#: The shapes made from their parameters alone; csv and python bring their own (companion.settings.trajdata).
BUILTIN_TRAJECTORIES = ("saddle", "hover", "circle", "lemniscate", "waypoints")
TRAJECTORY_NAMES = BUILTIN_TRAJECTORIES + ("csv", "python")


@dataclass(frozen=True)
class ArmConfig:
    l1: float = param(0.15, unit="m", min=0.0, max=5.0,
                      doc="vertical offset of the shoulder below the centre of gravity")
    l2: float = param(0.35, unit="m", gt=0.0, max=5.0, doc="upper arm length")
    l3: float = param(0.30, unit="m", gt=0.0, max=5.0, doc="forearm length")
    joint_min: tuple[float, ...] = param((-1.57, -1.57, 0.0), unit="rad", length=3,
                                         min=-math.pi, max=math.pi, doc="lower joint limits q1..q3")
    joint_max: tuple[float, ...] = param((1.57, 0.5, 2.5), unit="rad", length=3,
                                         min=-math.pi, max=math.pi, doc="upper joint limits q1..q3")

    def __post_init__(self) -> None:
        for j, (lo, hi) in enumerate(zip(self.joint_min, self.joint_max)):
            if not lo < hi:
                raise Invalid(f"joint_max[{j}]",
                              f"upper limit {hi} rad must be above the lower limit {lo} rad (joint_min[{j}])")

    @property
    def geometry(self) -> ArmGeometry:
        return ArmGeometry(self.l1, self.l2, self.l3)


@dataclass(frozen=True)
class LimitsConfig:
    vel_max_flu: tuple[float, ...] = param((2.0, 2.0, 1.0), unit="m/s", length=3, gt=0.0, max=20.0,
                                           doc="max |u_l|, |u_m|, |u_n| of the quadcopter")
    yaw_rate_max: float = param(1.0, unit="rad/s", gt=0.0, max=6.0, doc="max |omega|")
    joint_rate_max: tuple[float, ...] = param((1.0, 1.0, 1.0), unit="rad/s", length=3, gt=0.0, max=20.0,
                                              doc="max |dq1|, |dq2|, |dq3|")
    accel_ff_max: float = param(2.5, unit="m/s^2", gt=0.0, max=20.0,
                                doc="max |acceleration feedforward| sent (ArduCopter's WPNAV_ACCEL default)")


@dataclass(frozen=True)
class NullSpaceConfig:
    enabled: bool = param(True, doc="add (I - J# J) v0 pursuing the preferred arm posture")
    gain: float = param(0.5, unit="rad/s", gt=0.0, max=10.0,
                        doc="v0 = gain * tanh(posture - q) on the arm joints")
    posture: tuple[float, ...] = param((0.0, -0.5, 1.2), unit="rad", length=3,
                                       min=-math.pi, max=math.pi, doc="preferred arm posture q1..q3")


@dataclass(frozen=True)
class VelocityBiasConfig:
    enabled: bool = param(False, doc="add the autopilot's velocity-estimate bias (its velocity minus its "
                                     "position estimate's rate, observed: companion/flight/drift.py) to the "
                                     "tracking and hold setpoints, so the position estimate moves as asked "
                                     "(PX4 SIH: 0.2-0.3 m/s std, up to 0.9 m/s)")
    omega: float = param(0.5, unit="rad/s", gt=0.0, max=10.0,
                         doc="the observer's bandwidth (critically damped): slower changes are followed")
    max_mps: float = param(1.0, unit="m/s", gt=0.0, max=5.0, doc="the observed bias is kept within this per axis")


@dataclass(frozen=True)
class GainsConfig:
    K: tuple[float, ...] = param((3.0, 3.0, 3.0), unit="1/s", length=3, gt=0.0, max=100.0,
                                 doc="diag(kx, ky, kz): error gains")
    L: tuple[float, ...] = param((0.5, 0.5, 0.5), unit="m/s", length=3, gt=0.0, max=20.0,
                                 doc="diag(lx, ly, lz): saturation of the corrective velocity")
    W: tuple[float, ...] | tuple[tuple[float, ...], ...] = param(
        (1.0, 1.0, 1.0, 1.0, 10.0, 10.0, 10.0), unit="",
        doc="weights of u_l, u_m, u_n, omega, dq1..dq3: 7 numbers (diagonal) or a 7x7 "
            "symmetric positive definite matrix")
    t_lead_s: float = param(0.0, unit="s", min=0.0, max=2.0,
                            doc="feedforward evaluated ahead: hdot_d(t + t_lead)")
    W_corr: tuple[float, ...] = param((1.0,) * 4 + (0.1,) * 3, unit="", length=7, gt=0.0,
                                      doc="diagonal weights of the corrective term alone (the frequency "
                                          "split: a lighter arm takes the fast corrections); equal to a "
                                          "diagonal W: one weighting, the paper's law")
    accel_ff: bool = param(True, doc="send the vehicle's share of hddot_d(t + t_lead) as the "
                                      "setpoint's acceleration (the autopilot's own feedforward)")
    nullspace: NullSpaceConfig = param(NullSpaceConfig())
    velocity_bias: VelocityBiasConfig = param(VelocityBiasConfig())

    def __post_init__(self) -> None:
        w = self.W
        if w and isinstance(w[0], tuple):
            if len(w) != 7 or any(len(row) != 7 for row in w):
                raise Invalid("W", "a matrix W must be 7x7")
            import numpy as np          # only for a full matrix W (a flight's usual W is diagonal)
            m = np.array(w, dtype=float)
            if not np.allclose(m, m.T, rtol=0.0, atol=1e-12):
                raise Invalid("W", "matrix W must be symmetric")
            try:
                np.linalg.cholesky(m)
            except np.linalg.LinAlgError:
                raise Invalid("W", "matrix W is not positive definite "
                              f"(smallest eigenvalue {np.linalg.eigvalsh(m)[0]:.3g})") from None
        else:
            if len(w) != 7:
                raise Invalid("W", f"expected 7 weights (or a 7x7 matrix), got {len(w)}")
            for i, wi in enumerate(w):
                if not wi > 0.0:
                    raise Invalid(f"W[{i}]", f"weight must be > 0 for W to be positive definite, got {wi}")

    @property
    def W_matrix(self) -> "numpy.ndarray":  # noqa: F821
        import numpy as np
        w = self.W
        return np.array(w, dtype=float) if isinstance(w[0], tuple) else np.diag(np.array(w, dtype=float))


def _require_points(points: tuple, key: str, minimum: int) -> None:
    if len(points) < minimum:
        raise Invalid(key, f"needs at least {minimum} point(s), got {len(points)}")
    for i, p in enumerate(points):
        if len(p) != 3:
            raise Invalid(f"{key}[{i}]", f"a point is [x, y, z] in m (ENU), got {len(p)} values")


@dataclass(frozen=True)
class SaddleParams:
    """The paper's saddle: h_d = (x0 + x_rate t, y0 + y_amp sin(y_omega t), z0 + z_amp sin(z_omega t))."""
    x0: float = param(0.0, unit="m")
    x_rate: float = param(0.07, unit="m/s", min=-5.0, max=5.0)
    y0: float = param(0.2, unit="m")
    y_amp: float = param(0.7, unit="m", min=0.0, max=100.0)
    y_omega: float = param(0.2, unit="rad/s", min=0.0, max=10.0)
    z0: float = param(3.0, unit="m")
    z_amp: float = param(0.2, unit="m", min=0.0, max=100.0)
    z_omega: float = param(0.4, unit="rad/s", min=0.0, max=10.0)


@dataclass(frozen=True)
class HoverParams:
    point: tuple[float, ...] = param((0.0, 0.0, 3.0), unit="m", length=3, doc="ENU point")


@dataclass(frozen=True)
class CircleParams:
    center: tuple[float, ...] = param((0.0, 0.0, 3.0), unit="m", length=3)
    radius: float = param(1.0, unit="m", gt=0.0, max=1000.0)
    period_s: float = param(30.0, unit="s", gt=0.0)
    clockwise: bool = param(False)


@dataclass(frozen=True)
class LemniscateParams:
    """Gerono's lemniscate: (a sin wt, a sin wt cos wt) around the centre."""
    center: tuple[float, ...] = param((0.0, 0.0, 3.0), unit="m", length=3)
    half_width: float = param(1.0, unit="m", gt=0.0, max=1000.0)
    period_s: float = param(40.0, unit="s", gt=0.0)


@dataclass(frozen=True)
class WaypointsParams:
    points: tuple[tuple[float, ...], ...] = param(
        ((0.0, 0.0, 3.0), (1.0, 0.0, 3.0), (1.0, 1.0, 3.5), (0.0, 0.0, 3.0)), unit="m",
        doc="ENU points joined by minimum-jerk segments")
    mean_speed: float = param(0.25, unit="m/s", gt=0.0, max=20.0, doc="sets each segment's duration")
    min_segment_s: float = param(1.0, unit="s", gt=0.0, doc="shortest segment")

    def __post_init__(self) -> None:
        _require_points(self.points, "points", 2)


@dataclass(frozen=True)
class CsvParams:
    """Samples from a file: columns t, x, y, z (s, ENU m), optionally yaw (rad), any spacing."""
    file: str = param("", doc="CSV file with a header row t,x,y,z[,yaw] (relative to the file that "
                               "names it); a quintic spline through the rows (docs/missions.md)")
    #: the spline made from the file by companion.settings.trajdata (not a key)
    spline: object = field(default=None, compare=False, metadata={"internal": True})


@dataclass(frozen=True)
class PythonParams:
    """A Python function of t returning (position, velocity, acceleration), ENU m, m/s, m/s^2."""
    target: str = param("", doc="'module:function' (imported as Python imports it) or "
                                 "'path/to/file.py:function' (relative to the file that names it)")
    #: the imported function (companion.settings.trajdata; not a key)
    function: object = field(default=None, compare=False, metadata={"internal": True})


@dataclass(frozen=True)
class TrajectoryConfig:
    name: str = param("saddle", choices=TRAJECTORY_NAMES)
    saddle: SaddleParams = param(SaddleParams())
    hover: HoverParams = param(HoverParams())
    circle: CircleParams = param(CircleParams())
    lemniscate: LemniscateParams = param(LemniscateParams())
    waypoints: WaypointsParams = param(WaypointsParams())
    csv: CsvParams = param(CsvParams())
    python: PythonParams = param(PythonParams())

    def __post_init__(self) -> None:
        if self.name == "csv" and not self.csv.file:
            raise Invalid("csv.file", "name = 'csv' needs the file of samples (t,x,y,z[,yaw])")
        if self.name == "python" and not self.python.target:
            raise Invalid("python.target", "name = 'python' needs 'module:function'")


@dataclass(frozen=True)
class SimulationConfig:
    initial_q: tuple[float, ...] = param((-0.3, 0.9, 3.7, 0.3, 0.0, -0.5, 1.2), length=7,
                                         doc="x, y, z (m, ENU), psi, q1, q2, q3 (rad) at t = 0")
    duration_s: float = param(60.0, unit="s", gt=0.0, max=86400.0)
    settle_s: float = param(20.0, unit="s", min=0.0)
    rate_hz: float = param(100.0, unit="Hz", gt=0.0, max=10000.0, doc="output (CSV) sample rate")
    rtol: float = param(1e-10, gt=0.0, max=1e-3, doc="ODE integrator relative tolerance")
    atol: float = param(1e-12, gt=0.0, max=1e-3, doc="ODE integrator absolute tolerance")
    lyapunov_tol: float = param(1e-14, unit="m^2", min=0.0,
                                doc="a V increase smaller than this is integration noise")


@dataclass(frozen=True)
class Config:
    arm: ArmConfig = param(ArmConfig())
    limits: LimitsConfig = param(LimitsConfig())
    gains: GainsConfig = param(GainsConfig())
    trajectory: TrajectoryConfig = param(TrajectoryConfig())
    simulation: SimulationConfig = param(SimulationConfig())
    # --- the companion process's sections (companion/settings/sections.py) ---
    link: LinkConfig = param(LinkConfig())
    rate: RateConfig = param(RateConfig())
    profile: ProfileConfig = param(ProfileConfig())
    failsafe: FailsafeConfig = param(FailsafeConfig())
    geofence: GeofenceConfig = param(GeofenceConfig())
    servos: ServoConfig = param(ServoConfig())
    mission: MissionConfig = param(MissionConfig())
    signing: SigningConfig = param(SigningConfig())
    conflicts: ConflictConfig = param(ConflictConfig())
    view: ViewConfig = param(ViewConfig())
    logs: LogConfig = param(LogConfig())
    source: str = field(default="<defaults>", compare=False, metadata={"internal": True})

    def __post_init__(self) -> None:
        _check_across_sections(self)


#: PX4 moves only actuator set 1's six outputs (DO_SET_ACTUATOR params 1-6, index 0).
PX4_CHANNEL_PROBLEM = ("{channel} cannot move with PX4: the arm is driven by DO_SET_ACTUATOR, whose six "
                       "values are actuator set 1 (functions 301-306, PWM_MAIN_FUNCn = 301..); use 1-6")


def _check_across_sections(cfg: "Config") -> None:
    """Values that are each in bounds but contradict another section's."""
    lo, hi = cfg.arm.joint_min, cfg.arm.joint_max
    postures = [("mission.arm_posture_rad", cfg.mission.arm_posture_rad)]
    if cfg.gains.nullspace.enabled:
        postures.append(("gains.nullspace.posture", cfg.gains.nullspace.posture))
    for key, posture in postures:
        for j, q in enumerate(posture):
            if not lo[j] <= q <= hi[j]:
                raise Invalid(f"{key}[{j}]", f"{q} rad is outside the joint limits "
                                             f"[{lo[j]}, {hi[j]}] rad (arm.joint_min/joint_max[{j}])")
            cal = cfg.servos.joints[j] if cfg.servos.enabled and j < len(cfg.servos.joints) else None
            if cal is not None and not cal.min_rad <= q <= cal.max_rad:
                raise Invalid(f"{key}[{j}]", f"{q} rad is outside the servo's range [{cal.min_rad}, "
                                             f"{cal.max_rad}] rad (servos.joints[{j}].min_rad/max_rad)")
    if cfg.profile.autopilot == "px4" and cfg.servos.enabled and not cfg.servos.direct:
        for j, cal in enumerate(cfg.servos.joints):
            if not 1 <= cal.channel <= 6:
                raise Invalid(f"servos.joints[{j}].channel", PX4_CHANNEL_PROBLEM.format(channel=cal.channel))
    fence = cfg.geofence
    if fence.enabled and not fence.min_enu_m[2] < cfg.mission.takeoff_alt_m < fence.max_enu_m[2]:
        raise Invalid("mission.takeoff_alt_m", f"take-off to {cfg.mission.takeoff_alt_m} m leaves the "
                                               f"geofence (z from {fence.min_enu_m[2]} to {fence.max_enu_m[2]} m)")


def _merge(base: dict, over: dict) -> dict:
    out = dict(base)
    for key, value in over.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = _merge(out[key], value)
        else:
            out[key] = value
    return out


def _load_table(path: Path, seen: tuple[Path, ...] = ()) -> dict:
    table = trajdata.relative_to(read_toml(path), path)
    base = table.pop("base", None)
    if base is None:
        return table
    if not isinstance(base, str):
        raise ConfigError(str(path), "base", f"expected a file name, got {base!r}")
    base_path = path.parent / base
    if not base_path.exists():
        base_path = resolve(base)
    if base_path.resolve() in seen:
        raise ConfigError(str(path), "base", f"includes itself through {base_path}")
    base_table = _load_table(base_path, seen + (path.resolve(),))
    build(Config, base_table, file=str(base_path))
    return _merge(base_table, table)


def load_config(path: str | Path = "default.toml", overrides: dict | None = None) -> Config:
    """Load and validate a configuration file (a path, or a shipped name)."""
    path = resolve(path)
    table = _load_table(path)
    if overrides:
        table = _merge(table, overrides)
    cfg = dataclasses.replace(build(Config, table, file=str(path)), source=str(path))
    return trajdata.attach(cfg)
