"""AttitudeController: quaternion error -> rates, yaw decoupled, sqrt limits."""

import math

import pytest

from fcu.core.control.attitude import AttitudeController, AttitudeGains, sqrt_controller
from fcu.core.geometry import quat_from_euler, quat_multiply

GAINS = AttitudeGains(6.0, 6.0, 3.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


def test_small_roll_error_gives_proportional_roll_rate():
    ctl = AttitudeController(GAINS)
    rate = ctl.update(quat_from_euler(0, 0, 0), quat_from_euler(0.05, 0, 0))
    assert rate[0] == pytest.approx(6.0 * 0.05, rel=1e-3)
    assert abs(rate[1]) < 1e-9 and abs(rate[2]) < 1e-9


def test_pure_yaw_error_produces_no_roll_or_pitch_rate():
    ctl = AttitudeController(GAINS)
    q = quat_from_euler(0.1, -0.05, 0.0)
    # same thrust axis, rotated 2.5 rad about body z: only a yaw rate may come out
    q_sp = quat_multiply(q, (math.cos(1.25), 0.0, 0.0, math.sin(1.25)))
    r, p, y = ctl.update(q, q_sp)
    assert abs(r) < 1e-9 and abs(p) < 1e-9
    assert y == pytest.approx(3.0 * 2.5, rel=1e-6)


def test_tilt_error_is_corrected_at_full_gain_despite_a_large_yaw_error():
    ctl = AttitudeController(GAINS)
    q = quat_from_euler(0.0, 0.0, 0.0)
    q_sp = quat_from_euler(0.05, 0.0, 3.0)
    r, p, _ = ctl.update(q, q_sp)
    # the thrust axis error is 0.05 rad whatever the yaw: roll/pitch rate magnitude 6 * 0.05
    assert math.hypot(r, p) == pytest.approx(6.0 * 0.05, rel=0.02)


def test_yaw_rate_feed_forward_is_added():
    ctl = AttitudeController(GAINS)
    q = quat_from_euler(0, 0, 0.3)
    assert ctl.update(q, q, 1.0)[2] == pytest.approx(1.0)


def test_rate_limits_clamp_each_axis():
    g = AttitudeGains(6.0, 6.0, 3.0, 0.0, 0.0, 0.0, 1.0, 1.0, 0.5)
    rate = AttitudeController(g).update(quat_from_euler(0, 0, 0), quat_from_euler(1.0, -1.0, 1.0))
    assert abs(rate[0]) <= 1.0 + 1e-12 and abs(rate[1]) <= 1.0 + 1e-12 and abs(rate[2]) <= 0.5


def test_sqrt_controller_is_linear_near_zero_and_stoppable_far_away():
    assert sqrt_controller(0.01, 6.0, 20.0) == pytest.approx(0.06)
    far = sqrt_controller(1.0, 6.0, 20.0)
    assert far < 6.0 and far == pytest.approx(math.sqrt(2 * 20.0 * (1.0 - 0.5 * 20.0 / 36.0)))
    assert sqrt_controller(-1.0, 6.0, 20.0) == pytest.approx(-far)
