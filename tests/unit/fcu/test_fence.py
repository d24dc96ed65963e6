"""Geofence geometry and breach bookkeeping."""

from fcu.core.estimator.geodesy import ne_m_to_lla
from fcu.core.fence import (
    BreachType,
    FenceLimits,
    FenceMonitor,
    FenceType,
    point_in_polygon,
    zones_breached,
    zones_from_plan,
)
from fcu.core.mission import Cmd, Frame, MissionItem

LAT, LON = -35.363261, 149.165230
SQUARE = ((-50.0, -50.0), (50.0, -50.0), (50.0, 50.0), (-50.0, 50.0))


def test_point_in_polygon_inside_outside_and_concave():
    assert point_in_polygon((0.0, 0.0), SQUARE)
    assert not point_in_polygon((60.0, 0.0), SQUARE)
    ell = ((0, 0), (10, 0), (10, 4), (4, 4), (4, 10), (0, 10))  # an L shape
    assert point_in_polygon((2.0, 8.0), ell)
    assert not point_in_polygon((8.0, 8.0), ell)  # in the notch


def items_for_square(cmd, half_m):
    out = []
    for n, e in ((-half_m, -half_m), (half_m, -half_m), (half_m, half_m), (-half_m, half_m)):
        lat, lon = ne_m_to_lla(n, e, LAT, LON)
        out.append(MissionItem(cmd, Frame.GLOBAL, p1=4.0, x=lat, y=lon))
    return out


def test_zones_from_plan_and_breach_rules():
    plan = items_for_square(Cmd.NAV_FENCE_POLYGON_VERTEX_INCLUSION, 50.0)
    lat, lon = ne_m_to_lla(20.0, 20.0, LAT, LON)
    plan.append(MissionItem(Cmd.NAV_FENCE_CIRCLE_EXCLUSION, Frame.GLOBAL, p1=5.0, x=lat, y=lon))
    zones = zones_from_plan(plan, LAT, LON)
    assert len(zones.inclusion_polygons) == 1 and len(zones.exclusion_circles) == 1
    corner = zones.inclusion_polygons[0][2]
    assert abs(corner[0] - 50.0) < 1e-6 and abs(corner[1] - 50.0) < 1e-6
    assert not zones_breached((0.0, 0.0), zones)
    assert zones_breached((55.0, 0.0), zones)  # outside the inclusion square
    assert zones_breached((21.0, 19.0), zones)  # inside the exclusion circle


def test_monitor_reports_each_new_breach_once_with_type_and_time():
    mon = FenceMonitor()
    limits = FenceLimits(True, 1 | 2, 1, alt_max_m=30.0, radius_m=100.0)
    zones = zones_from_plan([], LAT, LON)
    assert mon.check(limits, (0.0, 0.0), 10.0, (0.0, 0.0), zones) == FenceType(0)
    b = mon.check(limits, (0.0, 0.0), 31.0, (0.0, 0.0), zones)
    assert b == FenceType.ALT_MAX
    assert mon.update(1_000_000, b) == FenceType.ALT_MAX
    assert mon.update(1_040_000, b) == FenceType(0)  # still breached: not new
    assert mon.breach_count == 1 and mon.last_breach_type is BreachType.MAXALT
    both = mon.check(limits, (150.0, 0.0), 31.0, (0.0, 0.0), zones)
    assert mon.update(2_000_000, both) == FenceType.CIRCLE
    assert mon.breach_count == 2 and mon.breach_time_us == 2_000_000
    assert mon.update(3_000_000, FenceType(0)) == FenceType(0) and not mon.breaches


def test_disabled_fence_or_unselected_type_never_breaches():
    mon = FenceMonitor()
    zones = zones_from_plan([], LAT, LON)
    off = FenceLimits(False, 7, 1, 30.0, 100.0)
    assert mon.check(off, (500.0, 0.0), 90.0, (0.0, 0.0), zones) == FenceType(0)
    circle_only = FenceLimits(True, 2, 1, 30.0, 100.0)
    assert mon.check(circle_only, (0.0, 0.0), 90.0, (0.0, 0.0), zones) == FenceType(0)
