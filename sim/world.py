"""The simulated world one HIL step at a time: vehicle physics + sensors + SIM_* parameters.

Pure (no sockets, no wall clock): `SimWorld.step(motor_cmd_norm)` advances the physics by one
sensor period (an integer number of microseconds) and samples the sensors at the new time.
Sim time is kept here as an integer step count x `step_us`, so 400 Hz is exactly 2500 µs per step
and the wire timestamps never accumulate float error.

Physics sub-steps: the requested physics rate is rounded *up* to an integer number of RK4
sub-steps per sensor step, n = ceil(physics_rate_hz x step_s); the model then runs at exactly
n / step_s Hz (1 kHz requested at 400 Hz sensors -> 3 sub-steps -> 1200 Hz).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import replace
from typing import Protocol

import numpy as np

from sim.physics.state import VehicleState
from sim.sensors import SensorReadings, SensorSuite
from sim.sim_params import SimParams


class VehicleModelLike(Protocol):
    """What the world needs from `sim.physics.VehicleModel`."""

    def advance(self, motor_cmd_norm: Sequence[float], duration_s: float) -> VehicleState: ...
    def state(self) -> VehicleState: ...
    def set_disturbance(
        self, force_frd_n: Sequence[float], torque_frd_nm: Sequence[float]
    ) -> None: ...
    def reset(
        self, spawn_alt_m: float = 0.0, *, motor_omega_rad_s: Sequence[float] | None = None
    ) -> None: ...


def substeps_per_step(physics_rate_hz: float, step_us: int) -> int:
    """Integer RK4 sub-steps per sensor step: the physics rate rounded up (see module doc)."""
    if not (math.isfinite(physics_rate_hz) and physics_rate_hz > 0.0):
        raise ValueError(f"physics rate must be > 0 Hz, got {physics_rate_hz!r}")
    return max(1, math.ceil(physics_rate_hz * step_us * 1e-6 - 1e-9))


def step_us_for_rate(sensor_rate_hz: float) -> int:
    """Sensor period in integer microseconds for `sensor_rate_hz` (must divide to >= 100 µs)."""
    if not (math.isfinite(sensor_rate_hz) and 1.0 <= sensor_rate_hz <= 10_000.0):
        raise ValueError(f"sensor rate must be in [1, 10000] Hz, got {sensor_rate_hz!r}")
    return round(1e6 / sensor_rate_hz)


class SimWorld:
    """Vehicle + sensors + parameters, advanced in fixed integer-µs steps.

    `apply_wind(params)` is called whenever a SIM_WIND_* parameter changes (the CLI binds it to
    the physics' `set_wind`); disturbance, GPS and noise parameters are applied here.
    """

    def __init__(
        self,
        model: VehicleModelLike,
        sensors: SensorSuite,
        *,
        step_us: int,
        params: SimParams | None = None,
        spawn_alt_m: float = 0.0,
        spawn_motors_stopped: bool = False,
        apply_wind=None,
    ) -> None:
        if step_us <= 0:
            raise ValueError(f"step_us must be > 0, got {step_us}")
        self.model = model
        self.sensors = sensors
        self.step_us = int(step_us)
        self.params = params if params is not None else SimParams(sensor_param_values(sensors))
        self.spawn_alt_m = float(spawn_alt_m)
        self.spawn_motors_stopped = bool(spawn_motors_stopped)
        self._apply_wind = apply_wind
        self.steps = 0
        self.consumed_mah = 0.0
        self.consumed_j = 0.0
        if self.spawn_motors_stopped:
            model.reset(self.spawn_alt_m, motor_omega_rad_s=(0.0, 0.0, 0.0, 0.0))
        self._state = model.state()
        self.apply_all_params()

    @property
    def time_us(self) -> int:
        """Sim time of the latest state, integer microseconds."""
        return self.steps * self.step_us

    @property
    def state(self) -> VehicleState:
        """Latest ground truth."""
        return self._state

    def step(self, motor_cmd_norm: Sequence[float]) -> tuple[VehicleState, SensorReadings]:
        """Hold `motor_cmd_norm` (4 x 0..1) for one step, then sample the sensors."""
        dt_s = self.step_us * 1e-6
        state = self.model.advance(motor_cmd_norm, dt_s)
        self.steps += 1
        self._state = state
        current_a = float(state.battery_current_a)
        if math.isfinite(current_a):
            self.consumed_mah += current_a * dt_s / 3.6
            self.consumed_j += current_a * float(state.battery_voltage_v) * dt_s
        return state, self.sensors.sample(state, self.time_us)

    def reset_vehicle(self) -> None:
        """Put the vehicle back at the spawn point at rest (sim time keeps running forward).

        Mid-air spawns start with the rotors at hover speed (the physics' trim) unless
        `spawn_motors_stopped`.
        """
        if self.spawn_motors_stopped:
            self.model.reset(self.spawn_alt_m, motor_omega_rad_s=(0.0, 0.0, 0.0, 0.0))
        else:
            self.model.reset(self.spawn_alt_m)
        self._state = self.model.state()
        self.consumed_mah = 0.0
        self.consumed_j = 0.0
        self.apply_all_params()

    # --- SIM_* parameters ------------------------------------------------------------------
    def set_param(self, name: str, value: float) -> float:
        """Set and apply one SIM_* parameter; returns the value in force (SimParamError if bad)."""
        result = self.params.set(name, value)
        self._apply(name)
        return result

    def apply_all_params(self) -> None:
        """Push every parameter's current value into the model and sensors."""
        self._apply_disturbance()
        self._apply_sensor_params()
        if self._apply_wind is not None:
            self._apply_wind(self.params)

    def _apply(self, name: str) -> None:
        if name.startswith("SIM_DIST_"):
            self._apply_disturbance()
        elif name.startswith("SIM_WIND_"):
            if self._apply_wind is not None:
                self._apply_wind(self.params)
        elif name != "SIM_SPEEDUP":
            self._apply_sensor_params()

    def _apply_disturbance(self) -> None:
        p = self.params
        force = np.array([p.get("SIM_DIST_FX"), p.get("SIM_DIST_FY"), p.get("SIM_DIST_FZ")])
        torque = np.array([p.get("SIM_DIST_MX"), p.get("SIM_DIST_MY"), p.get("SIM_DIST_MZ")])
        self.model.set_disturbance(force, torque)

    def _apply_sensor_params(self) -> None:
        p = self.params
        cfg = self.sensors.config
        cfg = replace(
            cfg,
            imu=replace(
                cfg.imu,
                accel_noise_m_s2=p.get("SIM_ACC_RND"),
                gyro_noise_rad_s=math.radians(p.get("SIM_GYR_RND")),
            ),
            baro=replace(cfg.baro, alt_noise_m=p.get("SIM_BARO_RND")),
            mag=replace(cfg.mag, noise_gauss=p.get("SIM_MAG_RND") * 1e-3),
            gps=replace(
                cfg.gps,
                lag_ms=p.get("SIM_GPS_LAG_MS"),
                fix_lost=p.get("SIM_GPS_DISABLE") >= 0.5,
            ),
        )
        if cfg != self.sensors.config:
            self.sensors.reconfigure(cfg)


def sensor_param_values(sensors: SensorSuite) -> dict[str, float]:
    """SIM_* values (wire units) that reproduce the suite's current sensor configuration."""
    cfg = sensors.config
    return {
        "SIM_ACC_RND": cfg.imu.accel_noise_m_s2,
        "SIM_GYR_RND": math.degrees(cfg.imu.gyro_noise_rad_s),
        "SIM_BARO_RND": cfg.baro.alt_noise_m,
        "SIM_MAG_RND": cfg.mag.noise_gauss * 1e3,
        "SIM_GPS_LAG_MS": cfg.gps.lag_ms,
        "SIM_GPS_DISABLE": 1.0 if cfg.gps.fix_lost else 0.0,
    }
