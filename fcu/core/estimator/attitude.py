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

import numpy as np
from numba import njit

from fcu.core import geometry_jit as gj
from fcu.core.geometry import (
    GRAVITY_M_S2,
    Quat,
    Vec3,
    quat_from_euler,
    quat_rotate,
    wrap_pi,
)

GYRO_BIAS_LIMIT_RAD_S = 0.15
INIT_GAIN_BOOST = 10.0
INIT_BOOST_S = 3.0

# Layout of the filter's float64 array (a view into the Estimator's state when it owns one).
Q, BIAS, INIT, AGE, ACCEL_ERR, YAW_ERR, KP_RP, KP_YAW, KI, DECL = 0, 4, 7, 8, 9, 10, 11, 12, 13, 14
ATT_FILTER_SIZE = 15


def tilt_from_accel(accel_frd_m_s2: Vec3) -> tuple[float, float]:
    """(roll, pitch) in rad from a specific-force sample of a vehicle at rest."""
    ax, ay, az = accel_frd_m_s2
    return math.atan2(-ay, -az), math.atan2(ax, math.hypot(ay, az))


def heading_from_mag(q_tilt: Quat, field_frd: Vec3, declination_rad: float) -> float:
    """Yaw (rad) that makes the horizontal field point to magnetic north."""
    mw = quat_rotate(q_tilt, field_frd)
    return wrap_pi(declination_rad - math.atan2(mw[1], mw[0]))


@njit(cache=True)
def _align(a: np.ndarray, ax: float, ay: float, az: float, has_field: bool, mx: float,
           my: float, mz: float) -> None:  # fmt: skip
    roll, pitch = math.atan2(-ay, -az), math.atan2(ax, math.hypot(ay, az))
    yaw = 0.0
    if has_field:
        tw, tx, ty, tz = gj.quat_from_euler(roll, pitch, 0.0)
        mw0, mw1, _ = gj.quat_rotate(tw, tx, ty, tz, mx, my, mz)
        yaw = gj.wrap_pi(a[DECL] - math.atan2(mw1, mw0))
    a[Q], a[Q + 1], a[Q + 2], a[Q + 3] = gj.quat_from_euler(roll, pitch, yaw)
    a[INIT] = 1.0
    a[AGE] = 0.0


@njit(cache=True)
def attitude_filter_step(a: np.ndarray, gx: float, gy: float, gz: float, ax: float, ay: float,
                         az: float, has_field: bool, mx: float, my: float, mz: float,
                         dt_s: float, ref_n: float, ref_e: float,
                         ref_d: float) -> None:  # fmt: skip
    """One Mahony step on the array `a` (layout above): gyro rad/s FRD, accel m/s² FRD,
    compass field (any unit) FRD when `has_field`, reference acceleration m/s² NED."""
    if a[INIT] == 0.0:
        _align(a, ax, ay, az, has_field, mx, my, mz)
        return
    a[AGE] += dt_s
    boost = INIT_GAIN_BOOST if a[AGE] < INIT_BOOST_S else 1.0
    qw, qx, qy, qz = a[Q], a[Q + 1], a[Q + 2], a[Q + 3]
    ex = ey = ez = 0.0
    # --- tilt correction from the accelerometer ---
    an = math.sqrt(ax * ax + ay * ay + az * az)
    px, py, pz = gj.quat_rotate_inverse(qw, qx, qy, qz, ref_n, ref_e, ref_d - GRAVITY_M_S2)
    pn = math.sqrt(px * px + py * py + pz * pz)
    accel_error = abs(an - pn)
    a[ACCEL_ERR] = accel_error
    if an > 1e-3 and pn > 1e-3:
        # trust the accelerometer less when its magnitude disagrees with the prediction
        w = a[KP_RP] * boost / (1.0 + (accel_error / 2.0) ** 2)
        ax, ay, az = ax / an, ay / an, az / an
        px, py, pz = px / pn, py / pn, pz / pn
        ex += w * (ay * pz - az * py)
        ey += w * (az * px - ax * pz)
        ez += w * (ax * py - ay * px)
    # --- heading correction from the compass (about world down only) ---
    if has_field:
        mw0, mw1, _ = gj.quat_rotate(qw, qx, qy, qz, mx, my, mz)
        if math.hypot(mw0, mw1) > 1e-6:
            err = gj.wrap_pi(math.atan2(mw1, mw0) - a[DECL])
            a[YAW_ERR] = err
            cx, cy, cz = gj.quat_rotate_inverse(qw, qx, qy, qz, 0.0, 0.0, -err)
            k = a[KP_YAW] * boost
            ex += k * cx
            ey += k * cy
            ez += k * cz
    bx, by, bz = a[BIAS], a[BIAS + 1], a[BIAS + 2]
    if a[KI] > 0.0:
        lim = GYRO_BIAS_LIMIT_RAD_S
        ki_dt = a[KI] * dt_s / max(a[KP_RP], 1e-6)
        bx = max(-lim, min(lim, bx - ki_dt * ex))
        by = max(-lim, min(lim, by - ki_dt * ey))
        bz = max(-lim, min(lim, bz - ki_dt * ez))
        a[BIAS], a[BIAS + 1], a[BIAS + 2] = bx, by, bz
    a[Q], a[Q + 1], a[Q + 2], a[Q + 3] = gj.quat_integrate(
        qw, qx, qy, qz, gx - bx + ex, gy - by + ey, gz - bz + ez, dt_s
    )


