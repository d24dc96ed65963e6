"""Flat-earth conversion between WGS-84 lat/lon and a local NED frame around an origin.

Same approximation as ArduPilot's Location (equirectangular, Earth radius 6378100 m): errors
stay below a centimetre within a few kilometres of the origin, which covers a SITL flight.
Barometric height uses the ISA troposphere formula.
"""

from __future__ import annotations

import math

EARTH_RADIUS_M = 6_378_100.0
_DEG = math.pi / 180.0
_M_PER_DEG = EARTH_RADIUS_M * _DEG


def lla_to_ne_m(
    lat_deg: float, lon_deg: float, lat0_deg: float, lon0_deg: float
) -> tuple[float, float]:
    """North/east metres of (lat, lon) from the origin (lat0, lon0)."""
    dlon = (lon_deg - lon0_deg + 180.0) % 360.0 - 180.0
    return (
        (lat_deg - lat0_deg) * _M_PER_DEG,
        dlon * _M_PER_DEG * math.cos(lat0_deg * _DEG),
    )


def ne_m_to_lla(
    north_m: float, east_m: float, lat0_deg: float, lon0_deg: float
) -> tuple[float, float]:
    """Inverse of `lla_to_ne_m`."""
    lat = lat0_deg + north_m / _M_PER_DEG
    c = math.cos(lat0_deg * _DEG)
    lon = lon0_deg + (east_m / (_M_PER_DEG * c) if abs(c) > 1e-9 else 0.0)
    lon = (lon + 180.0) % 360.0 - 180.0
    return lat, lon


def pressure_to_altitude_m(pressure_pa: float, sea_level_pa: float = 101_325.0) -> float:
    """ISA pressure altitude (m) for a static pressure in Pa."""
    return 44_330.77 * (1.0 - (pressure_pa / sea_level_pa) ** 0.190263)
