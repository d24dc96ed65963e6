"""Small-vector and quaternion math on plain float tuples for the 400 Hz hot path.

Why tuples: at 3 and 4 elements numpy's per-call overhead (~1 µs) dwarfs the arithmetic, so the
control core works on `tuple[float, ...]`. Quaternions are (w, x, y, z) and rotate FRD body ->
NED world; Euler angles are ZYX (yaw, pitch, roll) in radians, as ArduPilot and PX4 report them.
"""

from __future__ import annotations

import math

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]

ZERO3: Vec3 = (0.0, 0.0, 0.0)
QUAT_IDENTITY: Quat = (1.0, 0.0, 0.0, 0.0)
GRAVITY_M_S2 = 9.80665


def clamp(value: float, low: float, high: float) -> float:
    """Limit `value` to [low, high]."""
    return low if value < low else high if value > high else value


def wrap_pi(angle_rad: float) -> float:
    """Wrap an angle to [-pi, pi)."""
    return (angle_rad + math.pi) % (2.0 * math.pi) - math.pi


def norm3(v: Vec3) -> float:
    """Euclidean length of a 3-vector."""
    return math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])


def is_finite_seq(values) -> bool:
    """True when every element is a finite float (rejects NaN/inf before a controller sees it)."""
    try:
        return all(math.isfinite(v) for v in values)
    except TypeError:
        return False


def quat_multiply(a: Quat, b: Quat) -> Quat:
    """Hamilton product a ⊗ b."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    )


def quat_conjugate(q: Quat) -> Quat:
    """Inverse of a unit quaternion."""
    return (q[0], -q[1], -q[2], -q[3])


def quat_normalize(q: Quat) -> Quat:
    """Scale to unit length; identity for a zero or non-finite input."""
    n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    if not (n > 1e-12 and math.isfinite(n)):
        return QUAT_IDENTITY
    inv = 1.0 / n
    return (q[0] * inv, q[1] * inv, q[2] * inv, q[3] * inv)


def quat_rotate(q: Quat, v: Vec3) -> Vec3:
    """Rotate a body-frame vector into the world frame: R(q) v."""
    w, x, y, z = q
    vx, vy, vz = v
    # t = 2 * (q_vec x v)
    tx = 2.0 * (y * vz - z * vy)
    ty = 2.0 * (z * vx - x * vz)
    tz = 2.0 * (x * vy - y * vx)
    return (
        vx + w * tx + (y * tz - z * ty),
        vy + w * ty + (z * tx - x * tz),
        vz + w * tz + (x * ty - y * tx),
    )


def quat_rotate_inverse(q: Quat, v: Vec3) -> Vec3:
    """Rotate a world-frame vector into the body frame: R(q)^T v."""
    return quat_rotate((q[0], -q[1], -q[2], -q[3]), v)


def quat_from_euler(roll_rad: float, pitch_rad: float, yaw_rad: float) -> Quat:
    """ZYX Euler angles -> quaternion (body -> NED)."""
    cr, sr = math.cos(0.5 * roll_rad), math.sin(0.5 * roll_rad)
    cp, sp = math.cos(0.5 * pitch_rad), math.sin(0.5 * pitch_rad)
    cy, sy = math.cos(0.5 * yaw_rad), math.sin(0.5 * yaw_rad)
    return (
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    )


def quat_to_euler(q: Quat) -> Vec3:
    """Quaternion -> ZYX Euler (roll, pitch, yaw) in radians, yaw in [-pi, pi]."""
    w, x, y, z = q
    roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    sinp = clamp(2.0 * (w * y - z * x), -1.0, 1.0)
    pitch = math.asin(sinp)
    yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return (roll, pitch, yaw)


def quat_from_rotvec(rx: float, ry: float, rz: float) -> Quat:
    """Rotation vector (axis * angle, rad) -> quaternion."""
    angle = math.sqrt(rx * rx + ry * ry + rz * rz)
    if angle < 1e-9:
        return quat_normalize((1.0, 0.5 * rx, 0.5 * ry, 0.5 * rz))
    s = math.sin(0.5 * angle) / angle
    return (math.cos(0.5 * angle), rx * s, ry * s, rz * s)


def quat_integrate(q: Quat, wx: float, wy: float, wz: float, dt_s: float) -> Quat:
    """Advance q by a constant body rate (rad/s) for dt_s: q ⊗ exp(ω dt / 2), renormalised."""
    return quat_normalize(quat_multiply(q, quat_from_rotvec(wx * dt_s, wy * dt_s, wz * dt_s)))


def tilt_rad(q: Quat) -> float:
    """Angle between body down axis and world down (rad)."""
    x, y = q[1], q[2]
    c = 1.0 - 2.0 * (x * x + y * y)  # R[2][2]
    return math.acos(clamp(c, -1.0, 1.0))
