"""Estimator: alignment, health progression, origin from first good fix, truth mode, filters."""

import math

import pytest

from fcu.core.estimator import Estimator, EstimatorConfig
from fcu.core.estimator.attitude import AttitudeFilter
from fcu.core.estimator.position import PositionFilter
from fcu.core.geometry import quat_from_euler, quat_rotate_inverse, quat_to_euler
from fcu.core.sensors import ImuSample, SensorFrame, TruthSample


def test_nothing_is_healthy_before_data_and_all_is_after_settling(frames):
    est = Estimator(EstimatorConfig())
    first = est.update(frames(0, gps=False), 0.0025)
    assert not first.health.attitude_ok and not first.health.horiz_pos_ok
    for i in range(1, 800):
        nav = est.update(frames(i), 0.0025)
    h = nav.health
    assert h.attitude_ok and h.vert_ok and h.gps_ok and h.mag_ok and h.horiz_pos_ok
    assert nav.origin_set
    assert nav.lat_deg == pytest.approx(-35.363261, abs=1e-6)
    assert abs(nav.pos_ned_m[2]) < 0.05


def test_bad_gps_fix_never_sets_the_origin(frames):
    est = Estimator(EstimatorConfig())
    for i in range(800):
        nav = est.update(frames(i, fix_type=2), 0.0025)
    assert not nav.origin_set and not nav.health.horiz_pos_ok and not nav.health.gps_ok
    assert nav.health.attitude_ok and math.isnan(nav.lat_deg)


def test_heading_aligns_to_the_compass_with_declination():
    f = AttitudeFilter(0.2, 0.2, 0.01, declination_rad=math.radians(10.0))
    yaw_true = math.radians(40.0)
    q_true = quat_from_euler(0.0, 0.0, yaw_true)
    # field pointing to magnetic north, which is 10 deg east of true north
    dec = math.radians(10.0)
    field_ned = (0.25 * math.cos(dec), 0.25 * math.sin(dec), 0.4)
    m_b = quat_rotate_inverse(q_true, field_ned)
    a_b = quat_rotate_inverse(q_true, (0.0, 0.0, -9.80665))
    for _ in range(400):
        q = f.update((0.0, 0.0, 0.0), a_b, m_b, 0.0025)
    assert quat_to_euler(q)[2] == pytest.approx(yaw_true, abs=1e-3)


def test_gyro_bias_is_learned():
    f = AttitudeFilter(0.5, 0.5, 0.05)
    bias = (0.01, -0.02, 0.005)
    for _ in range(400 * 60):
        f.update(bias, (0.0, 0.0, -9.80665), (0.25, 0.0, 0.4), 0.0025)
    assert f.gyro_bias_frd_rad_s == pytest.approx(bias, abs=2e-3)
    r, p, _ = quat_to_euler(f.q_wxyz)
    assert abs(r) < 0.01 and abs(p) < 0.01


def test_delayed_position_fix_is_compared_with_the_past_state():
    pf = PositionFilter(0.35, 0.003)
    for ax in pf.axes:
        ax.reset(0.0, 1.0, pos_var=1.0, vel_var=0.1, time_us=0)
    t = 0
    for _ in range(400):  # 1 s at 1 m/s along every axis, no accel
        t += 2500
        pf.predict(t, (0.0, 0.0, 0.0), 0.0025)
    p_before = pf.axes[0].p
    # a fix saying "you were at 0.8 m at t - 0.2 s" agrees with the history: no correction
    pf.fuse(0, 0, 0.8, 0.25, time_us=t, measured_at_us=t - 200_000)
    assert pf.axes[0].p == pytest.approx(p_before, abs=1e-3)
    # the same fix treated as current would pull the estimate back
    pf.fuse(1, 0, 0.8, 0.25, time_us=t)
    assert pf.axes[1].p < p_before - 0.05


def test_truth_mode_reports_the_simulator_state():
    est = Estimator(EstimatorConfig(use_truth=True))
    q = quat_from_euler(0.1, 0.2, 0.3)
    truth = TruthSample(1000, q, (0.1, 0.0, 0.0), -35.0, 149.0, 600.0, (1.0, 2.0, 3.0),
                        (0.0, 0.0, -9.80665))  # fmt: skip
    frame = SensorFrame(1000, ImuSample(1000, (0.0, 0.0, -9.8), (0.0, 0.0, 0.0)), truth=truth)
    nav = est.update(frame, 0.0025)
    assert nav.health.horiz_pos_ok and nav.vel_ned_m_s == (1.0, 2.0, 3.0)
    assert nav.euler_rad == pytest.approx((0.1, 0.2, 0.3))
    assert nav.pos_ned_m == pytest.approx((0.0, 0.0, 0.0))
