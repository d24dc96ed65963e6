"""Geodetic <-> NED about home (exact WGS-84, checked against pymap3d) and ENU/FLU conversions."""

from __future__ import annotations

import math

import numpy as np
import pymap3d
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sim.geo import (
    CMAC_HOME,
    DEFAULT_HOME,
    GeoPoint,
    LocalTangentFrame,
    enu_to_ned,
    flu_to_frd,
    frd_to_flu,
    geodetic_to_ned,
    ned_to_enu,
    ned_to_geodetic,
    parse_home,
    quat_enu_flu_to_ned_frd,
    quat_ned_frd_to_enu_flu,
    quat_to_dcm,
)

offsets = st.floats(-20_000.0, 20_000.0, allow_nan=False)
homes = st.builds(
    GeoPoint,
    st.floats(-85.0, 85.0),
    st.floats(-180.0, 180.0),
    st.floats(-400.0, 5000.0),
)


@settings(max_examples=200, deadline=None)
@given(home=homes, n=offsets, e=offsets, d=st.floats(-5000.0, 400.0))
def test_ned_geodetic_round_trip_and_agrees_with_pymap3d(home, n, e, d):
    frame = LocalTangentFrame(home)
    point = frame.ned_to_geodetic(np.array([n, e, d]))
    ref = pymap3d.ned2geodetic(n, e, d, home.lat_deg, home.lon_deg, home.alt_amsl_m)
    assert point.lat_deg == pytest.approx(ref[0], abs=1e-9)
    assert (
        point.lon_deg == pytest.approx(ref[1], abs=1e-9)
        or abs(abs(point.lon_deg - ref[1]) - 360) < 1e-9
    )
    assert point.alt_amsl_m == pytest.approx(ref[2], abs=1e-4)
    back = frame.geodetic_to_ned(point)
    assert back == pytest.approx([n, e, d], abs=1e-4)


def test_one_degree_of_latitude_is_about_111_km_at_home():
    p = GeoPoint(DEFAULT_HOME.lat_deg + 1.0, DEFAULT_HOME.lon_deg, DEFAULT_HOME.alt_amsl_m)
    ned = geodetic_to_ned(p, DEFAULT_HOME)
    assert ned[0] == pytest.approx(110_950.0, rel=2e-3)  # meridian arc at 35.4 deg S
    assert abs(ned[1]) < 1.0


def test_up_is_minus_down_and_home_maps_to_origin():
    g = ned_to_geodetic(np.array([0.0, 0.0, -100.0]), DEFAULT_HOME)
    assert g.alt_amsl_m == pytest.approx(CMAC_HOME[2] + 100.0, abs=1e-6)
    assert g.lat_deg == pytest.approx(CMAC_HOME[0], abs=1e-10)
    assert geodetic_to_ned(DEFAULT_HOME, DEFAULT_HOME) == pytest.approx([0, 0, 0], abs=1e-6)


def test_parse_home_accepts_lat_lon_alt_and_refuses_nonsense():
    assert parse_home("-35.363261, 149.165230, 584") == DEFAULT_HOME
    for bad in ("1,2", "a,b,c", "91,0,0", "0,181,0", "0,0,nan", "0,0,99999"):
        with pytest.raises(ValueError):
            parse_home(bad)


def test_vector_frame_swaps_round_trip():
    v = np.array([1.0, 2.0, 3.0])
    assert ned_to_enu(v) == pytest.approx([2.0, 1.0, -3.0])
    assert enu_to_ned(ned_to_enu(v)) == pytest.approx(v)
    assert frd_to_flu(v) == pytest.approx([1.0, -2.0, -3.0])
    assert flu_to_frd(frd_to_flu(v)) == pytest.approx(v)


unit_quats = (
    st.lists(st.floats(-1.0, 1.0), min_size=4, max_size=4)
    .filter(lambda q: np.linalg.norm(q) > 0.1)
    .map(lambda q: np.array(q) / np.linalg.norm(q))
)


@given(q=unit_quats, v=st.lists(st.floats(-10.0, 10.0), min_size=3, max_size=3))
def test_attitude_conversion_to_enu_flu_rotates_vectors_consistently(q, v):
    v_flu = np.array(v)
    q_enu = quat_ned_frd_to_enu_flu(q)
    direct = quat_to_dcm(q_enu) @ v_flu
    via_ned = ned_to_enu(quat_to_dcm(q) @ flu_to_frd(v_flu))
    assert direct == pytest.approx(via_ned, abs=1e-9)
    back = quat_enu_flu_to_ned_frd(q_enu)
    assert min(np.abs(back - q).max(), np.abs(back + q).max()) < 1e-12


def test_level_north_facing_vehicle_faces_north_in_enu():
    q = quat_ned_frd_to_enu_flu(np.array([1.0, 0.0, 0.0, 0.0]))
    # FLU->ENU for nose north: a +90 deg yaw about up
    assert q == pytest.approx([math.sqrt(0.5), 0.0, 0.0, math.sqrt(0.5)], abs=1e-12)
