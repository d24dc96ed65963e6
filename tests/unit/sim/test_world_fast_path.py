"""The world's lockstep fast path (VehicleModel.advance_fast + live view) changes no byte."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from sim.geo import DEFAULT_HOME
from sim.hil_server import HilSession
from sim.physics import VehicleModel, load_airframe
from sim.sensors import SensorConfig, SensorSuite
from sim.world import SimWorld


class SnapshotOnly:
    """The same VehicleModel seen without its fast path: advance() returns a VehicleState."""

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


def session(fast: bool) -> HilSession:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        airframe = load_airframe("kisilowski2020")
    model = VehicleModel(airframe, spawn_alt_m=10.0, physics_rate_hz=1200.0, seed=3)
    sensors = SensorSuite(SensorConfig(), np.random.default_rng(7), DEFAULT_HOME)
    world = SimWorld(model if fast else SnapshotOnly(model), sensors, step_us=2500)
    assert world._fast is fast
    return HilSession(world, warn=None)


def test_fast_path_sends_the_same_bytes_as_the_snapshot_path():
    fast, slow = session(True), session(False)
    rng = np.random.default_rng(0)
    hover = 0.52
    for k in range(1200):  # 3 s: GPS history, truth, battery, ESC all exercised
        cmd = tuple(float(c) for c in np.clip(hover + 0.05 * rng.standard_normal(4), 0, 1))
        if k == 600:
            for s in (fast, slow):
                s.world.reset_vehicle()
        fast.motor_cmd_norm = slow.motor_cmd_norm = cmd
        assert fast.step() == slow.step(), f"step {k}"


def test_fast_path_refuses_a_bad_command_clearly():
    s = session(True)
    with pytest.raises(ValueError, match="motor_cmd_norm"):
        s.world.step((0.5, 0.5, 0.5))
    with pytest.raises(ValueError, match="motor_cmd_norm"):
        s.world.step((0.5, float("nan"), 0.5, 0.5))
