"""Attitude loop: quaternion error -> body rate setpoint (rad/s, FRD). No I/O.

Tilt and yaw are decoupled (PX4's reduced attitude): the tilt error is the shortest rotation that
aligns the thrust axis, the yaw error is the remaining rotation about the desired thrust axis,
and each gets its own gain, so a large yaw error never tilts the vehicle.
Each axis uses ArduPilot's square-root controller:
linear (gain P) near zero, and limited so the commanded rate can be stopped within the axis
acceleration limit ATC_ACCEL_*_MAX. Rates are then clamped to ATC_RATE_*_MAX.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from fcu.core.frozen_build import positional_builder
from fcu.core.geometry import Quat, Vec3
from fcu.core.geometry_jit import quat_multiply, quat_normalize, quat_rotate, quat_rotate_inverse

# Layout of the controller's float64 array: gains, then the last update's q_sp, error, output.
P_ROLL, P_PITCH, P_YAW, ACC_ROLL, ACC_PITCH, ACC_YAW, RMAX_ROLL, RMAX_PITCH, RMAX_YAW = range(9)
Q_SP, ERR, RATE_SP = 9, 13, 16
ATT_SIZE = 19


def sqrt_controller(error: float, p: float, accel_max: float) -> float:
    """ArduPilot-style sqrt controller: P near zero, sqrt(2·a·|e|) profile far away.

    error in rad (or m), p in 1/s, accel_max in rad/s² (or m/s²; <= 0 means pure P).
    """
    if accel_max <= 0.0:
        return p * error
    if p <= 0.0:
        return math.copysign(math.sqrt(2.0 * accel_max * abs(error)), error)
    linear_dist = accel_max / (p * p)
    if abs(error) <= linear_dist:
        return p * error
    return math.copysign(math.sqrt(2.0 * accel_max * (abs(error) - 0.5 * linear_dist)), error)


sqrt_controller_jit = njit(cache=True)(sqrt_controller)  # the same function for numba kernels


@dataclass(frozen=True, slots=True)
class AttitudeGains:
    """Angle P gains (1/s), accel limits (rad/s², 0 = none), rate limits (rad/s, 0 = none)."""

    p_roll: float
    p_pitch: float
    p_yaw: float
    accel_max_roll: float
    accel_max_pitch: float
    accel_max_yaw: float
    rate_max_roll: float
    rate_max_pitch: float
    rate_max_yaw: float


@dataclass(frozen=True, slots=True)
class AttitudeControlStatus:
    """Attitude error (rotation vector, rad, body) and the rate setpoint produced."""

    q_sp: Quat
    error_frd_rad: Vec3
    rate_sp_frd_rad_s: Vec3


_build_attitude_status = positional_builder(AttitudeControlStatus)


@njit(cache=True)
def _limit(v: float, lim: float) -> float:
    if lim <= 0.0:
        return v
    return -lim if v < -lim else lim if v > lim else v


@njit(cache=True)
def attitude_step(a: np.ndarray, qw: float, qx: float, qy: float, qz: float, dw: float,
                  dx: float, dy: float, dz: float, yaw_rate_ff_rad_s: float) -> None:  # fmt: skip
    """One attitude update on the array `a` (layout above): writes the rate setpoint
    (rad/s FRD) at RATE_SP steering q (w, x, y, z) to the setpoint d."""
    # thrust axes (body z expressed in world)
    ez0, ez1, ez2 = quat_rotate(qw, qx, qy, qz, 0.0, 0.0, 1.0)
    ed0, ed1, ed2 = quat_rotate(dw, dx, dy, dz, 0.0, 0.0, 1.0)
    # shortest rotation ez -> ezd (world frame), quaternion (1 + dot, ez x ezd) normalised
    cx = ez1 * ed2 - ez2 * ed1
    cy = ez2 * ed0 - ez0 * ed2
    cz = ez0 * ed1 - ez1 * ed0
    dot = ez0 * ed0 + ez1 * ed1 + ez2 * ed2
    if dot < -0.999999:
        # opposite thrust axes: rotate about body x (any axis perpendicular works)
        bx, by, bz = quat_rotate(qw, qx, qy, qz, 1.0, 0.0, 0.0)
        tw, tx, ty, tz = quat_normalize(0.0, bx, by, bz)
    else:
        tw, tx, ty, tz = quat_normalize(1.0 + dot, cx, cy, cz)
    rw, rx_, ry_, rz_ = quat_multiply(tw, tx, ty, tz, qw, qx, qy, qz)
    # remaining rotation about the (desired) thrust axis: the yaw error, taken separately
    mw, _mx, _my, mz = quat_multiply(rw, -rx_, -ry_, -rz_, dw, dx, dy, dz)
    w_mix, z_mix = mw, mz
    if w_mix < 0.0:
        w_mix, z_mix = -w_mix, -z_mix
    e_yaw = 2.0 * math.atan2(z_mix, w_mix)
    # tilt error as an exact rotation vector in the body frame
    w_e, x_e, y_e, z_e = quat_multiply(qw, -qx, -qy, -qz, rw, rx_, ry_, rz_)
    if w_e < 0.0:
        w_e, x_e, y_e, z_e = -w_e, -x_e, -y_e, -z_e
    s_e = math.sqrt(x_e * x_e + y_e * y_e + z_e * z_e)
    k = 2.0 * math.atan2(s_e, w_e) / s_e if s_e > 1e-9 else 2.0
    ex, ey, ez_ = k * x_e, k * y_e, k * z_e + e_yaw
    rx = sqrt_controller_jit(ex, a[P_ROLL], a[ACC_ROLL])
    ry = sqrt_controller_jit(ey, a[P_PITCH], a[ACC_PITCH])
    rz = sqrt_controller_jit(ez_, a[P_YAW], a[ACC_YAW])
    if yaw_rate_ff_rad_s != 0.0:
        fx, fy, fz = quat_rotate_inverse(qw, qx, qy, qz, 0.0, 0.0, yaw_rate_ff_rad_s)
        rx, ry, rz = rx + fx, ry + fy, rz + fz
    a[Q_SP], a[Q_SP + 1], a[Q_SP + 2], a[Q_SP + 3] = dw, dx, dy, dz
    a[ERR], a[ERR + 1], a[ERR + 2] = ex, ey, ez_
    a[RATE_SP] = _limit(rx, a[RMAX_ROLL])
    a[RATE_SP + 1] = _limit(ry, a[RMAX_PITCH])
    a[RATE_SP + 2] = _limit(rz, a[RMAX_YAW])


class AttitudeController:
    """Quaternion attitude P controller with yaw decoupling (state in the float64 array `a`)."""

    __slots__ = ("_g", "a")

    def __init__(self, gains: AttitudeGains) -> None:
        self.a = np.zeros(ATT_SIZE)
        self.set_gains(gains)
        self.reset()

    def set_gains(self, gains: AttitudeGains) -> None:
        """Apply new gains."""
        self._g = gains
        g = gains
        self.a[:9] = (
            g.p_roll, g.p_pitch, g.p_yaw, g.accel_max_roll, g.accel_max_pitch, g.accel_max_yaw,
            g.rate_max_roll, g.rate_max_pitch, g.rate_max_yaw,
        )  # fmt: skip

    def reset(self) -> None:
        """Nothing integrates here; clears the logged state."""
        self.a[Q_SP:] = 0.0
        self.a[Q_SP] = 1.0

    def update(self, q_wxyz: Quat, q_sp_wxyz: Quat, yaw_rate_ff_rad_s: float = 0.0) -> Vec3:
        """Return body rate setpoint (rad/s FRD) steering `q_wxyz` to `q_sp_wxyz`.

        `yaw_rate_ff_rad_s` is an earth-frame yaw-rate feed-forward (pilot stick), added along
        the world down axis expressed in body frame.
        """
        attitude_step(self.a, *q_wxyz, *q_sp_wxyz, float(yaw_rate_ff_rad_s))
        v = self.a.tolist()
        return (v[RATE_SP], v[RATE_SP + 1], v[RATE_SP + 2])

    def status(self) -> AttitudeControlStatus:
        """Last error and rate setpoint."""
        v = self.a.tolist()
        return _build_attitude_status(
            tuple(v[Q_SP : Q_SP + 4]), tuple(v[ERR : ERR + 3]), tuple(v[RATE_SP : RATE_SP + 3])
        )
