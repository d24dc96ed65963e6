"""Property tests of the physics kernel: unit quaternion, invariants, determinism."""

from __future__ import annotations

import math
import warnings

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from sim.physics import EnvironmentConfig, VehicleModel, WindConfig, load_airframe
from sim.physics import layout as L
from sim.physics.dynamics import advance_n

with warnings.catch_warnings():
    warnings.simplefilter("ignore")
    AIRFRAME = load_airframe("kisilowski2020")

FREE_MODEL = VehicleModel(
    AIRFRAME, environment=EnvironmentConfig(ground=False, body_drag=False), spawn_alt_m=1000.0
)
INERTIA = np.array(AIRFRAME.inertia_kg_m2)

finite = st.floats(-1.0, 1.0, allow_nan=False)
quaternions = (
    st.tuples(finite, finite, finite, finite)
    .filter(lambda q: math.sqrt(sum(c * c for c in q)) > 0.1)
    .map(lambda q: np.array(q) / np.linalg.norm(q))
)
rates = st.tuples(*(st.floats(-20.0, 20.0, allow_nan=False),) * 3).map(np.array)
commands = st.tuples(*(st.floats(0.0, 1.0, allow_nan=False),) * 4).map(np.array)


def _run(x, cmd, n, dt=1e-3, noise=None):
    x = x.copy()
    noise = np.zeros((n, L.N_NOISE)) if noise is None else noise
    advance_n(x, cmd, dt, n, FREE_MODEL.params, noise)
    return x


def _state(q, w, motor_w=0.0):
    x = FREE_MODEL.state_vector()
    x[L.X_QUAT : L.X_QUAT + 4] = q
    x[L.X_OMEGA : L.X_OMEGA + 3] = w
    x[L.X_MOTOR_W : L.X_MOTOR_W + 4] = motor_w
    return x


def _rotation(q):
    qw, qx, qy, qz = q
    return np.array(
        [
            [1 - 2 * (qy * qy + qz * qz), 2 * (qx * qy - qw * qz), 2 * (qx * qz + qw * qy)],
            [2 * (qx * qy + qw * qz), 1 - 2 * (qx * qx + qz * qz), 2 * (qy * qz - qw * qx)],
            [2 * (qx * qz - qw * qy), 2 * (qy * qz + qw * qx), 1 - 2 * (qx * qx + qy * qy)],
        ]
    )


@settings(max_examples=40, deadline=None)
@given(q=quaternions, w=rates, cmd=commands)
def test_attitude_quaternion_stays_unit_under_any_command(q, w, cmd):
    x = _run(_state(q, w, motor_w=400.0), cmd, 300)
    assert abs(np.linalg.norm(x[L.X_QUAT : L.X_QUAT + 4]) - 1.0) < 1e-12
    assert np.all(np.isfinite(x))
    assert np.all(x[L.X_MOTOR_W : L.X_MOTOR_W + 4] >= 0.0)


@settings(max_examples=30, deadline=None)
@given(q=quaternions, w=rates)
def test_torque_free_body_conserves_energy_and_angular_momentum(q, w):
    x0 = _state(q, w)
    x1 = _run(x0, np.zeros(4), 500)

    def energy(x):
        om = x[L.X_OMEGA : L.X_OMEGA + 3]
        return 0.5 * np.sum(INERTIA * om * om)

    def momentum(x):
        om = x[L.X_OMEGA : L.X_OMEGA + 3]
        return _rotation(x[L.X_QUAT : L.X_QUAT + 4]) @ (INERTIA * om)

    scale_e = max(energy(x0), 1e-12)
    scale_h = max(np.linalg.norm(momentum(x0)), 1e-12)
    assert abs(energy(x1) - energy(x0)) <= 1e-7 * scale_e + 1e-15
    assert np.linalg.norm(momentum(x1) - momentum(x0)) <= 1e-7 * scale_h + 1e-15


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), cmd=commands)
def test_same_seed_and_inputs_give_identical_trajectories(seed, cmd):
    wind = WindConfig(turbulence_w20_m_s=10.0, steady_ned_m_s=(3.0, 0.0, 0.0))
    runs = []
    for _ in range(2):
        model = VehicleModel(AIRFRAME, wind=wind, seed=seed, spawn_alt_m=40.0)
        runs.append(np.array([model.advance(cmd, 0.0025).pos_ned_m for _ in range(60)]))
    assert np.array_equal(runs[0], runs[1])


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 2**31 - 2))
def test_different_seeds_give_different_turbulence(seed):
    wind = WindConfig(turbulence_w20_m_s=10.0, steady_ned_m_s=(3.0, 0.0, 0.0))
    a = VehicleModel(AIRFRAME, wind=wind, seed=seed, spawn_alt_m=40.0, rig_axis="yaw")
    b = VehicleModel(AIRFRAME, wind=wind, seed=seed + 1, spawn_alt_m=40.0, rig_axis="yaw")
    wa = np.array([a.advance([0] * 4, 0.01).wind_ned_m_s for _ in range(20)])
    wb = np.array([b.advance([0] * 4, 0.01).wind_ned_m_s for _ in range(20)])
    assert not np.array_equal(wa, wb)


hub_speeds = st.floats(-40.0, 40.0, allow_nan=False)
rotor_inputs = st.tuples(
    st.floats(0.0, 1200.0, allow_nan=False),  # rotor speed, rad/s
    hub_speeds,
    hub_speeds,
    hub_speeds,
    st.floats(-4.0, 4.0, allow_nan=False),  # VRS fluctuation
    st.floats(-0.1, 5.0, allow_nan=False),  # disc height above the ground, m
)


@settings(max_examples=60, deadline=None)
@given(rows=st.tuples(rotor_inputs, rotor_inputs, rotor_inputs, rotor_inputs))
def test_lockstep_rotor_solve_equals_the_one_rotor_solver_for_any_inputs(rows):
    from sim.physics.rotor_aero import rotor_constants, rotor_loads_with
    from sim.physics.rotor_lanes import rotor_loads4

    p = FREE_MODEL.params
    p[L.P_GE] = 1.0
    y = np.zeros(L.N_OUT)
    for i, row in enumerate(rows):
        for k, index in enumerate((L.Y_L_W, L.Y_L_VX, L.Y_L_VY, L.Y_L_VZ, L.Y_L_NOISE)):
            y[index + i] = row[k]
        y[L.Y_L_GE_H + i] = row[5]
    rc = rotor_constants(1.1, p)
    rotor_loads4(y, rc, p, True, True)
    for i, (w, vx, vy, vz, noise, ge_h) in enumerate(rows):
        ref = rotor_loads_with(w, vx, vy, vz, rc, p, True, noise, ge_h, True, p[L.P_GE_MAX])
        lane = (y[L.Y_THRUST + i], y[L.Y_ROTOR_Q + i], y[L.Y_L_HFX + i], y[L.Y_L_HFY + i])
        lane += (y[L.Y_L_RMX + i], y[L.Y_L_RMY + i], y[L.Y_INDUCED_V + i])
        assert lane == ref[:7]
