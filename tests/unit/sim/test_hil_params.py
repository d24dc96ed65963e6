"""SIM_* parameters over the HIL link drive the real physics at run time."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from sim.geo import DEFAULT_HOME
from sim.hil_server import HilSession
from sim.physics import VehicleModel, load_airframe
from sim.sensors import SensorConfig, SensorSuite
from sim.sim_params import SimParams
from sim.wind_params import WindBinding, wind_vector_ned_m_s
from sim.world import SimWorld
from tests.unit.sim.test_hil_messages import AUTOPILOT, parse

G = 9.80665


def real_session(*, gusts=()) -> tuple[HilSession, VehicleModel]:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        airframe = load_airframe("kisilowski2020")
    binding = WindBinding(gusts=gusts)
    params = SimParams()
    model = VehicleModel(
        airframe, wind=binding.config(params), spawn_alt_m=10.0, physics_rate_hz=1200
    )
    binding.model = model
    sensors = SensorSuite(SensorConfig.noiseless(), np.random.default_rng(0), DEFAULT_HOME)
    world = SimWorld(
        model,
        sensors,
        step_us=2500,
        params=params,
        spawn_alt_m=10.0,
        spawn_motors_stopped=True,
        apply_wind=binding.apply,
    )
    return HilSession(world, warn=None), model


def param_set(session: HilSession, name: str, value: float) -> float:
    msg = mavlink2.MAVLink_param_set_message(1, 51, name.encode(), value, 9)
    (reply,) = parse(session.receive(msg.pack(AUTOPILOT)))
    return reply.param_value


def test_wind_from_the_east_blows_the_air_west():
    assert wind_vector_ned_m_s(5.0, 90.0, 0.0) == pytest.approx([0.0, -5.0, 0.0], abs=1e-12)
    assert wind_vector_ned_m_s(5.0, 0.0, 0.0) == pytest.approx([-5.0, 0.0, 0.0], abs=1e-12)
    assert wind_vector_ned_m_s(2.0, 0.0, 90.0) == pytest.approx([0.0, 0.0, -2.0], abs=1e-12)


def test_wind_params_reach_the_physics_at_run_time():
    session, model = real_session(gusts=((3.0, 2.0, 1.0),))
    param_set(session, "SIM_WIND_DIR", 90.0)
    param_set(session, "SIM_WIND_SPD", 6.0)
    param_set(session, "SIM_WIND_TURB", 1.5)
    wind = model.wind
    assert wind.steady_ned_m_s == pytest.approx((0.0, -6.0, 0.0), abs=1e-12)
    assert wind.turbulence_sigma_m_s == 1.5 and wind.turbulence_sigma_w_m_s == 1.5
    assert wind.gusts[0].peak_ned_m_s == pytest.approx((0.0, -3.0, 0.0), abs=1e-12)
    assert (wind.gusts[0].start_s, wind.gusts[0].duration_s) == (1.0, 2.0)


def test_disturbance_force_w_equal_to_weight_stops_a_free_fall():
    session, model = real_session()
    weight_n = model.airframe.mass_kg * G
    assert param_set(session, "SIM_DIST_FZ", -weight_n) == pytest.approx(-weight_n, rel=1e-6)
    for _ in range(400):  # 1 s, motors stopped, zero command
        session.step()
    state = model.state()
    assert state.pos_ned_m[2] == pytest.approx(-10.0, abs=1e-3)
    param_set(session, "SIM_DIST_FZ", 0.0)
    for _ in range(200):  # 0.5 s of free fall now
        session.step()
    assert model.state().pos_ned_m[2] == pytest.approx(-10.0 + 0.5 * G * 0.25, abs=0.05)


def test_noise_params_reconfigure_the_sensors():
    session, _ = real_session()
    param_set(session, "SIM_ACC_RND", 0.3)
    param_set(session, "SIM_GYR_RND", 2.0)  # deg/s
    param_set(session, "SIM_MAG_RND", 10.0)  # mGauss
    param_set(session, "SIM_GPS_LAG_MS", 200.0)
    cfg = session.world.sensors.config
    # PARAM_SET carries float32: compare at that precision
    assert cfg.imu.accel_noise_m_s2 == pytest.approx(0.3, rel=1e-6)
    assert cfg.imu.gyro_noise_rad_s == pytest.approx(np.radians(2.0), rel=1e-6)
    assert cfg.mag.noise_gauss == pytest.approx(0.01, rel=1e-6)
    assert cfg.gps.lag_ms == 200.0
