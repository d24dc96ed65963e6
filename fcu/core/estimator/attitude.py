"""Attitude filter: Mahony complementary filter on gyro, accelerometer and compass.

Gyro rates are integrated (quaternion exponential); the accelerometer corrects tilt and the
compass corrects heading only (its correction is applied about the world down axis, so a
magnetic disturbance can't tilt the estimate). Gyro bias is the integral of the correction.
On a multicopter the accelerometer measures thrust, not gravity, whenever the vehicle
accelerates, so the expected specific force uses a reference acceleration (the GPS-derived
acceleration, like ArduPilot's DCM) when one is given: f_pred = Rᵀ (a_ned - g_ned).
Gains in 1/s (AHRS_RP_P, AHRS_YAW_P) and 1/s² (AHRS_GYRO_BI).
"""

from __future__ import annotations

import math

from fcu.core.geometry import (
    GRAVITY_M_S2,
    Quat,
    Vec3,
    quat_from_euler,
    quat_integrate,
    quat_rotate,
    quat_rotate_inverse,
    wrap_pi,
)

GYRO_BIAS_LIMIT_RAD_S = 0.15
INIT_GAIN_BOOST = 10.0
INIT_BOOST_S = 3.0


def tilt_from_accel(accel_frd_m_s2: Vec3) -> tuple[float, float]:
    """(roll, pitch) in rad from a specific-force sample of a vehicle at rest."""
    ax, ay, az = accel_frd_m_s2
    return math.atan2(-ay, -az), math.atan2(ax, math.hypot(ay, az))


def heading_from_mag(q_tilt: Quat, field_frd: Vec3, declination_rad: float) -> float:
    """Yaw (rad) that makes the horizontal field point to magnetic north."""
    mw = quat_rotate(q_tilt, field_frd)
    return wrap_pi(declination_rad - math.atan2(mw[1], mw[0]))


class AttitudeFilter:
    """Mahony filter; `update` once per IMU sample."""

    __slots__ = (
        "_age_s",
        "accel_error_m_s2",
        "declination_rad",
        "gyro_bias_frd_rad_s",
        "initialised",
        "ki",
        "kp_rp",
        "kp_yaw",
        "q_wxyz",
        "yaw_error_rad",
    )

    def __init__(
        self, kp_rp: float, kp_yaw: float, ki: float, declination_rad: float = 0.0
    ) -> None:
        self.kp_rp, self.kp_yaw, self.ki = kp_rp, kp_yaw, ki
        self.declination_rad = declination_rad
        self.reset()

    def reset(self) -> None:
        """Back to uninitialised (next update aligns from accel/mag)."""
        self.q_wxyz: Quat = (1.0, 0.0, 0.0, 0.0)
        self.gyro_bias_frd_rad_s: Vec3 = (0.0, 0.0, 0.0)
        self.initialised = False
        self._age_s = 0.0
        self.accel_error_m_s2 = 0.0
        self.yaw_error_rad = 0.0

    def align(self, accel_frd_m_s2: Vec3, field_frd: Vec3 | None) -> None:
        """Initial attitude from a resting accelerometer (+ compass for heading)."""
        roll, pitch = tilt_from_accel(accel_frd_m_s2)
        q_tilt = quat_from_euler(roll, pitch, 0.0)
        yaw = heading_from_mag(q_tilt, field_frd, self.declination_rad) if field_frd else 0.0
        self.q_wxyz = quat_from_euler(roll, pitch, yaw)
        self.initialised = True
        self._age_s = 0.0

    def update(
        self,
        gyro_frd_rad_s: Vec3,
        accel_frd_m_s2: Vec3,
        field_frd: Vec3 | None,
        dt_s: float,
        accel_ref_ned_m_s2: Vec3 = (0.0, 0.0, 0.0),
    ) -> Quat:
        """One step; `field_frd` only when a new compass sample arrived."""
        if not self.initialised:
            self.align(accel_frd_m_s2, field_frd)
            return self.q_wxyz
        self._age_s += dt_s
        boost = INIT_GAIN_BOOST if self._age_s < INIT_BOOST_S else 1.0
        q = self.q_wxyz
        ex = ey = ez = 0.0
        # --- tilt correction from the accelerometer ---
        ax, ay, az = accel_frd_m_s2
        an = math.sqrt(ax * ax + ay * ay + az * az)
        ref = (accel_ref_ned_m_s2[0], accel_ref_ned_m_s2[1], accel_ref_ned_m_s2[2] - GRAVITY_M_S2)
        px, py, pz = quat_rotate_inverse(q, ref)
        pn = math.sqrt(px * px + py * py + pz * pz)
        self.accel_error_m_s2 = abs(an - pn)
        if an > 1e-3 and pn > 1e-3:
            # trust the accelerometer less when its magnitude disagrees with the prediction
            w = self.kp_rp * boost / (1.0 + (self.accel_error_m_s2 / 2.0) ** 2)
            ax, ay, az = ax / an, ay / an, az / an
            px, py, pz = px / pn, py / pn, pz / pn
            ex += w * (ay * pz - az * py)
            ey += w * (az * px - ax * pz)
            ez += w * (ax * py - ay * px)
        # --- heading correction from the compass (about world down only) ---
        if field_frd is not None:
            mw = quat_rotate(q, field_frd)
            if math.hypot(mw[0], mw[1]) > 1e-6:
                err = wrap_pi(math.atan2(mw[1], mw[0]) - self.declination_rad)
                self.yaw_error_rad = err
                cx, cy, cz = quat_rotate_inverse(q, (0.0, 0.0, -err))
                k = self.kp_yaw * boost
                ex += k * cx
                ey += k * cy
                ez += k * cz
        bx, by, bz = self.gyro_bias_frd_rad_s
        if self.ki > 0.0:
            lim = GYRO_BIAS_LIMIT_RAD_S
            ki_dt = self.ki * dt_s / max(self.kp_rp, 1e-6)
            bx = max(-lim, min(lim, bx - ki_dt * ex))
            by = max(-lim, min(lim, by - ki_dt * ey))
            bz = max(-lim, min(lim, bz - ki_dt * ez))
            self.gyro_bias_frd_rad_s = (bx, by, bz)
        gx, gy, gz = gyro_frd_rad_s
        self.q_wxyz = quat_integrate(q, gx - bx + ex, gy - by + ey, gz - bz + ez, dt_s)
        return self.q_wxyz

    @property
    def age_s(self) -> float:
        """Seconds since alignment."""
        return self._age_s
