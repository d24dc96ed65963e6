"""Magnetic declination from the World Magnetic Model, for COMPASS_AUTODEC.

ArduPilot sets COMPASS_DEC from its declination tables at the first GPS fix; here the same WMM
package the sim's magnetometer uses (`pygeomag`, WMM2025) gives the declination at the EKF
origin, so the fcu's heading matches the sim's field without the harness's help. There is no
date on the HIL link, so the model epoch is fixed (the sim's default `MagConfig.decimal_year`).
"""

from __future__ import annotations

import math

WMM_DECIMAL_YEAR = 2025.5
_CACHE: dict[tuple[float, float, float, float], float] = {}


def declination_rad(lat_deg: float, lon_deg: float, alt_amsl_m: float,
                    decimal_year: float = WMM_DECIMAL_YEAR) -> float:  # fmt: skip
    """Declination (rad, east positive) of WMM2025 at a place; ValueError on bad input."""
    vals = (lat_deg, lon_deg, alt_amsl_m, decimal_year)
    if not all(isinstance(v, int | float) and math.isfinite(v) for v in vals):
        raise ValueError("declination needs finite latitude, longitude, altitude and year")
    if not (-90.0 <= lat_deg <= 90.0 and -180.0 <= lon_deg <= 180.0):
        raise ValueError(f"latitude/longitude out of range: {lat_deg}, {lon_deg}")
    key = (round(lat_deg, 4), round(lon_deg, 4), round(alt_amsl_m, -1), decimal_year)
    cached = _CACHE.get(key)
    if cached is None:
        from pygeomag import GeoMag  # lazy: parsing the coefficients costs milliseconds

        result = GeoMag(coefficients_file="wmm/WMM_2025.COF").calculate(
            glat=lat_deg, glon=lon_deg, alt=alt_amsl_m / 1000.0, time=decimal_year,
            allow_date_outside_lifespan=True,
        )  # fmt: skip
        cached = math.atan2(result.y, result.x)  # east component over north component
        _CACHE[key] = cached
    return cached
