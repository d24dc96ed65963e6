"""numba-compiled twins of `geometry`'s quaternion helpers, for the fcu's numba kernels.

Same formulas in the same operation order as `fcu.core.geometry` (so a kernel and the tuple
code agree to the last bit or two); only callable from other numba functions' hot paths or
from Python where a tuple result is wanted. Quaternions (w, x, y, z) rotate FRD body -> NED.
"""

from __future__ import annotations

import math

from numba import njit


@njit(cache=True)
def clamp(value: float, low: float, high: float) -> float:
    """Limit `value` to [low, high]."""
    return low if value < low else high if value > high else value


@njit(cache=True)
def quat_multiply(
    aw: float, ax: float, ay: float, az: float, bw: float, bx: float, by: float, bz: float
) -> tuple:
    """Hamilton product a ⊗ b as a 4-tuple."""
    return (
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    )


@njit(cache=True)
def quat_normalize(w: float, x: float, y: float, z: float) -> tuple:
    """Unit quaternion; identity for a zero or non-finite input."""
    n = math.sqrt(w * w + x * x + y * y + z * z)
    if not (n > 1e-12 and math.isfinite(n)):
        return (1.0, 0.0, 0.0, 0.0)
    inv = 1.0 / n
    return (w * inv, x * inv, y * inv, z * inv)


@njit(cache=True)
def quat_rotate(w: float, x: float, y: float, z: float, vx: float, vy: float, vz: float) -> tuple:
    """R(q) v: a body-frame vector into the world frame."""
    tx = 2.0 * (y * vz - z * vy)
    ty = 2.0 * (z * vx - x * vz)
    tz = 2.0 * (x * vy - y * vx)
    return (
        vx + w * tx + (y * tz - z * ty),
        vy + w * ty + (z * tx - x * tz),
        vz + w * tz + (x * ty - y * tx),
    )


@njit(cache=True)
def quat_rotate_inverse(
    w: float, x: float, y: float, z: float, vx: float, vy: float, vz: float
) -> tuple:
    """R(q)ᵀ v: a world-frame vector into the body frame."""
    return quat_rotate(w, -x, -y, -z, vx, vy, vz)


@njit(cache=True)
def quat_from_euler(roll_rad: float, pitch_rad: float, yaw_rad: float) -> tuple:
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


@njit(cache=True)
def quat_to_euler(w: float, x: float, y: float, z: float) -> tuple:
    """Quaternion -> ZYX Euler (roll, pitch, yaw) in radians."""
    roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    sinp = clamp(2.0 * (w * y - z * x), -1.0, 1.0)
    pitch = math.asin(sinp)
    yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return (roll, pitch, yaw)


@njit(cache=True)
def quat_integrate(
    w: float, x: float, y: float, z: float, wx: float, wy: float, wz: float, dt_s: float
) -> tuple:
    """q ⊗ exp(ω dt / 2), renormalised (geometry.quat_integrate)."""
    rx, ry, rz = wx * dt_s, wy * dt_s, wz * dt_s
    angle = math.sqrt(rx * rx + ry * ry + rz * rz)
    if angle < 1e-9:
        dw, dx, dy, dz = quat_normalize(1.0, 0.5 * rx, 0.5 * ry, 0.5 * rz)
    else:
        s = math.sin(0.5 * angle) / angle
        dw, dx, dy, dz = math.cos(0.5 * angle), rx * s, ry * s, rz * s
    mw, mx, my, mz = quat_multiply(w, x, y, z, dw, dx, dy, dz)
    return quat_normalize(mw, mx, my, mz)


@njit(cache=True)
def wrap_pi(angle_rad: float) -> float:
    """Wrap an angle to [-pi, pi) (Python float modulo semantics)."""
    return (angle_rad + math.pi) % (2.0 * math.pi) - math.pi
