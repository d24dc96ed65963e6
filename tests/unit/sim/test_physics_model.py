"""VehicleModel behaviour: stepping, inputs, wind (steady, gust, Dryden), ISA, determinism."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

from sim.physics import (
    EnvironmentConfig,
    Gust,
    VehicleModel,
    WindConfig,
    isa_density_kg_m3,
    load_airframe,
)


def _af(name="x500"):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return load_airframe(name)


def test_advance_uses_ceil_of_duration_times_rate_equal_substeps():
    model = VehicleModel(_af(), physics_rate_hz=1000.0)
    s = model.advance([0, 0, 0, 0], 0.0025)  # 3 sub-steps of 0.8333 ms
    assert s.time_s == pytest.approx(0.0025, abs=1e-15)
    assert model.time_s == s.time_s
    s = model.advance([0, 0, 0, 0], 0.0)
    assert s.time_s == pytest.approx(0.0025, abs=1e-15)


def test_bad_inputs_give_clear_errors():
    model = VehicleModel(_af())
    with pytest.raises(ValueError, match="4 numbers"):
        model.advance([0.5, 0.5, 0.5], 0.01)
    with pytest.raises(ValueError, match="finite"):
        model.advance([0.5, math.nan, 0.5, 0.5], 0.01)
    with pytest.raises(ValueError, match="duration_s"):
        model.advance([0.5] * 4, -1.0)
    with pytest.raises(ValueError, match="4 numbers"):
        model.advance("fast", 0.01)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="rig_axis"):
        VehicleModel(_af(), rig_axis="sideways")
    with pytest.raises(ValueError, match="spawn_alt_m"):
        VehicleModel(_af(), spawn_alt_m=-1.0)
    with pytest.raises(ValueError, match="force_frd_n"):
        model.set_disturbance([1.0, 2.0], [0, 0, 0])
    with pytest.raises(ValueError, match="air_density_model"):
        EnvironmentConfig(air_density_model="thick")
    with pytest.raises(ValueError):
        WindConfig(steady_ned_m_s=(1.0, math.inf, 0.0))


def test_commands_outside_0_1_are_clipped_like_an_esc():
    a = VehicleModel(_af())
    b = VehicleModel(_af())
    sa = a.advance([1.7, -3.0, 1.0, 0.0], 0.2)
    sb = b.advance([1.0, 0.0, 1.0, 0.0], 0.2)
    assert np.array_equal(sa.motor_omega_rad_s, sb.motor_omega_rad_s)


def test_steady_wind_drifts_a_hovering_vehicle_downwind():
    model = VehicleModel(_af(), spawn_alt_m=20.0, wind=WindConfig(steady_ned_m_s=(5.0, 0, 0)))
    hover = model.hover_throttle()
    s = model.advance([hover] * 4, 0.1)
    assert np.allclose(s.wind_ned_m_s, [5.0, 0.0, 0.0])
    s = model.advance([hover] * 4, 2.0)
    assert s.vel_ned_m_s[0] > 0.3  # pushed north by drag and rotor hub forces


def test_one_cosine_gust_peaks_mid_gust_and_is_zero_outside():
    gust = Gust(start_s=1.0, duration_s=2.0, peak_ned_m_s=(0.0, 6.0, 0.0))
    model = VehicleModel(_af(), rig_axis="yaw", wind=WindConfig(gusts=(gust,)))
    assert np.allclose(model.advance([0] * 4, 0.5).wind_ned_m_s, 0.0)
    assert np.allclose(model.advance([0] * 4, 1.0).wind_ned_m_s, [0.0, 3.0, 0.0])  # t = 1.5
    assert np.allclose(model.advance([0] * 4, 0.5).wind_ned_m_s, [0.0, 6.0, 0.0])  # t = 2.0
    assert np.allclose(model.advance([0] * 4, 1.5).wind_ned_m_s, 0.0)  # t = 3.5


def test_set_wind_changes_the_air_at_run_time():
    model = VehicleModel(_af(), rig_axis="yaw")
    model.set_wind(WindConfig(steady_ned_m_s=(0.0, -2.0, 0.5)))
    assert np.allclose(model.advance([0] * 4, 0.01).wind_ned_m_s, [0.0, -2.0, 0.5])
    assert model.wind.steady_ned_m_s == (0.0, -2.0, 0.5)


def _turbulence_samples(seed, sigma=1.0, seconds=60.0):
    wind = WindConfig(
        steady_ned_m_s=(10.0, 0.0, 0.0),
        turbulence_sigma_m_s=sigma,
        turbulence_sigma_w_m_s=0.5 * sigma,
        turbulence_scale_m=5.0,
        turbulence_scale_w_m=5.0,
    )
    model = VehicleModel(_af(), rig_axis="yaw", spawn_alt_m=50.0, wind=wind, seed=seed)
    out = np.array([model.advance([0] * 4, 0.05).wind_ned_m_s for _ in range(int(seconds / 0.05))])
    return out[40:] - [10.0, 0.0, 0.0]  # drop the first 2 s (filters start at rest)


def test_dryden_turbulence_has_the_requested_intensity():
    gusts = _turbulence_samples(seed=3)
    std = gusts.std(axis=0)
    assert std[0] == pytest.approx(1.0, rel=0.25)
    assert std[1] == pytest.approx(1.0, rel=0.25)
    assert std[2] == pytest.approx(0.5, rel=0.25)
    assert np.all(np.abs(gusts.mean(axis=0)) < 0.4)


def test_turbulence_is_seeded():
    a = _turbulence_samples(seed=1, seconds=5.0)
    b = _turbulence_samples(seed=1, seconds=5.0)
    c = _turbulence_samples(seed=2, seconds=5.0)
    assert np.array_equal(a, b)
    assert not np.allclose(a, c)


def test_mil_f_8785c_intensity_from_the_20_ft_wind():
    wind = WindConfig(turbulence_w20_m_s=15.4)  # "moderate"
    model = VehicleModel(_af(), rig_axis="yaw", spawn_alt_m=30.0, wind=wind, seed=5)
    w = np.array([model.advance([0] * 4, 0.05).wind_ned_m_s for _ in range(1200)])
    # sigma_w = 0.1 W20 = 1.54 m/s; horizontal ~1.8x that at 30 m: turbulence is clearly there
    assert 0.3 < w[:, 2].std() < 3.0
    assert w[:, 0].std() > 0.3


def test_reset_repeats_the_run_bit_for_bit():
    wind = WindConfig(turbulence_w20_m_s=7.7)
    model = VehicleModel(_af(), spawn_alt_m=30.0, wind=wind, seed=11)
    hover = model.hover_throttle()
    first = [model.advance([hover] * 4, 0.01).pos_ned_m for _ in range(100)]
    model.reset(30.0)
    second = [model.advance([hover] * 4, 0.01).pos_ned_m for _ in range(100)]
    assert np.array_equal(np.array(first), np.array(second))


def test_isa_density():
    assert isa_density_kg_m3(0.0) == pytest.approx(1.225, rel=1e-4)
    assert isa_density_kg_m3(1000.0) == pytest.approx(1.1117, rel=1e-3)
    assert isa_density_kg_m3(3000.0) == pytest.approx(0.9093, rel=1e-3)


def test_thin_air_at_altitude_needs_more_throttle():
    low = VehicleModel(_af(), environment=EnvironmentConfig(air_density_model="isa"))
    high = VehicleModel(
        _af(), environment=EnvironmentConfig(air_density_model="isa", home_alt_amsl_m=2000.0)
    )
    assert high.hover_throttle() > low.hover_throttle() * 1.05
    model = VehicleModel(
        _af(),
        environment=EnvironmentConfig(air_density_model="isa", home_alt_amsl_m=2000.0),
        spawn_alt_m=20.0,
    )
    hover = model.hover_throttle()
    s = model.advance([hover] * 4, 1.0)
    assert abs(s.vel_ned_m_s[2]) < 0.05  # trimmed for the thin air


def test_ground_effect_adds_thrust_close_to_the_ground():
    af = _af("iris")
    near = VehicleModel(af, spawn_alt_m=0.05)
    far = VehicleModel(af, spawn_alt_m=20.0)
    z = af.rotor_height_landed_m + 0.05  # rotor disc height above the ground
    cheeseman_bennett = 1.0 / (1.0 - (af.rotor.radius_m / (4.0 * z)) ** 2)
    ratio = near.state().rotor_thrust_n.sum() / far.state().rotor_thrust_n.sum()
    assert ratio == pytest.approx(cheeseman_bennett, rel=1e-5)
    assert ratio > 1.03
    off = VehicleModel(af, spawn_alt_m=0.05, environment=EnvironmentConfig(ground_effect=False))
    assert off.state().rotor_thrust_n.sum() == pytest.approx(
        far.state().rotor_thrust_n.sum(), rel=1e-5
    )


def test_step_kernel_is_pure_and_matches_the_model():
    from sim.physics import layout as L
    from sim.physics import step

    model = VehicleModel(_af(), spawn_alt_m=10.0)
    x0 = model.state_vector()
    u = np.full(4, model.hover_throttle() + 0.05)
    x_before = x0.copy()
    x1 = step(x0, u, 1e-3, model.params, np.zeros(L.N_NOISE))
    assert np.array_equal(x0, x_before)  # input untouched
    s = model.advance(u, 1e-3)
    assert s.time_s == x1[L.X_TIME]
    assert np.array_equal(s.vel_ned_m_s, x1[L.X_VEL : L.X_VEL + 3])


def test_winding_inductance_gives_the_same_steady_state():
    import dataclasses

    af = _af()
    af = dataclasses.replace(  # ideal battery: the two transients drain different charge
        af, battery=dataclasses.replace(af.battery, capacity_ah=math.inf)
    )
    inductive = dataclasses.replace(af, motor=dataclasses.replace(af.motor, inductance_h=2e-4))
    a = VehicleModel(af, rig_axis="roll").advance([0.6] * 4, 3.0)
    b = VehicleModel(inductive, rig_axis="roll").advance([0.6] * 4, 3.0)
    assert b.motor_omega_rad_s == pytest.approx(a.motor_omega_rad_s, rel=1e-6)
    assert b.motor_current_a == pytest.approx(a.motor_current_a, rel=1e-5)
    stiff = dataclasses.replace(af, motor=dataclasses.replace(af.motor, inductance_h=1e-6))
    with pytest.raises(ValueError, match="too stiff"):
        VehicleModel(stiff).advance([0.5] * 4, 0.01)
