"""Geofence: maximum altitude, circle around home, inclusion/exclusion polygons and circles.

Pure geometry plus breach bookkeeping (ArduPilot AC_Fence): the vehicle breaches a fence type
when it is above FENCE_ALT_MAX (height above home), farther than FENCE_RADIUS from home, outside
any inclusion zone or inside any exclusion zone of the fence plan. `FenceMonitor.update` returns
the newly breached types once; the Autopilot carries out FENCE_ACTION. Positions are NE metres
from the EKF origin; zones are converted from the plan's lat/lon once per plan and origin.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from enum import IntEnum, IntFlag

from fcu.core.estimator.geodesy import lla_to_ne_m
from fcu.core.mission import Cmd, MissionItem

NE = tuple[float, float]


class FenceType(IntFlag):
    """FENCE_TYPE bits."""

    ALT_MAX = 1
    CIRCLE = 2
    POLYGON = 4
    ALT_MIN = 8


class BreachType(IntEnum):
    """FENCE_BREACH (FENCE_STATUS.breach_type)."""

    NONE = 0
    MINALT = 1
    MAXALT = 2
    BOUNDARY = 3


class FenceAction(IntEnum):
    """FENCE_ACTION."""

    REPORT_ONLY = 0
    RTL_OR_LAND = 1
    LAND = 2
    SMART_RTL_OR_RTL = 3
    BRAKE_OR_LAND = 4
    SMART_RTL_OR_LAND = 5


@dataclass(frozen=True, slots=True)
class FenceZones:
    """The fence plan in NE metres from the origin."""

    inclusion_polygons: tuple[tuple[NE, ...], ...] = ()
    exclusion_polygons: tuple[tuple[NE, ...], ...] = ()
    inclusion_circles: tuple[tuple[NE, float], ...] = ()
    exclusion_circles: tuple[tuple[NE, float], ...] = ()
    return_point: tuple[float, float, float] | None = None  # lat, lon, alt

    @property
    def empty(self) -> bool:
        return not (
            self.inclusion_polygons or self.exclusion_polygons or self.inclusion_circles
            or self.exclusion_circles
        )  # fmt: skip


def zones_from_plan(items: Sequence[MissionItem], origin_lat_deg: float,
                    origin_lon_deg: float) -> FenceZones:  # fmt: skip
    """Group a validated fence plan into polygons and circles around the origin."""
    inc_p: list[tuple[NE, ...]] = []
    exc_p: list[tuple[NE, ...]] = []
    inc_c: list[tuple[NE, float]] = []
    exc_c: list[tuple[NE, float]] = []
    ret = None
    i = 0
    while i < len(items):
        it = items[i]
        if it.command in (Cmd.NAV_FENCE_POLYGON_VERTEX_INCLUSION,
                          Cmd.NAV_FENCE_POLYGON_VERTEX_EXCLUSION):  # fmt: skip
            n = max(1, int(it.p1))
            poly = tuple(
                lla_to_ne_m(v.x, v.y, origin_lat_deg, origin_lon_deg) for v in items[i : i + n]
            )
            (inc_p if it.command == Cmd.NAV_FENCE_POLYGON_VERTEX_INCLUSION else exc_p).append(poly)
            i += n
            continue
        if it.command in (Cmd.NAV_FENCE_CIRCLE_INCLUSION, Cmd.NAV_FENCE_CIRCLE_EXCLUSION):
            centre = lla_to_ne_m(it.x, it.y, origin_lat_deg, origin_lon_deg)
            (inc_c if it.command == Cmd.NAV_FENCE_CIRCLE_INCLUSION else exc_c).append(
                (centre, float(it.p1))
            )
        elif it.command == Cmd.NAV_FENCE_RETURN_POINT:
            ret = (it.x, it.y, it.z)
        i += 1
    return FenceZones(tuple(inc_p), tuple(exc_p), tuple(inc_c), tuple(exc_c), ret)


def point_in_polygon(p: NE, polygon: Sequence[NE]) -> bool:
    """Even-odd ray casting (edges on the boundary count as inside for one side only)."""
    x, y = p
    inside = False
    n = len(polygon)
    j = n - 1
    for i in range(n):
        xi, yi = polygon[i]
        xj, yj = polygon[j]
        if (yi > y) != (yj > y):
            x_cross = xi + (y - yi) * (xj - xi) / (yj - yi)
            if x < x_cross:
                inside = not inside
        j = i
    return inside


def zones_breached(p: NE, zones: FenceZones) -> bool:
    """Outside any inclusion zone or inside any exclusion zone (AC_PolyFence_loader::breached)."""
    for poly in zones.inclusion_polygons:
        if not point_in_polygon(p, poly):
            return True
    for poly in zones.exclusion_polygons:
        if point_in_polygon(p, poly):
            return True
    for centre, r in zones.inclusion_circles:
        if math.dist(p, centre) > r:
            return True
    return any(math.dist(p, centre) < r for centre, r in zones.exclusion_circles)


@dataclass(frozen=True, slots=True)
class FenceLimits:
    """FENCE_* parameters in SI."""

    enabled: bool
    types: int
    action: int
    alt_max_m: float
    radius_m: float
    alt_min_m: float = -10.0


class FenceMonitor:
    """Breach state: which types are breached now, how often, since when (sim time)."""

    def __init__(self) -> None:
        self.breaches = FenceType(0)
        self.breach_count = 0
        self.breach_time_us = 0
        self.last_breach_type = BreachType.NONE

    def check(self, limits: FenceLimits, pos_ne_m: NE, height_m: float, home_ne_m: NE | None,
              zones: FenceZones) -> FenceType:  # fmt: skip
        """Fence types breached at this position (no bookkeeping)."""
        if not limits.enabled:
            return FenceType(0)
        out = FenceType(0)
        types = FenceType(limits.types & 15)
        if FenceType.ALT_MAX in types and height_m > limits.alt_max_m:
            out |= FenceType.ALT_MAX
        if (
            FenceType.CIRCLE in types and home_ne_m is not None
            and math.dist(pos_ne_m, home_ne_m) > limits.radius_m
        ):  # fmt: skip
            out |= FenceType.CIRCLE
        if FenceType.POLYGON in types and not zones.empty and zones_breached(pos_ne_m, zones):
            out |= FenceType.POLYGON
        return out

    def update(self, time_us: int, breached: FenceType) -> FenceType:
        """Record this cycle's breaches; returns the types that were not breached before."""
        new = breached & ~self.breaches
        self.breaches = breached
        if new:
            self.breach_count += 1
            self.breach_time_us = time_us
            self.last_breach_type = (
                BreachType.MAXALT if FenceType.ALT_MAX in new
                else BreachType.MINALT if FenceType.ALT_MIN in new
                else BreachType.BOUNDARY
            )  # fmt: skip
        return new

    @staticmethod
    def describe(types: FenceType) -> str:
        names = []
        if FenceType.ALT_MAX in types:
            names.append("maximum altitude")
        if FenceType.CIRCLE in types:
            names.append("circle")
        if FenceType.POLYGON in types:
            names.append("polygon")
        if FenceType.ALT_MIN in types:
            names.append("minimum altitude")
        return ", ".join(names) or "none"
