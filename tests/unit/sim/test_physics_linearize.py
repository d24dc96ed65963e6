"""Linearisation about hover and the linear-vs-nonlinear impulse comparison (paper sec. 1)."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from sim.physics import (
    impulse_response_comparison,
    linearize_hover,
    load_airframe,
    render_impulse_comparison,
)
from sim.physics.linearize import STATE_NAMES, channel_direction

G = 9.80665


def _af(name="kisilowski2020"):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return load_airframe(name)


def test_hover_jacobian_has_the_textbook_couplings():
    af = _af()
    a, b, x0, u0 = linearize_hover(af)
    assert a.shape == (16, 16) and b.shape == (16, 4)
    assert x0[2] == pytest.approx(-100.0)
    assert np.allclose(u0, u0[0]) and 0.4 < u0[0] < 0.6
    i = STATE_NAMES.index
    # small tilt tilts the thrust: a_n = -g theta, a_e = +g phi
    assert a[i("vn_m_s"), i("pitch_rad")] == pytest.approx(-G, rel=1e-5)
    assert a[i("ve_m_s"), i("roll_rad")] == pytest.approx(G, rel=1e-5)
    # Euler kinematics at level attitude
    assert a[i("roll_rad"), i("p_rad_s")] == pytest.approx(1.0)
    assert a[i("yaw_rad"), i("r_rad_s")] == pytest.approx(1.0)
    # vertical acceleration per rotor speed: -2 b w / m for each motor
    w_h = x0[12]
    assert a[i("vd_m_s"), i("w1_rad_s")] == pytest.approx(
        -2 * af.rotor.thrust_coeff_n_s2 * w_h / af.mass_kg, rel=1e-4
    )
    # ESC command drives the rotor speed (DC motor: K V_batt / (R J)) and, through the motor
    # current's reaction torque, the yaw acceleration at once; nothing else directly
    assert b[i("w1_rad_s"), 0] > 1e4
    assert np.all(b[:11] == 0.0)
    assert np.array_equal(np.sign(b[i("r_rad_s")]), af.spin_directions)


def test_channel_directions_follow_the_frame():
    plus = _af("kisilowski2020")  # 1 right, 2 left, 3 front, 4 back
    assert channel_direction(plus, "roll").tolist() == [-1.0, 1.0, 0.0, 0.0]
    assert channel_direction(plus, "pitch").tolist() == [0.0, 0.0, 1.0, -1.0]
    quad_x = _af("x500")  # 1 FR, 2 RL, 3 FL, 4 RR
    assert channel_direction(quad_x, "roll").tolist() == pytest.approx([-1, 1, 1, -1])
    assert channel_direction(quad_x, "yaw").tolist() == [1.0, 1.0, -1.0, -1.0]
    with pytest.raises(ValueError, match="channel"):
        channel_direction(quad_x, "loop")


@pytest.mark.parametrize(
    "channel,state", [("roll", "roll_rad"), ("pitch", "pitch_rad"), ("yaw", "yaw_rad")]
)
def test_linear_model_tracks_the_nonlinear_one_for_a_small_impulse(channel, state):
    result = impulse_response_comparison(_af(), channel, 0.02, 0.3)
    lin, non = result.max_abs(state)
    assert non > 1e-3  # the impulse really moved the vehicle
    assert lin == pytest.approx(non, rel=0.05)
    k = STATE_NAMES.index(state)
    assert result.linear[-1, k] == pytest.approx(result.nonlinear[-1, k], rel=0.05)
    assert "max gap" in result.summary()


def test_impulse_comparison_renders_a_png(tmp_path):
    result = impulse_response_comparison(_af("x500"), "pitch", 0.05, 0.2)
    out = tmp_path / "impulse.png"
    render_impulse_comparison(result, str(out))
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert out.stat().st_size > 10_000


def test_impulse_comparison_rejects_bad_arguments():
    with pytest.raises(ValueError, match="amplitude"):
        impulse_response_comparison(_af(), "roll", float("nan"), 1.0)
    with pytest.raises(ValueError, match="duration"):
        impulse_response_comparison(_af(), "roll", 0.1, -1.0)
