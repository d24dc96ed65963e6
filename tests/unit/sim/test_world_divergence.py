"""Diverged physics (NaN state, or a body rate past the physical limit) resets the vehicle instead
of killing the sim: time runs on, the divergence is counted and reported once on stderr."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from sim.geo import DEFAULT_HOME
from sim.hil_server import HilSession
from sim.physics import VehicleModel, load_airframe
from sim.sensors import SensorConfig, SensorSuite
from sim.sim_params import DIST_FORCE_MAX_N, DIST_MOMENT_MAX_NM, SimParams
from sim.world import BODY_RATE_LIMIT_RAD_S, SimWorld, state_diverged

HOVER_CMD = (0.5, 0.5, 0.5, 0.5)


class SnapshotOnly:
    """A VehicleModel without its fast path, so the world takes the snapshot branch."""

    def __init__(self, model: VehicleModel) -> None:
        self._model = model

    def advance(self, motor_cmd_norm, duration_s):
        return self._model.advance(motor_cmd_norm, duration_s)

    def state(self):
        return self._model.state()

    def set_disturbance(self, force_frd_n, torque_frd_nm) -> None:
        self._model.set_disturbance(force_frd_n, torque_frd_nm)

    def reset(self, spawn_alt_m=0.0, *, motor_omega_rad_s=None) -> None:
        self._model.reset(spawn_alt_m, motor_omega_rad_s=motor_omega_rad_s)


def world(*, fast: bool = True, airframe: str = "crazyflie", **kwargs) -> SimWorld:
    model = VehicleModel(load_airframe(airframe), spawn_alt_m=10.0, seed=1)
    sensors = SensorSuite(SensorConfig.noiseless(), np.random.default_rng(2), DEFAULT_HOME)
    return SimWorld(
        model if fast else SnapshotOnly(model), sensors, step_us=2500, spawn_alt_m=10.0, **kwargs
    )


@pytest.mark.parametrize("fast", [True, False])
def test_a_diverging_vehicle_is_reset_to_spawn_and_time_runs_on(fast, capsys):
    w = world(fast=fast)
    w.model.set_disturbance((0.0, 0.0, 0.0), (0.0, 0.0, 1.0e4))  # past any range: forced here
    for _ in range(40):
        _, readings = w.step(HOVER_CMD)
        assert np.isfinite(readings.imu.gyro_frd_rad_s).all()
    assert w.divergences == 1  # the reset re-applies SIM_DIST_* (0): it flies on normally
    assert w.time_us == 40 * 2500
    state = w.state
    assert np.isfinite(np.asarray(state.q_wxyz)).all()
    assert float(state.pos_ned_m[2]) == pytest.approx(-10.0, abs=0.5)  # back near spawn
    assert float(np.linalg.norm(state.omega_frd_rad_s)) < 1.0
    err = capsys.readouterr().err
    assert err.count("sim: physics diverged at t=") == 1
    assert "vehicle reset to spawn" in err


def test_repeated_divergence_is_counted_every_time_but_reported_once(capsys):
    w = world()
    w.set_param("SIM_DIST_MZ", DIST_MOMENT_MAX_NM)  # 5 N m on 22 g cm^2: ~2e5 rad/s^2
    for _ in range(50):
        w.step(HOVER_CMD)
    assert w.divergences >= 10
    assert capsys.readouterr().err.count("physics diverged") == 1


def test_the_divergence_callback_gets_time_and_count():
    seen: list[tuple[int, int]] = []
    w = world(on_divergence=lambda t_us, n: seen.append((t_us, n)))
    w.set_param("SIM_DIST_MX", DIST_MOMENT_MAX_NM)
    for _ in range(3):
        w.step(HOVER_CMD)
    assert seen and seen[0][1] == 1
    assert [n for _, n in seen] == list(range(1, len(seen) + 1))
    assert all(t_us % 2500 == 0 and 0 < t_us <= 3 * 2500 for t_us, _ in seen)


def test_a_finite_body_rate_past_the_limit_counts_as_diverged():
    state = VehicleModel(load_airframe("x500"), seed=1).state()
    assert not state_diverged(state)
    fast = replace(state, omega_frd_rad_s=np.array([0.0, 0.0, BODY_RATE_LIMIT_RAD_S * 1.01]))
    assert state_diverged(fast)
    nan = replace(state, vel_ned_m_s=np.array([0.0, np.nan, 0.0]))
    assert state_diverged(nan)


def test_a_heavy_airframe_flies_through_the_documented_limits_without_a_reset():
    for name, value in (("SIM_DIST_FX", DIST_FORCE_MAX_N), ("SIM_DIST_MX", DIST_MOMENT_MAX_NM)):
        w = world(airframe="x500", on_divergence=None)
        w.set_param(name, value)
        for _ in range(400):
            w.step(HOVER_CMD)
        assert w.divergences == 0, name


def test_disturbance_ranges_are_what_a_rig_can_apply():
    params = SimParams()
    assert params.set("SIM_DIST_FZ", -1000.0) == -DIST_FORCE_MAX_N == -50.0
    assert params.set("SIM_DIST_MZ", 100.0) == DIST_MOMENT_MAX_NM == 5.0


def test_lockstep_serves_every_step_through_a_divergence():
    w = world(on_divergence=None)
    session = HilSession(w, warn=None)
    w.set_param("SIM_DIST_MY", -DIST_MOMENT_MAX_NM)
    for i in range(1, 41):
        frames = session.step()
        assert session.last_sensor_frame and bytes(frames).endswith(session.last_sensor_frame)
        assert session.last_sensor_us == i * 2500
    assert w.divergences >= 1
