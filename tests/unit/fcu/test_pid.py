"""Pid: AC_PID semantics (NaN ignored, D on measurement filtered in Hz, integrator limits)."""

import math

import pytest

from fcu.core.control.pid import Pid, lowpass_alpha


def test_nan_inputs_return_last_output_and_leave_state_untouched():
    pid = Pid(2.0, 1.0, 0.0)
    out = pid.update(1.0, 0.0, 0.01)
    i_before = pid.integrator
    assert pid.update(math.nan, 0.0, 0.01) == out
    assert pid.update(1.0, math.inf, 0.01) == out
    assert pid.update(1.0, 0.0, math.nan) == out
    assert pid.integrator == i_before


def test_proportional_and_integral_terms_add_up():
    pid = Pid(2.0, 0.5, 0.0)
    for _ in range(100):
        out = pid.update(1.0, 0.0, 0.01)
    # P = 2*1, I = 0.5 * 1 * (100 * 0.01)
    assert out == pytest.approx(2.0 + 0.5, rel=1e-9)


def test_derivative_acts_on_measurement_so_setpoint_steps_do_not_kick():
    pid = Pid(0.0, 0.0, 1.0)
    pid.update(0.0, 0.0, 0.01)
    assert pid.update(10.0, 0.0, 0.01) == 0.0  # target jump, measurement still
    out = pid.update(10.0, 0.1, 0.01)  # measurement rising at 10/s
    assert out == pytest.approx(-10.0)


def test_derivative_low_pass_attenuates_by_the_first_order_factor():
    pid = Pid(0.0, 0.0, 1.0, filt_d_hz=10.0)
    pid.update(0.0, 0.0, 0.0025)
    out = pid.update(0.0, 0.01, 0.0025)  # raw derivative -4.0
    assert out == pytest.approx(-4.0 * lowpass_alpha(10.0, 0.0025))
    assert abs(out) < 0.6  # 10 Hz at 400 Hz passes ~14 % in one step


def test_integrator_is_clamped_to_imax():
    pid = Pid(0.0, 10.0, 0.0, imax=0.3)
    for _ in range(1000):
        pid.update(1.0, 0.0, 0.01)
    assert pid.integrator == pytest.approx(0.3)


def test_integrator_only_shrinks_while_saturated():
    pid = Pid(0.0, 1.0, 0.0)
    for _ in range(50):
        pid.update(1.0, 0.0, 0.01)
    held = pid.integrator
    assert held == pytest.approx(0.5)
    for _ in range(50):
        pid.update(1.0, 0.0, 0.01, saturated=True)  # would grow: refused
    assert pid.integrator == pytest.approx(held)
    for _ in range(10):
        pid.update(-1.0, 0.0, 0.01, saturated=True)  # shrinking: allowed
    assert pid.integrator == pytest.approx(held - 0.1)


def test_feed_forward_scales_the_target():
    pid = Pid(0.0, 0.0, 0.0, ff=0.5)
    assert pid.update(4.0, 3.9, 0.01) == pytest.approx(2.0)


def test_reset_clears_integrator_and_history():
    pid = Pid(1.0, 1.0, 1.0)
    for _ in range(10):
        pid.update(1.0, 0.0, 0.01)
    pid.reset()
    assert pid.integrator == 0.0
    assert pid.update(0.0, 0.0, 0.01) == 0.0
    s = pid.status()
    assert (s.p, s.i, s.d) == (0.0, 0.0, 0.0)


def test_changing_a_filter_cutoff_takes_effect_at_the_next_update():
    pid = Pid(0.0, 0.0, 1.0, filt_d_hz=10.0)
    pid.update(0.0, 0.0, 0.0025)
    pid.update(0.0, 0.0, 0.0025)  # blend factors cached for this dt
    pid.filt_d_hz = 0.0  # filter off: the raw derivative passes
    assert pid.update(0.0, 0.01, 0.0025) == pytest.approx(-4.0)


def test_lowering_imax_reclamps_the_integrator():
    pid = Pid(0.0, 10.0, 0.0, imax=1.0)
    for _ in range(100):
        pid.update(1.0, 0.0, 0.01)
    assert pid.integrator == pytest.approx(1.0)
    pid.set_gains(0.0, 10.0, 0.0, imax=0.25)
    assert pid.integrator == pytest.approx(0.25)
