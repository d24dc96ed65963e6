"""Home as ArduCopter keeps it: from the first good EKF position while disarmed, following the
vehicle until arming, re-set at arming, and left alone once DO_SET_HOME placed it."""

from __future__ import annotations

import dataclasses

from fcu.core import Autopilot, ParameterStore
from fcu.core.commands import CommandResult
from tests.unit.fcu.conftest import ALT0, LAT0, LON0, standing_frame
from tests.unit.fcu.test_link_gcs import Fcu

READY_FRAMES = 4_000  # 10 s at 400 Hz: attitude and position estimates converged
M_PER_DEG_LAT = 111_320.0


def _carried_north(i: int, i0: int, speed_m_s: float):
    """Standing frame i, but GPS says the vehicle is carried north at `speed_m_s` since i0."""
    f = standing_frame(i)
    if f.gps is None:
        return f
    north_m = max(0, i - i0) * 0.0025 * speed_m_s
    gps = dataclasses.replace(f.gps, lat_deg=LAT0 + north_m / M_PER_DEG_LAT,
                              vel_ned_m_s=(speed_m_s, 0.0, 0.0))  # fmt: skip
    return dataclasses.replace(f, gps=gps)


def _run(ap: Autopilot, start: int, n: int, **kw) -> int:
    for i in range(start, start + n):
        ap.step(standing_frame(i, **kw))
    return start + n


def test_home_is_set_before_arming_at_the_first_good_position():
    ap = Autopilot(ParameterStore())
    i = _run(ap, 0, READY_FRAMES, gps=False)
    assert ap.status.home is None  # no position estimate: no home
    _run(ap, i, READY_FRAMES)
    nav = ap.estimator.state
    assert nav.health.horiz_pos_ok and not ap.armed
    home = ap.status.home
    assert home is not None and home.pos_ned_m is not None
    assert abs(home.lat_deg - LAT0) < 1e-5 and abs(home.lon_deg - LON0) < 1e-5
    assert abs(home.alt_amsl_m - nav.alt_amsl_m) < 0.6
    assert ap.ctx.home_ned_m == home.pos_ned_m


def test_disarmed_home_follows_the_vehicle_and_arming_resets_it():
    ap = Autopilot(ParameterStore())
    i = _run(ap, 0, READY_FRAMES)
    first = ap.status.home
    assert first is not None
    i0 = i
    for k in range(i0, i0 + READY_FRAMES):  # carried 10 m north, disarmed
        ap.step(_carried_north(k, i0, 1.0))
    i += READY_FRAMES
    moved = ap.status.home
    assert 8.0 < moved.pos_ned_m[0] - first.pos_ned_m[0] < 11.0
    assert moved.lat_deg > first.lat_deg + 7.0 / M_PER_DEG_LAT
    assert ap.arm() is CommandResult.ACCEPTED
    nav = ap.estimator.state
    at_arming = ap.status.home
    assert at_arming.alt_amsl_m == nav.alt_amsl_m and at_arming.lat_deg == nav.lat_deg
    for k in range(i, i + 800):  # carried on while armed
        ap.step(_carried_north(k, i0, 1.0))
    assert ap.status.home == at_arming  # armed: home stays where it was at arming


def test_do_set_home_is_kept_while_disarmed_and_at_arming():
    ap = Autopilot(ParameterStore())
    i = _run(ap, 0, READY_FRAMES)
    lat, lon = LAT0 + 1e-3, LON0 - 1e-3
    assert ap.set_home(lat, lon, ALT0 + 20.0) is CommandResult.ACCEPTED
    i = _run(ap, i, 800)
    assert ap.status.home.lat_deg == lat
    assert ap.arm() is CommandResult.ACCEPTED
    home = ap.status.home
    assert (home.lat_deg, home.lon_deg, home.alt_amsl_m) == (lat, lon, ALT0 + 20.0)


def test_home_position_is_broadcast_before_arming(tmp_path):
    fcu = Fcu(tmp_path)
    try:
        fcu.run_s(3.0)
        assert not fcu.ap.armed
        homes = fcu.of_type("HOME_POSITION")
        assert homes, "no HOME_POSITION before arming"
        assert abs(homes[-1].latitude - LAT0 * 1e7) < 100
        assert abs(homes[-1].longitude - LON0 * 1e7) < 100
    finally:
        fcu.close()
