"""Rally points: where RTL goes when one is closer than home (ArduPilot AP_Rally).

The best return point is the closest rally point, or home when RALLY_INCL_HOME is set and home
is closer, or when the closest rally point is farther than RALLY_LIMIT_KM (0 = no limit).
Rally altitudes are relative to home (the frame QGC and MAVProxy use for rally items); AMSL
items are converted. Result in NED metres from the EKF origin.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from fcu.core.estimator.geodesy import lla_to_ne_m
from fcu.core.geometry import Vec3
from fcu.core.mission import Frame, MissionItem


def rally_points_ned(items: Sequence[MissionItem], origin: tuple[float, float, float],
                     home_d_m: float) -> list[Vec3]:  # fmt: skip
    """Rally items as NED points (m from the origin)."""
    lat0, lon0, alt0 = origin
    out: list[Vec3] = []
    for it in items:
        n, e = lla_to_ne_m(it.x, it.y, lat0, lon0)
        d = alt0 - it.z if it.frame in (Frame.GLOBAL, Frame.GLOBAL_INT) else home_d_m - it.z
        out.append((n, e, d))
    return out


def best_return_point(pos_ned_m: Vec3, home_ned_m: Vec3, rally_ned_m: Sequence[Vec3], *,
                      include_home: bool, limit_km: float) -> tuple[Vec3, bool]:  # fmt: skip
    """(point, is_rally): where RTL should return to."""
    if not rally_ned_m:
        return home_ned_m, False

    def dist(p: Vec3) -> float:
        return math.hypot(p[0] - pos_ned_m[0], p[1] - pos_ned_m[1])

    best = min(rally_ned_m, key=dist)
    d_best = dist(best)
    d_home = dist(home_ned_m)
    if include_home and d_home < d_best:
        return home_ned_m, False
    if limit_km > 0.0 and d_best > limit_km * 1000.0 and d_home < d_best:
        return home_ned_m, False
    return best, True
