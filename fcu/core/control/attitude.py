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

from fcu.core.geometry import (
    Quat,
    Vec3,
    quat_conjugate,
    quat_multiply,
    quat_normalize,
    quat_rotate,
    quat_rotate_inverse,
)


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


def _limit(v: float, lim: float) -> float:
    if lim <= 0.0:
        return v
    return -lim if v < -lim else lim if v > lim else v


class AttitudeController:
    """Quaternion attitude P controller with yaw decoupling."""

    __slots__ = ("_err", "_g", "_q_sp", "_rate_sp")

    def __init__(self, gains: AttitudeGains) -> None:
        self._g = gains
        self.reset()

    def set_gains(self, gains: AttitudeGains) -> None:
        """Apply new gains."""
        self._g = gains

    def reset(self) -> None:
        """Nothing integrates here; clears the logged state."""
        self._q_sp: Quat = (1.0, 0.0, 0.0, 0.0)
        self._err: Vec3 = (0.0, 0.0, 0.0)
        self._rate_sp: Vec3 = (0.0, 0.0, 0.0)

    def update(self, q_wxyz: Quat, q_sp_wxyz: Quat, yaw_rate_ff_rad_s: float = 0.0) -> Vec3:
        """Return body rate setpoint (rad/s FRD) steering `q_wxyz` to `q_sp_wxyz`.

        `yaw_rate_ff_rad_s` is an earth-frame yaw-rate feed-forward (pilot stick), added along
        the world down axis expressed in body frame.
        """
        g = self._g
        qd = q_sp_wxyz
        # thrust axes (body z expressed in world)
        ez = quat_rotate(q_wxyz, (0.0, 0.0, 1.0))
        ezd = quat_rotate(qd, (0.0, 0.0, 1.0))
        # shortest rotation ez -> ezd (world frame), quaternion (1 + dot, ez x ezd) normalised
        cx = ez[1] * ezd[2] - ez[2] * ezd[1]
        cy = ez[2] * ezd[0] - ez[0] * ezd[2]
        cz = ez[0] * ezd[1] - ez[1] * ezd[0]
        dot = ez[0] * ezd[0] + ez[1] * ezd[1] + ez[2] * ezd[2]
        if dot < -0.999999:
            # opposite thrust axes: rotate about body x (any axis perpendicular works)
            q_tilt = quat_normalize((0.0, *quat_rotate(q_wxyz, (1.0, 0.0, 0.0))))
        else:
            q_tilt = quat_normalize((1.0 + dot, cx, cy, cz))
        q_red = quat_multiply(q_tilt, q_wxyz)
        # remaining rotation about the (desired) thrust axis: the yaw error, taken separately
        q_mix = quat_multiply(quat_conjugate(q_red), qd)
        w_mix, z_mix = q_mix[0], q_mix[3]
        if w_mix < 0.0:
            w_mix, z_mix = -w_mix, -z_mix
        e_yaw = 2.0 * math.atan2(z_mix, w_mix)
        # tilt error as an exact rotation vector in the body frame
        q_e = quat_multiply(quat_conjugate(q_wxyz), q_red)
        w_e = q_e[0]
        if w_e < 0.0:
            q_e = (-w_e, -q_e[1], -q_e[2], -q_e[3])
            w_e = -w_e
        s_e = math.sqrt(q_e[1] * q_e[1] + q_e[2] * q_e[2] + q_e[3] * q_e[3])
        k = 2.0 * math.atan2(s_e, w_e) / s_e if s_e > 1e-9 else 2.0
        ex, ey, ez_ = k * q_e[1], k * q_e[2], k * q_e[3] + e_yaw
        rx = sqrt_controller(ex, g.p_roll, g.accel_max_roll)
        ry = sqrt_controller(ey, g.p_pitch, g.accel_max_pitch)
        rz = sqrt_controller(ez_, g.p_yaw, g.accel_max_yaw)
        if yaw_rate_ff_rad_s != 0.0:
            fx, fy, fz = quat_rotate_inverse(q_wxyz, (0.0, 0.0, yaw_rate_ff_rad_s))
            rx, ry, rz = rx + fx, ry + fy, rz + fz
        out = (
            _limit(rx, g.rate_max_roll),
            _limit(ry, g.rate_max_pitch),
            _limit(rz, g.rate_max_yaw),
        )
        self._q_sp = qd
        self._err = (ex, ey, ez_)
        self._rate_sp = out
        return out

    def status(self) -> AttitudeControlStatus:
        """Last error and rate setpoint."""
        return AttitudeControlStatus(self._q_sp, self._err, self._rate_sp)
