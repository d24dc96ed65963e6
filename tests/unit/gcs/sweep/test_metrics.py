"""Metric functions on synthetic arrays with known answers."""

import math

import numpy as np
import pytest

from gcs.sweep import metrics as M


def test_tracking_rms_skips_rows_without_a_target():
    pos = np.array([[0.0, 0.0, 0.0], [3.0, 0.0, -4.0], [0.0, 0.0, 2.0]])
    tgt = np.array([[math.nan] * 3, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    rms_3d, rms_v = M.tracking_rms_m(pos, tgt)
    assert rms_3d == pytest.approx(math.sqrt((25.0 + 4.0) / 2.0))
    assert rms_v == pytest.approx(math.sqrt((16.0 + 4.0) / 2.0))
    assert all(math.isnan(v) for v in M.tracking_rms_m(pos, np.full((3, 3), math.nan)))


def test_overshoot_of_a_damped_step_matches_the_closed_form():
    # second-order step, zeta = 0.5: peak overshoot exp(-pi zeta / sqrt(1 - zeta^2)) = 16.3 %
    zeta, wn = 0.5, 4.0
    t = np.arange(0.0, 10.0, 1e-4)
    wd = wn * math.sqrt(1 - zeta**2)
    phi = math.acos(zeta)
    y = 1 - np.exp(-zeta * wn * t) * np.sin(wd * t + phi) / math.sqrt(1 - zeta**2)
    expected = 100.0 * math.exp(-math.pi * zeta / math.sqrt(1 - zeta**2))
    assert M.overshoot_pct(2.0 + 3.0 * y, 2.0, 5.0) == pytest.approx(expected, rel=1e-4)
    # a downward step measures overshoot below the target
    assert M.overshoot_pct(-3.0 * y, 0.0, -3.0) == pytest.approx(expected, rel=1e-4)
    assert M.overshoot_pct(np.linspace(0.0, 1.0, 50), 0.0, 1.0) == 0.0
    assert math.isnan(M.overshoot_pct(y, 1.0, 1.0))


def test_settling_time_of_a_first_order_step_is_tau_ln_50():
    tau = 0.5
    t = np.arange(0.0, 6.0, 1e-4) + 1.0  # step at t0 = 1 s
    y = 1 - np.exp(-(t - 1.0) / tau)
    ts = M.settling_time_s(t, y, 0.0, 1.0, 1.0, band_frac=0.02)
    assert ts == pytest.approx(tau * math.log(50.0), abs=2e-4)
    # the absolute floor widens the band: |e| <= 0.1 -> tau ln 10
    ts_floor = M.settling_time_s(t, y, 0.0, 1.0, 1.0, band_frac=0.02, band_min=0.1)
    assert ts_floor == pytest.approx(tau * math.log(10.0), abs=2e-4)
    assert math.isnan(M.settling_time_s(t[:100], y[:100], 0.0, 1.0, 1.0))  # not settled yet


def test_settling_time_counts_the_last_exit_from_the_band():
    t = np.arange(10) * 1.0
    y = np.array([0.0, 0.5, 1.0, 1.0, 1.5, 1.0, 1.0, 1.0, 1.0, 1.0])
    assert M.settling_time_s(t, y, 0.0, 1.0, 0.0) == 5.0


def test_energy_is_the_trapezoid_of_power():
    t = np.linspace(0.0, 2.0, 201)
    p = 100.0 + 50.0 * t  # W
    assert M.energy_j(t, p) == pytest.approx(100.0 * 2.0 + 25.0 * 4.0)
    assert M.energy_j(t[:1], p[:1]) == 0.0


def test_tilt_of_rotations_about_x_y_and_z():
    def q(axis, angle_deg):
        h = math.radians(angle_deg) / 2
        return [math.cos(h)] + [math.sin(h) * a for a in axis]

    qs = np.array([q((1, 0, 0), 30.0), q((0, 1, 0), -75.0), q((0, 0, 1), 120.0)])
    assert M.tilt_deg(qs) == pytest.approx([30.0, 75.0, 0.0], abs=1e-9)
    assert M.yaw_rad(qs)[2] == pytest.approx(math.radians(120.0))


def test_impact_speed_is_taken_at_touchdown_only():
    vel = np.array([[0, 0, 0], [0, 0, -2.0], [0, 0, 4.0], [3.0, 0, 4.0], [0, 0, 0]])
    ground = np.array([True, False, False, False, True])
    assert M.impact_speed_m_s(vel, ground) == pytest.approx(5.0)
    assert M.impact_speed_m_s(vel, np.ones(5, dtype=bool)) == 0.0
    assert M.max_speed_m_s(vel) == pytest.approx(5.0)


def test_crash_reasons_combine():
    kw = {"tilt_limit_deg": 60.0, "impact_limit_m_s": 3.0}
    assert M.crash_reason(10.0, 0.5, 0, **kw) == ""
    assert M.crash_reason(61.0, 0.5, 0, **kw) == "tilt"
    assert M.crash_reason(10.0, 3.5, 1, **kw) == "diverged+impact"


def test_flight_time_and_final_distance():
    t = np.arange(1, 401) * 0.0025
    ground = np.zeros(400, dtype=bool)
    ground[:100] = True
    assert M.flight_time_s(t, ground) == pytest.approx(0.75)
    pos = np.zeros((400, 3))
    pos[-1] = (3.0, 4.0, -5.0)
    tgt = np.zeros((400, 3))
    tgt[:, 2] = -5.0
    assert M.final_distance_m(pos, tgt) == pytest.approx(5.0)


def test_final_value_is_the_mean_of_the_last_tail():
    t = np.arange(10.0)
    y = np.array([0.0] * 7 + [3.0] * 3)
    assert M.final_value(t, y, tail_s=2.0) == 3.0  # samples at t = 7, 8, 9
    assert M.final_value(t, y, tail_s=3.0) == 2.25  # t = 6 .. 9
