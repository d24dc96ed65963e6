"""Where the sim's local NED frame is on Earth, and the frame conversions at the edges.

The world frame is NED with its origin on the ground at the home point. Geodetic conversion is
the exact WGS-84 local tangent plane (geodetic <-> ECEF <-> NED, tested against pymap3d), with
the home altitude taken as the ellipsoidal height of the origin: the geoid undulation (tens of
metres, constant over a flying field) is ignored, so "alt AMSL" on the wire is home alt AMSL
minus NED down. ENU/FLU helpers exist for consumers such as Foxglove; nothing inside the sim
uses them.

Units: degrees for latitude/longitude (and only there), metres, (w, x, y, z) quaternions.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

#: ArduPilot's SITL test field (Canberra Model Aircraft Club), the default home.
CMAC_HOME = (-35.363261, 149.165230, 584.0)

_SQRT_HALF = math.sqrt(0.5)
# v_enu = A v_ned and v_flu = B v_frd, both as quaternions (w, x, y, z).
_Q_NED_TO_ENU = np.array([0.0, _SQRT_HALF, _SQRT_HALF, 0.0])
_Q_FRD_TO_FLU = np.array([0.0, 1.0, 0.0, 0.0])


@dataclass(frozen=True, slots=True)
class GeoPoint:
    """A WGS-84 position: latitude/longitude in degrees, altitude AMSL in metres.

    Not validated (conversions must never raise mid-flight); `checked_home` validates input.
    """

    lat_deg: float
    lon_deg: float
    alt_amsl_m: float


def checked_home(point: GeoPoint) -> GeoPoint:
    """`point` if it is a usable home (finite, on Earth, -500..20000 m AMSL), else ValueError."""
    values = (point.lat_deg, point.lon_deg, point.alt_amsl_m)
    if not all(isinstance(v, int | float) and math.isfinite(v) for v in values):
        raise ValueError(f"home position must be finite numbers, got {values}")
    if not -90.0 <= point.lat_deg <= 90.0:
        raise ValueError(f"latitude must be in [-90, 90] deg, got {point.lat_deg}")
    if not -180.0 <= point.lon_deg <= 180.0:
        raise ValueError(f"longitude must be in [-180, 180] deg, got {point.lon_deg}")
    if not -500.0 <= point.alt_amsl_m <= 20_000.0:
        raise ValueError(f"altitude must be in [-500, 20000] m AMSL, got {point.alt_amsl_m}")
    return point


def parse_home(text: str) -> GeoPoint:
    """Parse `LAT,LON,ALT` (degrees, degrees, metres AMSL) as given to `--home`."""
    parts = [p.strip() for p in text.split(",")]
    if len(parts) != 3:
        raise ValueError(f"home must be LAT,LON,ALT (deg,deg,m), got {text!r}")
    try:
        lat, lon, alt = (float(p) for p in parts)
    except ValueError:
        raise ValueError(f"home must be three numbers LAT,LON,ALT, got {text!r}") from None
    return checked_home(GeoPoint(lat, lon, alt))


DEFAULT_HOME = GeoPoint(*CMAC_HOME)


# WGS-84 ellipsoid
WGS84_A_M = 6_378_137.0
WGS84_F = 1.0 / 298.257_223_563
WGS84_B_M = WGS84_A_M * (1.0 - WGS84_F)
WGS84_E2 = WGS84_F * (2.0 - WGS84_F)
_EP2 = (WGS84_A_M**2 - WGS84_B_M**2) / WGS84_B_M**2


def geodetic_to_ecef(point: GeoPoint) -> tuple[float, float, float]:
    """Geodetic (deg, deg, m) -> ECEF (m), WGS-84."""
    lat = math.radians(point.lat_deg)
    lon = math.radians(point.lon_deg)
    h = point.alt_amsl_m
    sin_lat = math.sin(lat)
    n = WGS84_A_M / math.sqrt(1.0 - WGS84_E2 * sin_lat * sin_lat)
    return (
        (n + h) * math.cos(lat) * math.cos(lon),
        (n + h) * math.cos(lat) * math.sin(lon),
        (n * (1.0 - WGS84_E2) + h) * sin_lat,
    )


def ecef_to_geodetic(x: float, y: float, z: float) -> tuple[float, float, float]:
    """ECEF (m) -> geodetic (deg, deg, m): Heikkinen's closed form (exact, no iteration).

    Valid everywhere except within ~43 km of the Earth's centre (not a flying field).
    """
    a2 = WGS84_A_M * WGS84_A_M
    b2 = WGS84_B_M * WGS84_B_M
    e2 = WGS84_E2
    p2 = x * x + y * y
    p = math.sqrt(p2)
    f = 54.0 * b2 * z * z
    g = p2 + (1.0 - e2) * z * z - e2 * (a2 - b2)
    c = e2 * e2 * f * p2 / (g * g * g)
    s = (1.0 + c + math.sqrt(c * c + 2.0 * c)) ** (1.0 / 3.0)
    k = s + 1.0 + 1.0 / s
    pp = f / (3.0 * k * k * g * g)
    q = math.sqrt(1.0 + 2.0 * e2 * e2 * pp)
    r0 = -(pp * e2 * p) / (1.0 + q) + math.sqrt(
        max(
            0.0,
            0.5 * a2 * (1.0 + 1.0 / q) - pp * (1.0 - e2) * z * z / (q * (1.0 + q)) - 0.5 * pp * p2,
        )
    )
    u = math.sqrt((p - e2 * r0) ** 2 + z * z)
    v = math.sqrt((p - e2 * r0) ** 2 + (1.0 - e2) * z * z)
    z0 = b2 * z / (WGS84_A_M * v)
    h = u * (1.0 - b2 / (WGS84_A_M * v))
    lat = math.atan2(z + _EP2 * z0, p)
    lon = math.atan2(y, x)
    return math.degrees(lat), math.degrees(lon), h


class LocalTangentFrame:
    """The sim's NED frame at `home`: exact WGS-84 NED <-> geodetic, precomputed rotation.

    NED -> ECEF is linear (origin + rotation), ECEF -> geodetic is Heikkinen's closed form, so
    a conversion costs a few microseconds (it runs at the truth and GPS rates). pymap3d is the
    reference these are tested against.
    """

    def __init__(self, home: GeoPoint) -> None:
        self.home = checked_home(home)
        self._origin = geodetic_to_ecef(home)
        lat = math.radians(home.lat_deg)
        lon = math.radians(home.lon_deg)
        sl, cl = math.sin(lat), math.cos(lat)
        so, co = math.sin(lon), math.cos(lon)
        # columns: north, east, down expressed in ECEF
        self._r = ((-sl * co, -so, -cl * co), (-sl * so, co, -cl * so), (cl, 0.0, -sl))

    def ned_to_geodetic(self, pos_ned_m: np.ndarray) -> GeoPoint:
        """NED (m) relative to home -> geodetic (deg, deg, m AMSL)."""
        n, e, d = float(pos_ned_m[0]), float(pos_ned_m[1]), float(pos_ned_m[2])
        r = self._r
        x0, y0, z0 = self._origin
        lat, lon, alt = ecef_to_geodetic(
            x0 + r[0][0] * n + r[0][1] * e + r[0][2] * d,
            y0 + r[1][0] * n + r[1][1] * e + r[1][2] * d,
            z0 + r[2][0] * n + r[2][1] * e + r[2][2] * d,
        )
        return GeoPoint(lat, lon, alt)

    def geodetic_to_ned(self, point: GeoPoint) -> np.ndarray:
        """Geodetic (deg, deg, m AMSL) -> NED (m) relative to home."""
        x, y, z = geodetic_to_ecef(point)
        x0, y0, z0 = self._origin
        dx, dy, dz = x - x0, y - y0, z - z0
        r = self._r
        return np.array(
            [
                r[0][0] * dx + r[1][0] * dy + r[2][0] * dz,
                r[0][1] * dx + r[1][1] * dy + r[2][1] * dz,
                r[0][2] * dx + r[1][2] * dy + r[2][2] * dz,
            ]
        )


def ned_to_geodetic(pos_ned_m: np.ndarray, home: GeoPoint) -> GeoPoint:
    """NED position relative to home (m) -> geodetic (deg, deg, m AMSL). Exact WGS-84."""
    return LocalTangentFrame(home).ned_to_geodetic(pos_ned_m)


def geodetic_to_ned(point: GeoPoint, home: GeoPoint) -> np.ndarray:
    """Geodetic (deg, deg, m AMSL) -> NED position relative to home (m). Exact WGS-84."""
    return LocalTangentFrame(home).geodetic_to_ned(point)


def ned_to_enu(v_ned: np.ndarray) -> np.ndarray:
    """Swap a NED vector to ENU: (n, e, d) -> (e, n, -d)."""
    return np.array([v_ned[1], v_ned[0], -v_ned[2]], dtype=float)


def enu_to_ned(v_enu: np.ndarray) -> np.ndarray:
    """Swap an ENU vector to NED: (e, n, u) -> (n, e, -u)."""
    return np.array([v_enu[1], v_enu[0], -v_enu[2]], dtype=float)


def frd_to_flu(v_frd: np.ndarray) -> np.ndarray:
    """Body FRD vector -> body FLU: (f, r, d) -> (f, -r, -d)."""
    return np.array([v_frd[0], -v_frd[1], -v_frd[2]], dtype=float)


def flu_to_frd(v_flu: np.ndarray) -> np.ndarray:
    """Body FLU vector -> body FRD: (f, l, u) -> (f, -l, -u)."""
    return np.array([v_flu[0], -v_flu[1], -v_flu[2]], dtype=float)


def quat_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product a * b of (w, x, y, z) quaternions."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return np.array(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ]
    )


def quat_ned_frd_to_enu_flu(q_ned_frd: np.ndarray) -> np.ndarray:
    """Attitude FRD->NED (w, x, y, z) -> attitude FLU->ENU, for ROS/Foxglove consumers.

    v_enu = A R(q) B v_flu with A: NED->ENU and B: FLU->FRD, so q' = q_A * q * q_B.
    """
    q = quat_multiply(
        quat_multiply(_Q_NED_TO_ENU, np.asarray(q_ned_frd, dtype=float)), _Q_FRD_TO_FLU
    )
    if q[0] < 0.0:
        q = -q
    return q


def quat_enu_flu_to_ned_frd(q_enu_flu: np.ndarray) -> np.ndarray:
    """Inverse of `quat_ned_frd_to_enu_flu` (both helper rotations are their own inverses)."""
    q = quat_multiply(
        quat_multiply(_Q_NED_TO_ENU, np.asarray(q_enu_flu, dtype=float)), _Q_FRD_TO_FLU
    )
    if q[0] < 0.0:
        q = -q
    return q


def quat_to_dcm(q_wxyz: np.ndarray) -> np.ndarray:
    """Rotation matrix R (3x3) of a unit quaternion: v_world = R v_body."""
    w, x, y, z = (float(c) for c in q_wxyz)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )
