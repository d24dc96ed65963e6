"""Analytic checks of the physics core (MODEL.md "Analytic checks the physics must pass")."""

from __future__ import annotations

import dataclasses
import math
import warnings

import numpy as np
import pytest

from sim.physics import EnvironmentConfig, VehicleModel, load_airframe
from sim.physics import layout as L
from sim.physics.dynamics import advance_n, outputs

G = 9.80665
RHO = 1.225


def _airframe(name: str = "kisilowski2020", **changes):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        af = load_airframe(name)
    return dataclasses.replace(af, **changes) if changes else af


def _ideal_battery(af):
    """No sag, never empties: isolates the mechanics from the battery."""
    return dataclasses.replace(
        af,
        battery=dataclasses.replace(af.battery, internal_resistance_ohm=0.0, capacity_ah=math.inf),
    )


def _run_kernel(model: VehicleModel, x: np.ndarray, cmd, duration_s: float, dt_s: float = 1e-3):
    n = round(duration_s / dt_s)
    x = x.copy()
    advance_n(x, np.asarray(cmd, dtype=float), dt_s, n, model.params, np.zeros((n, L.N_NOISE)))
    return x


def _quat_about(axis: int, angle_rad: float) -> np.ndarray:
    q = np.zeros(4)
    q[0] = math.cos(angle_rad / 2)
    q[1 + axis] = math.sin(angle_rad / 2)
    return q


def test_hover_throttle_balances_weight_and_holds_altitude_for_10_s():
    af = _ideal_battery(_airframe())
    model = VehicleModel(af, spawn_alt_m=50.0)
    hover = model.hover_throttle()
    assert 0.4 < hover < 0.6
    s = model.advance([hover] * 4, 10.0)
    w = s.motor_omega_rad_s
    assert 4 * af.rotor.thrust_coeff_n_s2 * w[0] ** 2 == pytest.approx(af.mass_kg * G, rel=1e-6)
    assert np.sum(s.rotor_thrust_n) == pytest.approx(af.mass_kg * G, rel=1e-5)
    assert abs(s.pos_ned_m[2] + 50.0) < 1e-3
    assert np.max(np.abs(s.vel_ned_m_s)) < 1e-3
    assert np.max(np.abs(s.omega_frd_rad_s)) < 1e-9
    # accelerometer reads 1 g up (FRD z negative) in hover
    assert s.specific_force_frd_m_s2[2] == pytest.approx(-G, rel=1e-5)


def test_paper_hover_speed_is_475_rad_s():
    model = VehicleModel(_airframe(), spawn_alt_m=10.0)
    assert model.hover_rotor_speed_rad_s() == pytest.approx(475.0, abs=0.2)


def test_free_fall_follows_half_g_t_squared_without_drag():
    env = EnvironmentConfig(body_drag=False, ground=False)
    model = VehicleModel(_airframe(), environment=env, spawn_alt_m=100.0)
    model.reset(100.0, motor_omega_rad_s=[0, 0, 0, 0])
    s = model.advance([0, 0, 0, 0], 3.0)
    assert s.pos_ned_m[2] - (-100.0) == pytest.approx(0.5 * G * 3.0**2, rel=1e-9)
    assert s.vel_ned_m_s[2] == pytest.approx(G * 3.0, rel=1e-9)
    # an ideal accelerometer reads zero in free fall
    assert np.max(np.abs(s.specific_force_frd_m_s2)) < 1e-9


def test_terminal_velocity_matches_drag_balance():
    af = _airframe()
    env = EnvironmentConfig(ground=False)
    model = VehicleModel(af, environment=env, spawn_alt_m=2000.0)
    model.reset(2000.0, motor_omega_rad_s=[0, 0, 0, 0])
    s = model.advance([0, 0, 0, 0], 40.0)
    v_t = math.sqrt(2 * af.mass_kg * G / (RHO * af.drag_coefficient * af.drag_area_m2))
    assert s.vel_ned_m_s[2] == pytest.approx(v_t, rel=1e-4)


def test_yaw_from_torque_imbalance_is_quadratic_in_time_with_altitude_held():
    af = _ideal_battery(_airframe())
    env = EnvironmentConfig(rotor_drag=False)
    model = VehicleModel(af, environment=env, spawn_alt_m=50.0)
    b, d = af.rotor.thrust_coeff_n_s2, af.rotor.torque_coeff_nm_s2
    w_h = model.hover_rotor_speed_rad_s()
    w_ccw = w_h * 1.002
    w_cw = math.sqrt(2 * w_h**2 - w_ccw**2)  # total thrust stays m g
    speeds = np.array([w_ccw, w_ccw, w_cw, w_cw])  # motors 1, 2 CCW; 3, 4 CW
    model.reset(50.0, motor_omega_rad_s=speeds)
    cmd = model.throttle_for_rotor_speeds(speeds)
    m_z = 2 * d * (w_ccw**2 - w_cw**2)  # CCW rotors' reaction yaws the body right (+)
    t = 2.0
    s = model.advance(cmd, t)
    q = s.q_wxyz
    yaw = math.atan2(2 * (q[0] * q[3] + q[1] * q[2]), 1 - 2 * (q[2] ** 2 + q[3] ** 2))
    assert yaw == pytest.approx(m_z * t**2 / (2 * af.inertia_kg_m2[2]), rel=2e-3)
    assert abs(s.pos_ned_m[2] + 50.0) < 1e-3
    assert b * np.sum(s.motor_omega_rad_s**2) == pytest.approx(af.mass_kg * G, rel=1e-4)


def test_dc_motor_reaches_the_analytic_steady_speed():
    af = _ideal_battery(_airframe())
    env = EnvironmentConfig(rotor_inflow=False)
    model = VehicleModel(af, environment=env, rig_axis="roll")
    cmd = 0.7
    s = model.advance([cmd] * 4, 1.0)
    mot = af.motor
    v = cmd * af.battery.full_voltage_v
    k, r, d, f = (
        mot.ke_v_s_rad,
        mot.resistance_ohm,
        af.rotor.torque_coeff_nm_s2,
        mot.friction_nm_s_rad,
    )
    # K (V - K w) / R = d w^2 + f w
    qa, qb, qc = d, f + k * k / r, -k * v / r
    w = (-qb + math.sqrt(qb * qb - 4 * qa * qc)) / (2 * qa)
    assert s.motor_omega_rad_s == pytest.approx(np.full(4, w), rel=1e-9)
    assert s.motor_current_a[0] == pytest.approx((v - k * w) / r, rel=1e-9)
    assert s.battery_current_a == pytest.approx(
        4 * cmd * (v - k * w) / r + af.battery.avionics_current_a, rel=1e-9
    )


def test_first_order_motor_reaches_63_percent_at_tau():
    af = _airframe("iris")
    af = dataclasses.replace(af, motor=dataclasses.replace(af.motor, model="first_order"))
    model = VehicleModel(af, rig_axis="roll")
    tau_up, tau_down = af.motor.tau_up_s, af.motor.tau_down_s
    w_ss = 0.5 * af.rotor.omega_max_rad_s
    s = model.advance([0.5] * 4, tau_up)
    assert s.motor_omega_rad_s[0] == pytest.approx((1 - math.exp(-1)) * w_ss, rel=1e-6)
    s = model.advance([0.5] * 4, 1.0)
    assert s.motor_omega_rad_s[0] == pytest.approx(w_ss, rel=1e-9)
    s = model.advance([0.0] * 4, tau_down)
    assert s.motor_omega_rad_s[0] == pytest.approx(math.exp(-1) * w_ss, rel=1e-6)


def test_dc_motor_spins_down_slower_than_up_because_the_esc_freewheels():
    af = _ideal_battery(_airframe())
    model = VehicleModel(af, rig_axis="roll")
    w_hover = model.hover_rotor_speed_rad_s()
    target = model.hover_throttle()
    up = [model.advance([target] * 4, 0.001).motor_omega_rad_s[0] for _ in range(200)]
    t_up = next(i for i, w in enumerate(up) if w >= (1 - math.exp(-1)) * up[-1])
    down = [model.advance([0.0] * 4, 0.001).motor_omega_rad_s[0] for _ in range(200)]
    t_down = next(i for i, w in enumerate(down) if w <= math.exp(-1) * up[-1])
    assert up[-1] == pytest.approx(w_hover, rel=1e-3)
    assert t_down > t_up
    assert min(down) >= 0.0


def test_level_flight_speed_at_tilt_matches_drag_balance():
    af = _ideal_battery(_airframe())
    env = EnvironmentConfig(rotor_inflow=False, rotor_drag=False, ground=False)
    model = VehicleModel(af, environment=env, spawn_alt_m=500.0)
    theta = math.radians(10.0)
    w = math.sqrt(af.mass_kg * G / (4 * af.rotor.thrust_coeff_n_s2 * math.cos(theta)))
    model.reset(500.0, motor_omega_rad_s=[w] * 4)
    cmd = model.throttle_for_rotor_speeds([w] * 4)
    x = model.state_vector()
    x[L.X_QUAT : L.X_QUAT + 4] = _quat_about(1, -theta)  # nose down: thrust tilts forward
    x = _run_kernel(model, x, cmd, 60.0)
    k = 0.5 * RHO * af.drag_coefficient * af.drag_area_m2
    v = math.sqrt(af.mass_kg * G * math.tan(theta) / k)
    assert x[L.X_VEL] == pytest.approx(v, rel=1e-5)
    assert abs(x[L.X_VEL + 2]) < 1e-5  # altitude held: the vertical balance is exact
    assert abs(x[L.X_VEL + 1]) < 1e-6


def _tumbling_state(model: VehicleModel) -> np.ndarray:
    x = model.state_vector()
    x[L.X_QUAT : L.X_QUAT + 4] = np.array([0.9, 0.1, -0.3, 0.2]) / np.linalg.norm(
        [0.9, 0.1, -0.3, 0.2]
    )
    x[L.X_OMEGA : L.X_OMEGA + 3] = [3.0, -1.0, 2.0]
    x[L.X_MOTOR_W : L.X_MOTOR_W + 4] = 0.0
    return x


def _torque_free_model() -> VehicleModel:
    af = _airframe(inertia_kg_m2=(5e-3, 8e-3, 1.1e-2))  # asymmetric: a real tumbling test
    env = EnvironmentConfig(ground=False, body_drag=False)
    return VehicleModel(af, environment=env, spawn_alt_m=1000.0)


def test_torque_free_body_conserves_energy_and_angular_momentum():
    model = _torque_free_model()
    inertia = np.array(model.airframe.inertia_kg_m2)
    x0 = _tumbling_state(model)
    x1 = _run_kernel(model, x0, [0, 0, 0, 0], 5.0)

    def invariants(x):
        w = x[L.X_OMEGA : L.X_OMEGA + 3]
        qw, qx, qy, qz = x[L.X_QUAT : L.X_QUAT + 4]
        r = np.array(
            [
                [1 - 2 * (qy * qy + qz * qz), 2 * (qx * qy - qw * qz), 2 * (qx * qz + qw * qy)],
                [2 * (qx * qy + qw * qz), 1 - 2 * (qx * qx + qz * qz), 2 * (qy * qz - qw * qx)],
                [2 * (qx * qz - qw * qy), 2 * (qy * qz + qw * qx), 1 - 2 * (qx * qx + qy * qy)],
            ]
        )
        return 0.5 * np.sum(inertia * w * w), r @ (inertia * w)

    e0, h0 = invariants(x0)
    e1, h1 = invariants(x1)
    assert e1 == pytest.approx(e0, rel=1e-8)
    assert np.linalg.norm(h1 - h0) < 1e-8 * np.linalg.norm(h0)
    assert np.linalg.norm(x1[L.X_OMEGA : L.X_OMEGA + 3] - x0[L.X_OMEGA : L.X_OMEGA + 3]) > 0.1


def test_rk4_error_falls_about_16x_when_the_step_halves():
    model = _torque_free_model()
    x0 = _tumbling_state(model)
    ref = _run_kernel(model, x0, [0, 0, 0, 0], 1.0, dt_s=1.0 / 3200)
    errors = []
    for dt in (1.0 / 50, 1.0 / 100, 1.0 / 200):
        x = _run_kernel(model, x0, [0, 0, 0, 0], 1.0, dt_s=dt)
        errors.append(np.linalg.norm(x[L.X_OMEGA : L.X_OMEGA + 3] - ref[L.X_OMEGA : L.X_OMEGA + 3]))
    ratios = [errors[0] / errors[1], errors[1] / errors[2]]
    assert all(12.0 < r < 20.0 for r in ratios), ratios


def test_vehicle_rests_on_the_ground_without_jitter():
    model = VehicleModel(_airframe())
    for _ in range(50):  # idle props: thrust below weight, the ground carries the rest
        s = model.advance([0.1] * 4, 0.1)
        assert s.pos_ned_m[2] == 0.0
        assert abs(s.vel_ned_m_s[2]) < 1e-9
        assert s.on_ground
    assert s.specific_force_frd_m_s2[2] == pytest.approx(-G, rel=1e-9)
    assert np.max(np.abs(s.vel_ned_m_s)) < 1e-9


def test_hard_landing_at_10_m_s_survives_and_comes_to_rest():
    model = VehicleModel(_airframe())
    model.reset(3.0, motor_omega_rad_s=[0, 0, 0, 0])
    x = model.state_vector()
    x[L.X_VEL : L.X_VEL + 3] = [4.0, -2.0, 10.0]
    x[L.X_QUAT : L.X_QUAT + 4] = _quat_about(0, 0.3)
    x[L.X_OMEGA : L.X_OMEGA + 3] = [1.0, -2.0, 3.0]
    z_max = -np.inf
    for _ in range(400):
        x = _run_kernel(model, x, [0, 0, 0, 0], 0.01)
        assert np.all(np.isfinite(x))
        z_max = max(z_max, x[L.X_POS + 2])
    assert z_max <= 0.0  # never below the ground plane
    assert x[L.X_POS + 2] == 0.0
    assert np.max(np.abs(x[L.X_VEL : L.X_VEL + 3])) < 1e-6  # friction stopped the slide
    assert abs(x[L.X_OMEGA + 2]) < 1e-6
    assert x[L.X_CONTACT] == 1.0


