"""NED/FRD <-> ENU/FLU conversions round-trip and agree with rotation matrices."""

from __future__ import annotations

import math

import numpy as np
import pytest

from logs import frames


def _random_quat(rng: np.random.Generator) -> tuple[float, ...]:
    q = rng.normal(size=4)
    return tuple(q / np.linalg.norm(q))


def test_vector_conversions_round_trip_and_map_axes():
    assert frames.ned_to_enu((1.0, 2.0, 3.0)) == (2.0, 1.0, -3.0)
    assert frames.frd_to_flu((1.0, 2.0, 3.0)) == (1.0, -2.0, -3.0)
    rng = np.random.default_rng(3)
    for v in rng.normal(size=(50, 3)):
        assert frames.enu_to_ned(frames.ned_to_enu(v)) == pytest.approx(tuple(v))
        assert frames.flu_to_frd(frames.frd_to_flu(v)) == pytest.approx(tuple(v))


def test_quaternion_conversion_rotates_flu_vectors_to_the_same_enu_direction():
    rng = np.random.default_rng(4)
    for _ in range(50):
        q = _random_quat(rng)
        v_frd = tuple(rng.normal(size=3))
        v_ned = frames.rotate(q, v_frd)
        q_enu = frames.quat_ned_frd_to_enu_flu(q)
        v_enu = frames.rotate(q_enu, frames.frd_to_flu(v_frd))
        assert v_enu == pytest.approx(frames.ned_to_enu(v_ned), abs=1e-12)
        assert frames.quat_enu_flu_to_ned_frd(q_enu) == pytest.approx(q, abs=1e-12)


def test_level_north_facing_vehicle_faces_y_in_enu():
    q_enu = frames.quat_ned_frd_to_enu_flu((1.0, 0.0, 0.0, 0.0))
    nose = frames.rotate(q_enu, (1.0, 0.0, 0.0))
    up = frames.rotate(q_enu, (0.0, 0.0, 1.0))
    assert nose == pytest.approx((0.0, 1.0, 0.0), abs=1e-12)
    assert up == pytest.approx((0.0, 0.0, 1.0), abs=1e-12)


def test_geodetic_offset_moves_north_and_up():
    lat, lon, alt = frames.ned_to_geodetic((111.32, 0.0, -10.0), 0.0, 0.0, 100.0)
    assert lat == pytest.approx(0.001, rel=1e-3) and lon == 0.0 and alt == 110.0
    assert math.isfinite(frames.ned_to_geodetic((0, 1000, 0), 60.0, 10.0, 0)[1])


def test_bad_inputs_are_rejected_with_a_message():
    with pytest.raises(ValueError, match="3 components"):
        frames.ned_to_enu((1.0, 2.0))
    with pytest.raises(ValueError, match="not a valid rotation"):
        frames.quat_ned_frd_to_enu_flu((0.0, 0.0, 0.0, 0.0))
