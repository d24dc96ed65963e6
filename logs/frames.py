"""NED/FRD <-> ENU/FLU conversions for vectors and quaternions.

quadsitl works in world NED and body FRD everywhere; Foxglove (like ROS REP 103) expects world
ENU and body FLU. These conversions are applied only at the logging edge.

Quaternions are (w, x, y, z) and rotate body -> world, as everywhere in quadsitl.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]

_S = math.sqrt(0.5)
#: Rotation taking NED world vectors to ENU (180 deg about (1, 1, 0)/sqrt 2), (w, x, y, z).
Q_ENU_FROM_NED: Quat = (0.0, _S, _S, 0.0)
#: Rotation taking FLU body vectors to FRD (180 deg about body x), (w, x, y, z).
Q_FRD_FROM_FLU: Quat = (0.0, 1.0, 0.0, 0.0)


def _vec3(v: Sequence[float], name: str) -> Vec3:
    if len(v) != 3:
        raise ValueError(f"{name} must have 3 components, got {len(v)}")
    return float(v[0]), float(v[1]), float(v[2])


def ned_to_enu(v_ned: Sequence[float]) -> Vec3:
    """World vector NED -> ENU: (n, e, d) -> (e, n, -d). Any unit."""
    n, e, d = _vec3(v_ned, "v_ned")
    return e, n, -d


def enu_to_ned(v_enu: Sequence[float]) -> Vec3:
    """World vector ENU -> NED: (e, n, u) -> (n, e, -u). Any unit."""
    e, n, u = _vec3(v_enu, "v_enu")
    return n, e, -u


def frd_to_flu(v_frd: Sequence[float]) -> Vec3:
    """Body vector FRD -> FLU: (f, r, d) -> (f, -r, -d). Any unit."""
    f, r, d = _vec3(v_frd, "v_frd")
    return f, -r, -d


def flu_to_frd(v_flu: Sequence[float]) -> Vec3:
    """Body vector FLU -> FRD: the same sign flip (its own inverse)."""
    f, l, u = _vec3(v_flu, "v_flu")
    return f, -l, -u


def quat_multiply(a: Sequence[float], b: Sequence[float]) -> Quat:
    """Hamilton product a * b of (w, x, y, z) quaternions (apply b first, then a)."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    )


def _quat(q: Sequence[float], name: str) -> Quat:
    if len(q) != 4:
        raise ValueError(f"{name} must have 4 components (w, x, y, z), got {len(q)}")
    w, x, y, z = (float(c) for c in q)
    norm = math.sqrt(w * w + x * x + y * y + z * z)
    if not math.isfinite(norm) or norm < 1e-9:
        raise ValueError(f"{name} is not a valid rotation quaternion: {tuple(q)}")
    return w / norm, x / norm, y / norm, z / norm


def quat_ned_frd_to_enu_flu(q_ned_frd_wxyz: Sequence[float]) -> Quat:
    """Attitude FRD->NED to attitude FLU->ENU: q_enu_flu = q_enu_ned * q_ned_frd * q_frd_flu."""
    q = _quat(q_ned_frd_wxyz, "q_ned_frd_wxyz")
    return quat_multiply(quat_multiply(Q_ENU_FROM_NED, q), Q_FRD_FROM_FLU)


def quat_enu_flu_to_ned_frd(q_enu_flu_wxyz: Sequence[float]) -> Quat:
    """Inverse of `quat_ned_frd_to_enu_flu` (both fixed rotations are their own inverse)."""
    q = _quat(q_enu_flu_wxyz, "q_enu_flu_wxyz")
    return quat_multiply(quat_multiply(Q_ENU_FROM_NED, q), Q_FRD_FROM_FLU)


def rotate(q_wxyz: Sequence[float], v: Sequence[float]) -> Vec3:
    """Rotate vector v by unit quaternion q (v' = q v q*)."""
    w, x, y, z = q_wxyz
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


_EARTH_RADIUS_M = 6378137.0  # WGS-84 equatorial radius


def ned_to_geodetic(
    pos_ned_m: Sequence[float], home_lat_deg: float, home_lon_deg: float, home_alt_m: float
) -> tuple[float, float, float]:
    """Local NED offset from home -> (lat deg, lon deg, alt m AMSL).

    Flat-earth (equirectangular) approximation around home, the same one ArduPilot's SITL uses
    for local offsets; error is centimetres over a few kilometres.
    """
    n, e, d = _vec3(pos_ned_m, "pos_ned_m")
    lat = home_lat_deg + math.degrees(n / _EARTH_RADIUS_M)
    cos_lat = max(math.cos(math.radians(home_lat_deg)), 1e-9)
    lon = home_lon_deg + math.degrees(e / (_EARTH_RADIUS_M * cos_lat))
    return lat, lon, home_alt_m - d
