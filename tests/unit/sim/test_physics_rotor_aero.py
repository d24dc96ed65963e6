"""Rotor inflow and loads: eq. 15 and 25-29, the blade-element correction, ground effect."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

from sim.physics import EnvironmentConfig, build_params, load_airframe
from sim.physics import layout as L
from sim.physics.environment import WindConfig
from sim.physics.rotor_aero import (
    _solve_descent_vh,
    _solve_thrust,
    _solve_thrust_general,
    _thrust_residual,
    axial_induced_ratio,
    axial_induced_slope,
    glauert_induced_ratio,
    ground_effect_gain,
    induced_velocity_ratio,
    rotor_constants,
    rotor_loads,
    vrs_polynomial_ratio,
    windmill_ratio,
)


def _params(name="kisilowski2020", **env):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        af = load_airframe(name)
    return af, build_params(af, EnvironmentConfig(**env), WindConfig())


def test_climb_at_x_1_gives_0_618_vh():
    assert induced_velocity_ratio(1.0, 0.0) == pytest.approx((math.sqrt(5) - 1) / 2, abs=1e-12)
    assert induced_velocity_ratio(1.0, 0.0) == pytest.approx(0.618, abs=5e-4)


def test_windmill_at_x_minus_2_5_gives_half_vh():
    assert induced_velocity_ratio(-2.5, 0.0) == pytest.approx(0.5, abs=1e-12)


def test_vortex_ring_polynomial_peaks_at_2_09_near_x_minus_1_45():
    xs = np.linspace(-2.0, 0.0, 20001)
    vals = np.array([axial_induced_ratio(x) for x in xs])
    k = int(np.argmax(vals))
    assert vals[k] == pytest.approx(2.09, abs=0.005)
    assert xs[k] == pytest.approx(-1.45, abs=0.03)
    # sign convention: positive along the slipstream, so hover (x = 0) is exactly +1
    assert axial_induced_ratio(0.0) == 1.0
    assert vrs_polynomial_ratio(0.0) == 1.0


def test_vrs_polynomial_jumps_2_6_percent_from_windmill_and_the_blend_closes_it():
    assert vrs_polynomial_ratio(-2.0) / windmill_ratio(-2.0) - 1.0 == pytest.approx(0.026, abs=1e-3)
    xs = np.linspace(-3.0, 1.0, 40001)
    vals = np.array([axial_induced_ratio(x) for x in xs])
    assert np.max(np.abs(np.diff(vals))) < 2e-3  # continuous on a 1e-4 grid
    assert axial_induced_ratio(-2.2) == windmill_ratio(-2.2)
    assert axial_induced_ratio(-2.0) == vrs_polynomial_ratio(-2.0)


def test_induced_ratio_is_continuous_in_forward_descent():
    xs = np.linspace(-3.0, 1.0, 801)
    for mu in (0.0, 0.3, 0.59, 0.8, 1.0, 1.5, 3.0):
        vals = np.array([induced_velocity_ratio(x, mu) for x in xs])
        assert np.all(np.isfinite(vals)) and np.all(vals > 0.0)
        assert np.max(np.abs(np.diff(vals))) < 0.05, mu
    mus = np.linspace(0.0, 3.0, 601)
    for x in (-2.5, -1.45, -0.5, 0.0, 0.5):
        vals = np.array([induced_velocity_ratio(x, mu) for mu in mus])
        assert np.max(np.abs(np.diff(vals))) < 0.05, x


@pytest.mark.parametrize("x,mu", [(0.0, 0.5), (0.3, 2.0), (1.0, 0.1), (-1.0, 1.5), (-3.0, 2.0)])
def test_glauert_solution_satisfies_eq_25(x, mu):
    v = glauert_induced_ratio(x, mu)
    assert v * math.sqrt(mu * mu + (x + v) ** 2) == pytest.approx(1.0, abs=1e-10)


def test_hover_in_still_air_gives_exactly_b_w2_and_d_w2():
    af, p = _params()
    w = 475.0
    t, q, hx, hy, mx, my, v_i, sev = rotor_loads(
        w, 0.0, 0.0, 0.0, 1.225, p, True, 0.0, 100.0, False, 1.25
    )
    assert t == pytest.approx(p[L.P_B] * w * w, rel=1e-15)
    assert q == pytest.approx(p[L.P_D] * w * w, rel=1e-15)
    assert (hx, hy, mx, my, sev) == (0.0, 0.0, 0.0, 0.0, 0.0)
    assert v_i == pytest.approx(math.sqrt(t / (2 * 1.225 * af.rotor.disc_area_m2)), rel=1e-15)


def test_hover_induced_velocity_of_the_paper_rotor_is_14_06_m_s():
    _af, p = _params()
    *_, v_i, _sev = rotor_loads(475.0, 0.0, 0.0, 0.0, 1.225, p, True, 0.0, 100.0, False, 1.25)
    assert v_i == pytest.approx(14.06, abs=0.02)  # MODEL.md: V_h = 14.06 m/s


def test_climb_reduces_thrust_and_forward_flight_increases_it():
    _af, p = _params("x500")
    w = 757.0
    t_hover = rotor_loads(w, 0.0, 0.0, 0.0, 1.225, p, False, 0.0, 100.0, False, 1.25)[0]
    t_climb = rotor_loads(w, 0.0, 0.0, -3.0, 1.225, p, False, 0.0, 100.0, False, 1.25)[0]
    t_fwd = rotor_loads(w, 8.0, 0.0, 0.0, 1.225, p, False, 0.0, 100.0, False, 1.25)[0]
    assert t_climb < 0.97 * t_hover
    assert t_fwd > 1.03 * t_hover  # translational lift


def test_thrust_is_proportional_to_speed_squared_at_steady_state():
    _af, p = _params("x500")
    ts = [
        rotor_loads(w, 0.0, 0.0, 0.0, 1.225, p, False, 0.0, 100.0, False, 1.25)[0]
        for w in (300.0, 600.0, 900.0)
    ]
    assert ts[1] / ts[0] == pytest.approx(4.0, rel=1e-12)
    assert ts[2] / ts[0] == pytest.approx(9.0, rel=1e-12)


def test_hub_force_opposes_inplane_air_velocity_and_scales_with_thrust():
    _af, p = _params("iris")
    t, _q, hx, hy, *_ = rotor_loads(800.0, 5.0, -2.0, 0.0, 1.225, p, False, 0.0, 100.0, False, 1.25)
    assert hx == pytest.approx(-p[L.P_HUB_DRAG] * t * 5.0)
    assert hy == pytest.approx(-p[L.P_HUB_DRAG] * t * -2.0)


def test_vortex_ring_state_reduces_mean_thrust_and_adds_seeded_noise():
    _af, p = _params("x500")
    w = 757.0
    v_h = 14.0  # roughly; descend at ~ -1 V_h along the axis
    base = rotor_loads(w, 0.0, 0.0, 0.0, 1.225, p, True, 0.0, 100.0, False, 1.25)
    v_h = base[6]
    quiet = rotor_loads(w, 0.0, 0.0, v_h, 1.225, p, False, 0.0, 100.0, False, 1.25)
    vrs = rotor_loads(w, 0.0, 0.0, v_h, 1.225, p, True, 0.0, 100.0, False, 1.25)
    noisy = rotor_loads(w, 0.0, 0.0, v_h, 1.225, p, True, 2.0, 100.0, False, 1.25)
    assert vrs[7] > 0.5  # deep in the vortex-ring state
    assert vrs[0] < quiet[0]
    assert noisy[0] > vrs[0]


def test_cheeseman_bennett_gain_near_ground_and_cap():
    r = 0.1
    assert ground_effect_gain(r, r, 0.0, 10.0, 1.25) == pytest.approx(1.0 / (1.0 - 1.0 / 16.0))
    assert ground_effect_gain(0.3 * r, r, 0.0, 10.0, 1.25) == 1.25
    assert ground_effect_gain(100.0, r, 0.0, 10.0, 1.25) == pytest.approx(1.0, abs=1e-6)
    # forward speed washes the ground effect out
    assert ground_effect_gain(r, r, 20.0, 10.0, 1.25) < ground_effect_gain(r, r, 0.0, 10.0, 1.25)


def test_stopped_rotor_makes_no_load():
    _af, p = _params()
    assert rotor_loads(0.0, 5.0, 1.0, 3.0, 1.225, p, True, 1.0, 0.1, True, 1.25) == (0.0,) * 8


@pytest.mark.parametrize("x", [-0.01, -0.5, -1.45, -1.99, -2.05, -2.1, -2.19, -2.3, -3.0])
def test_axial_inflow_slope_matches_central_differences(x):
    h = 1e-6
    numeric = (axial_induced_ratio(x + h) - axial_induced_ratio(x - h)) / (2.0 * h)
    assert axial_induced_slope(x) == pytest.approx(numeric, rel=1e-6, abs=1e-6)


@pytest.mark.parametrize(
    ("v_c", "v_inplane"),
    [
        (-0.02, 0.0),
        (-0.3, 0.05),
        (-3.0, 0.0),
        (-10.0, 2.0),
        (-20.0, 0.0),
        (-35.0, 1.0),
        (-5.0, 9.0),
    ],
)
def test_descent_thrust_solves_the_combined_inflow_equation(v_c, v_inplane):
    """Newton with the analytic slope lands on F(T) = 0 to ~1e-13 of the hover thrust and
    returns the v_i of that thrust (momentum theory), in VRS, windmill and blended states."""
    _, p = _params()
    w = 475.0
    rho_ratio, inv_two_rho_a, c_vh, inv_margin0, inv_r = rotor_constants(1.225, p)
    t0 = p[L.P_B] * w * w * rho_ratio
    args = (v_c, v_inplane, inv_r / w, inv_two_rho_a, p[L.P_THETA], inv_margin0)
    thrust, v_i, _v_h = _solve_thrust(t0, w * c_vh, *args)
    f, v_i_at_thrust, _slope = _thrust_residual(thrust, t0, *args)
    assert 0.0 < thrust < 3.0 * t0
    assert abs(f) <= 1e-12 * t0
    assert v_i == pytest.approx(v_i_at_thrust, rel=1e-12)


@pytest.mark.parametrize("name", ["kisilowski2020", "iris", "crazyflie"])
@pytest.mark.parametrize("v_c", [-1e-9, -0.01, -0.4, -2.0, -9.0, -25.0])
@pytest.mark.parametrize("v_inplane", [0.0, 0.03, 1.5])
def test_descent_newton_on_vh_lands_on_the_thrust_solver_root(name, v_c, v_inplane):
    """The V_h form of the descent solve (hover start, no square root) and the Newton/secant
    iteration on T solve the same equation: thrust and v_i agree to ~1e-12 and V_h is
    sqrt(T / (2 rho A)), in the VRS, blend and windmill states."""
    _, p = _params(name)
    w = 0.8 * p[L.P_WMAX]
    rho_ratio, inv_two_rho_a, c_vh, inv_margin0, inv_r = rotor_constants(1.225, p)
    t0 = p[L.P_B] * w * w * rho_ratio
    args = (v_c, v_inplane, inv_r / w, inv_two_rho_a, p[L.P_THETA], inv_margin0)
    hi = t0 * (p[L.P_THETA] - v_c * inv_r / w) * inv_margin0
    thrust, v_i, v_h = _solve_descent_vh(t0, w * c_vh, *args, hi)
    assert thrust > 0.0  # solved in this form (mu stays below the Glauert blend)
    ref_thrust, ref_v_i = _solve_thrust_general(t0, w * c_vh, *args)
    assert thrust == pytest.approx(ref_thrust, rel=1e-12)
    assert v_i == pytest.approx(ref_v_i, rel=1e-12)
    assert v_h == pytest.approx(math.sqrt(thrust * inv_two_rho_a), rel=1e-15)
    assert _solve_thrust(t0, w * c_vh, *args) == (thrust, v_i, v_h)


def test_descent_with_fast_edgewise_flow_falls_back_to_the_thrust_solver():
    _, p = _params()
    w = 475.0
    rho_ratio, inv_two_rho_a, c_vh, inv_margin0, inv_r = rotor_constants(1.225, p)
    t0 = p[L.P_B] * w * w * rho_ratio
    args = (-5.0, 12.0, inv_r / w, inv_two_rho_a, p[L.P_THETA], inv_margin0)  # mu ~ 0.85
    hi = t0 * (p[L.P_THETA] + 5.0 * inv_r / w) * inv_margin0
    assert _solve_descent_vh(t0, w * c_vh, *args, hi) == (-1.0, 0.0, 0.0)
    thrust, v_i, v_h = _solve_thrust(t0, w * c_vh, *args)
    assert (thrust, v_i) == _solve_thrust_general(t0, w * c_vh, *args) and v_h == 0.0
    f, _v_i, _slope = _thrust_residual(thrust, t0, *args)
    assert abs(f) <= 1e-12 * t0