def _slot(index: int, doc: str) -> property:
    def get(self: AttitudeFilter) -> float:
        return float(self.a[index])

    def set_(self: AttitudeFilter, value: float) -> None:
        self.a[index] = value

    return property(get, set_, doc=doc)


class AttitudeFilter:
    """Mahony filter; `update` once per IMU sample (state in the float64 array `a`)."""

    __slots__ = ("a",)

    kp_rp = _slot(KP_RP, "Tilt correction gain AHRS_RP_P (1/s).")
    kp_yaw = _slot(KP_YAW, "Heading correction gain AHRS_YAW_P (1/s).")
    ki = _slot(KI, "Gyro bias learning gain AHRS_GYRO_BI (1/s²).")
    declination_rad = _slot(DECL, "Magnetic declination (rad, east +).")
    accel_error_m_s2 = _slot(ACCEL_ERR, "Last |measured| - |predicted| specific force (m/s²).")
    yaw_error_rad = _slot(YAW_ERR, "Last compass heading error (rad).")

    def __init__(
        self, kp_rp: float, kp_yaw: float, ki: float, declination_rad: float = 0.0,
        *, buf: np.ndarray | None = None,
    ) -> None:  # fmt: skip
        self.a = np.zeros(ATT_FILTER_SIZE) if buf is None else buf
        self.kp_rp, self.kp_yaw, self.ki = kp_rp, kp_yaw, ki
        self.declination_rad = declination_rad
        self.reset()

    def reset(self) -> None:
        """Back to uninitialised (next update aligns from accel/mag)."""
        a = self.a
        a[Q : Q + 4] = (1.0, 0.0, 0.0, 0.0)
        a[BIAS : BIAS + 3] = 0.0
        a[INIT] = a[AGE] = a[ACCEL_ERR] = a[YAW_ERR] = 0.0

    @property
    def q_wxyz(self) -> Quat:
        """Attitude estimate (w, x, y, z), body FRD -> NED."""
        return tuple(self.a[Q : Q + 4].tolist())  # type: ignore[return-value]

    @q_wxyz.setter
    def q_wxyz(self, q: Quat) -> None:
        self.a[Q : Q + 4] = q

    @property
    def gyro_bias_frd_rad_s(self) -> Vec3:
        """Learned gyro bias (rad/s FRD)."""
        return tuple(self.a[BIAS : BIAS + 3].tolist())  # type: ignore[return-value]

    @property
    def initialised(self) -> bool:
        """Aligned from a first accelerometer sample."""
        return bool(self.a[INIT])

    def align(self, accel_frd_m_s2: Vec3, field_frd: Vec3 | None) -> None:
        """Initial attitude from a resting accelerometer (+ compass for heading)."""
        roll, pitch = tilt_from_accel(accel_frd_m_s2)
        q_tilt = quat_from_euler(roll, pitch, 0.0)
        yaw = heading_from_mag(q_tilt, field_frd, self.declination_rad) if field_frd else 0.0
        self.q_wxyz = quat_from_euler(roll, pitch, yaw)
        self.a[INIT] = 1.0
        self.a[AGE] = 0.0

    def update(
        self,
        gyro_frd_rad_s: Vec3,
        accel_frd_m_s2: Vec3,
        field_frd: Vec3 | None,
        dt_s: float,
        accel_ref_ned_m_s2: Vec3 = (0.0, 0.0, 0.0),
    ) -> Quat:
        """One step; `field_frd` only when a new compass sample arrived."""
        has_field = bool(field_frd)
        m = field_frd if has_field else (0.0, 0.0, 0.0)
        g, acc, ref = gyro_frd_rad_s, accel_frd_m_s2, accel_ref_ned_m_s2
        attitude_filter_step(self.a, float(g[0]), float(g[1]), float(g[2]), float(acc[0]),
                             float(acc[1]), float(acc[2]), has_field, float(m[0]), float(m[1]),
                             float(m[2]), float(dt_s), float(ref[0]), float(ref[1]),
                             float(ref[2]))  # fmt: skip
        return self.q_wxyz

    @property
    def age_s(self) -> float:
        """Seconds since alignment."""
        return float(self.a[AGE])
