"""The companion's frame conversions (the mock keeps its own, on purpose).

The codec, the flight layer, the truth's scoring and the view's replay
convert through these functions. One conversion is also written out
inline: ``companion/cli/lockstep.py`` (``PhysicalError.sample``, lockstep
scoring only) turns the mock's true NED pose into a configuration with the
signs of :func:`ned_to_enu` and :func:`yaw_ned_to_enu` (docs/design.md
section 2).

World frame: ENU (x east, y north, z up; ROS REP-103). MAVLink LOCAL_NED is
x north, y east, z down. Yaw in ENU is counter-clockwise from east; NED yaw
is clockwise from north, so ``yaw_enu = pi/2 - yaw_ned`` and a yaw *rate*
only changes sign.

Body frames: the controller's frame H is FLU (l forward, m left, n up),
rotated from the world by the heading only (the kinematic model has no
tilt). MAVLink body frames are FRD. ``BODY_NED`` setpoints are
forward-right-down rotated by the heading only, with vz in the earth frame,
which for a heading-only frame is the same number.

All functions take and return plain floats / tuples: they run in the hot
path, where a numpy call costs more than the arithmetic.
"""

from __future__ import annotations

import math

Vec3 = tuple[float, float, float]

TWO_PI = 2.0 * math.pi


def wrap_pi(angle: float) -> float:
    """Angle in [-pi, pi)."""
    return (angle + math.pi) % TWO_PI - math.pi


# --- world frames ---------------------------------------------------------

def enu_to_ned(v: Vec3) -> Vec3:
    """A position or velocity from ENU to NED (the map is its own inverse)."""
    return (v[1], v[0], -v[2])


def ned_to_enu(v: Vec3) -> Vec3:
    """A position or velocity from NED to ENU."""
    return (v[1], v[0], -v[2])


def yaw_ned_to_enu(yaw_ned: float) -> float:
    return wrap_pi(math.pi / 2.0 - yaw_ned)


def yaw_enu_to_ned(yaw_enu: float) -> float:
    return wrap_pi(math.pi / 2.0 - yaw_enu)


def yaw_rate_enu_to_ned(rate_enu: float) -> float:
    """Counter-clockwise (ENU, z up) to clockwise (NED, z down) positive."""
    return -rate_enu


def yaw_rate_ned_to_enu(rate_ned: float) -> float:
    return -rate_ned


# --- body frames ----------------------------------------------------------

def flu_to_frd(v: Vec3) -> Vec3:
    return (v[0], -v[1], -v[2])


def frd_to_flu(v: Vec3) -> Vec3:
    return (v[0], -v[1], -v[2])


def flu_to_enu(v_flu: Vec3, yaw_enu: float) -> Vec3:
    """Heading-frame FLU vector to ENU: rotate by the ENU yaw about z."""
    c, s = math.cos(yaw_enu), math.sin(yaw_enu)
    return (c * v_flu[0] - s * v_flu[1], s * v_flu[0] + c * v_flu[1], v_flu[2])


def enu_to_flu(v_enu: Vec3, yaw_enu: float) -> Vec3:
    c, s = math.cos(yaw_enu), math.sin(yaw_enu)
    return (c * v_enu[0] + s * v_enu[1], -s * v_enu[0] + c * v_enu[1], v_enu[2])


def frd_to_ned(v_frd: Vec3, yaw_ned: float) -> Vec3:
    """Heading-frame FRD vector to NED: rotate by the NED yaw about down."""
    c, s = math.cos(yaw_ned), math.sin(yaw_ned)
    return (c * v_frd[0] - s * v_frd[1], s * v_frd[0] + c * v_frd[1], v_frd[2])


def ned_to_frd(v_ned: Vec3, yaw_ned: float) -> Vec3:
    c, s = math.cos(yaw_ned), math.sin(yaw_ned)
    return (c * v_ned[0] + s * v_ned[1], -s * v_ned[0] + c * v_ned[1], v_ned[2])


# --- the setpoint the companion sends --------------------------------------

def body_command_to_local_ned(u_l: float, u_m: float, u_n: float, omega: float,
                              yaw_enu: float) -> tuple[float, float, float, float]:
    """(vx, vy, vz, yaw_rate) for MAV_FRAME_LOCAL_NED from the FLU command."""
    vel_ned = enu_to_ned(flu_to_enu((u_l, u_m, u_n), yaw_enu))
    return (vel_ned[0], vel_ned[1], vel_ned[2], yaw_rate_enu_to_ned(omega))


def body_command_to_body_ned(u_l: float, u_m: float, u_n: float,
                             omega: float) -> tuple[float, float, float, float]:
    """(vx, vy, vz, yaw_rate) for MAV_FRAME_BODY_NED / BODY_OFFSET_NED."""
    vel_frd = flu_to_frd((u_l, u_m, u_n))
    return (vel_frd[0], vel_frd[1], vel_frd[2], yaw_rate_enu_to_ned(omega))