def test_takeoff_from_the_ground_with_full_throttle():
    model = VehicleModel(_airframe())
    s = model.advance([1.0] * 4, 1.0)
    assert not s.on_ground
    assert s.pos_ned_m[2] < -1.0


def test_one_axis_rig_frees_only_the_chosen_axis():
    af = _airframe()
    for axis, name in enumerate(("roll", "pitch", "yaw")):
        model = VehicleModel(af, rig_axis=name, spawn_alt_m=1.0)
        # stopped rotors: no aerodynamic rate damping, only the disturbance torque acts
        model.set_disturbance([5.0, -3.0, -40.0], [0.01, 0.01, 0.01])
        s = model.advance([0.0] * 4, 0.5)
        assert np.array_equal(s.pos_ned_m, [0.0, 0.0, -1.0])
        assert np.array_equal(s.vel_ned_m_s, np.zeros(3))
        others = [k for k in range(3) if k != axis]
        assert np.all(s.omega_frd_rad_s[others] == 0.0)
        expected = 0.01 / af.inertia_kg_m2[axis] * 0.5
        assert s.omega_frd_rad_s[axis] == pytest.approx(expected, rel=1e-6)


def test_spinning_rotors_damp_rotation_on_the_rig():
    model = VehicleModel(_airframe(), rig_axis="roll")
    model.reset(0.0, motor_omega_rad_s=[475.0] * 4)
    hover = model.hover_throttle()
    model.set_disturbance([0, 0, 0], [0.01, 0, 0])
    s = model.advance([hover] * 4, 2.0)
    # the descending blade gains thrust and the rising one loses it: a roll rate settles
    free = 0.01 / model.airframe.inertia_kg_m2[0] * 2.0
    assert 0.0 < s.omega_frd_rad_s[0] < 0.5 * free


def test_disturbance_force_accelerates_the_body():
    env = EnvironmentConfig(ground=False, body_drag=False)
    af = _airframe()
    model = VehicleModel(af, environment=env, spawn_alt_m=100.0)
    model.reset(100.0, motor_omega_rad_s=[0, 0, 0, 0])
    model.set_disturbance([2.5, 0.0, 0.0], [0.0, 0.0, 0.0])
    s = model.advance([0, 0, 0, 0], 1.0)
    assert s.vel_ned_m_s[0] == pytest.approx(2.5 / af.mass_kg, rel=1e-9)
    assert s.force_frd_n[0] == pytest.approx(2.5, rel=1e-9)


def test_rotor_gyroscopic_moment_couples_roll_rate_into_pitch():
    af = _ideal_battery(_airframe())
    env = EnvironmentConfig(ground=False, rotor_drag=False, rotor_inflow=False, body_drag=False)
    model = VehicleModel(af, environment=env, spawn_alt_m=100.0)
    w = 400.0
    speeds = np.array([w, w, 0.0, 0.0])  # only the CCW pair spins: Omega_r = 2 w
    model.reset(100.0, motor_omega_rad_s=speeds)
    x = model.state_vector()
    x[L.X_OMEGA] = 1.0  # roll rate p
    y = outputs(x, np.zeros(4), model.params)
    dx = np.empty(L.N_STATE)
    from sim.physics.dynamics import derivative

    derivative(x, np.zeros(4), model.params, dx, y)
    # -omega x h_r with h_r = -J_r Omega_r e_z: q_dot = -J_r Omega_r p / I_yy
    j_r = af.rotor.inertia_kg_m2
    expected = -j_r * 2 * w * 1.0 / af.inertia_kg_m2[1]
    assert dx[L.X_OMEGA + 1] == pytest.approx(expected + (1.0 * 0.0), rel=1e-9)


def test_battery_voltage_sags_under_load_and_over_the_flight():
    af = _airframe()
    model = VehicleModel(af, spawn_alt_m=50.0)
    hover = model.hover_throttle()
    s1 = model.advance([hover] * 4, 1.0)
    assert s1.battery_voltage_v < af.battery.full_voltage_v - 0.5  # I R sag under hover load
    s2 = model.advance([hover] * 4, 29.0)
    assert s2.battery_voltage_v < s1.battery_voltage_v
    used_ah = (1.0 - s2.battery_soc) * af.battery.capacity_ah
    # charge drawn ~ current x time (the current varies little in 30 s)
    assert used_ah == pytest.approx(s1.battery_current_a * 30.0 / 3600.0, rel=0.05)
