"""The simulated world one HIL step at a time: vehicle physics + sensors + SIM_* parameters.

Pure (no sockets, no wall clock): `SimWorld.step(motor_cmd_norm)` advances the physics by one
sensor period (an integer number of microseconds) and samples the sensors at the new time.
Sim time is kept here as an integer step count x `step_us`, so 400 Hz is exactly 2500 µs per step
and the wire timestamps never accumulate float error.

Physics sub-steps: the requested physics rate is rounded *up* to an integer number of RK4
sub-steps per sensor step, n = ceil(physics_rate_hz x step_s); the model then runs at exactly
n / step_s Hz (1 kHz requested at 400 Hz sensors -> 3 sub-steps -> 1200 Hz).

Stop-at (SIM_STOP_AT, `sim serve --stop-at S`): pause the world like Gazebo's pause, at an exact
sim time. The step that reaches the stop time is taken; after it `held` is True and the HIL
server takes no further step (and sends no HIL_SENSOR) until SIM_STOP_AT is set to a later time
or to 0, while it keeps answering PARAM_* — so a test can deliver commands at exact sim times.

Divergence guard: a physics step that leaves a non-finite state, or a body rate beyond
`BODY_RATE_LIMIT_RAD_S`, would otherwise feed NaN to the sensors and encoders and kill the sim.
Instead the world resets the vehicle to spawn (sim time keeps running, so lockstep goes on),
counts it in `divergences`, and reports the first one through `on_divergence` (the CLI's default
writes one line to stderr). The check runs before the sensors sample, so no NaN ever reaches them.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Sequence
from dataclasses import replace
from typing import Protocol

import numpy as np
from numba import njit, types

from sim.physics import layout as L
from sim.physics.entry import entry_point
from sim.physics.state import VehicleState
from sim.physics.view import VehicleView
from sim.sensors import _O_IMU, SensorReadings, SensorSuite
from sim.sim_params import SimParams

#: Ground truth as the world hands it out: a snapshot, or the fast path's live view.
Truth = VehicleState | VehicleView


class VehicleModelLike(Protocol):
    """What the world needs from `sim.physics.VehicleModel`.

    A model that also has the lockstep hot path `advance_fast(cmd, dt, out)` + `view()` +
    `outputs_into(out)` (VehicleModel does) is driven through it: no `VehicleState` snapshot
    and no array allocation per step, bit for bit the same numbers.
    """

    def advance(self, motor_cmd_norm: Sequence[float], duration_s: float) -> VehicleState: ...
    def state(self) -> VehicleState: ...
    def set_disturbance(
        self, force_frd_n: Sequence[float], torque_frd_nm: Sequence[float]
    ) -> None: ...
    def reset(
        self, spawn_alt_m: float = 0.0, *, motor_omega_rad_s: Sequence[float] | None = None
    ) -> None: ...


#: Body rate beyond which the physics is taken to have diverged, rad/s (~11 500 deg/s).
#: Why this value: racing quads peak near 35 rad/s (2000 deg/s, where IMU gyros saturate);
#: 200 rad/s is far beyond any multirotor airframe yet well before RK4 at 1 kHz goes unstable
#: on the stiffest stock airframe (crazyflie), so a legitimate flight never trips it.
BODY_RATE_LIMIT_RAD_S = 200.0
_RATE_LIMIT_SQ = BODY_RATE_LIMIT_RAD_S**2


def report_divergence_to_stderr(time_us: int, count: int) -> None:
    """Default `on_divergence`: one stderr line for the first divergence (later ones counted)."""
    if count == 1:
        print(
            f"sim: physics diverged at t={time_us * 1e-6:.4f} s; vehicle reset to spawn",
            file=sys.stderr,
            flush=True,
        )


def reset_to_spawn(model, spawn_alt_m: float, *, motors_stopped: bool) -> None:
    """Restart `model` at `spawn_alt_m` (m above ground) at rest, model time 0.

    Mid-air spawns start with the rotors at hover speed (the physics' trim) unless
    `motors_stopped`. Shared by the HIL world and the JSON SITL face so both reset alike.
    """
    if motors_stopped:
        model.reset(spawn_alt_m, motor_omega_rad_s=(0.0, 0.0, 0.0, 0.0))
    else:
        model.reset(spawn_alt_m)


def state_diverged(state: Truth) -> bool:
    """True if `state` holds a non-finite number or a body rate beyond the physical limit."""
    buf = getattr(state, "buf", None)
    if buf is not None:
        finite = bool(np.isfinite(buf).all())
    else:
        finite = all(
            bool(np.isfinite(np.asarray(getattr(state, name), dtype=float)).all())
            for name in (
                "pos_ned_m",
                "vel_ned_m_s",
                "q_wxyz",
                "omega_frd_rad_s",
                "motor_omega_rad_s",
                "battery_voltage_v",
                "battery_current_a",
            )
        )
    if not finite:
        return True
    omega = state.omega_frd_rad_s
    return float(np.dot(omega, omega)) > BODY_RATE_LIMIT_RAD_S**2


@njit(
    types.Tuple((types.boolean, types.float64, types.float64))(types.float64[::1], types.float64),
    cache=True,
)
def _view_health(buf, rate_limit_sq: float):
    """(diverged, battery_a, battery_v) of a view vector: `state_diverged` in one pass.

    Diverged = a non-finite number anywhere in `buf` or |body rate|^2 > rate_limit_sq.
    """
    finite = True
    for k in range(buf.shape[0]):
        if not math.isfinite(buf[k]):
            finite = False
    p = buf[L.V_OMEGA]
    q = buf[L.V_OMEGA + 1]
    r = buf[L.V_OMEGA + 2]
    diverged = not finite or p * p + q * q + r * r > rate_limit_sq
    return diverged, buf[L.V_BATT_I], buf[L.V_BATT_V]


# the kernel's compiled wrapper without the dispatcher's type resolution (sim.physics.entry):
# `SimWorld.step` passes only its own view buffer (C-contiguous float64, N_VIEW)
_view_health_entry = entry_point(_view_health)


def substeps_per_step(physics_rate_hz: float, step_us: int) -> int:
    """Integer RK4 sub-steps per sensor step: the physics rate rounded up (see module doc)."""
    if not (math.isfinite(physics_rate_hz) and physics_rate_hz > 0.0):
        raise ValueError(f"physics rate must be > 0 Hz, got {physics_rate_hz!r}")
    return max(1, math.ceil(physics_rate_hz * step_us * 1e-6 - 1e-9))


def stop_step_for(stop_at_s: float, step_us: int) -> int:
    """The step count at which the world holds for a stop time of `stop_at_s` (0 = never).

    The first step whose time is at or after the stop time, with half a float32 ulp of slack:
    SIM_STOP_AT travels as float32, so 1.1 s arrives as 1.10000002 s and must still stop at the
    1.1 s step, not one step later. Exact for stop times on the step grid while one float32 ulp
    is below one step (up to 32768 s at 400 Hz). A stop time that is not on the grid holds at
    the next step after it.
    """
    if not (math.isfinite(stop_at_s) and stop_at_s >= 0.0):
        raise ValueError(f"stop time must be >= 0 s, got {stop_at_s!r}")
    if stop_at_s == 0.0:
        return 0
    half_ulp_s = 0.5 * float(np.spacing(np.float32(stop_at_s)))
    return max(1, math.ceil((stop_at_s - half_ulp_s) * 1e6 / step_us))


def step_us_for_rate(sensor_rate_hz: float) -> int:
    """Sensor period in integer microseconds for `sensor_rate_hz` (must divide to >= 100 µs)."""
    if not (math.isfinite(sensor_rate_hz) and 1.0 <= sensor_rate_hz <= 10_000.0):
        raise ValueError(f"sensor rate must be in [1, 10000] Hz, got {sensor_rate_hz!r}")
    return round(1e6 / sensor_rate_hz)


class SimWorld:
    """Vehicle + sensors + parameters, advanced in fixed integer-µs steps.

    `apply_wind(params)` is called whenever a SIM_WIND_* parameter changes (the CLI binds it to
    the physics' `set_wind`); disturbance, GPS and noise parameters are applied here.
    `on_divergence(time_us, count)` is called after each diverged step (see the module doc;
    None = silent); `divergences` counts them.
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
        on_divergence=report_divergence_to_stderr,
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
        self.on_divergence = on_divergence
        self.divergences = 0
        self.steps = 0
        # battery charge / energy drawn, the step and the divergence limit: one vector, which
        # the lockstep kernel (sim.lockstep_kernel) updates in place (W_* indices there)
        self._wst = np.zeros(6)
        self._wst[2] = self.step_us * 1e-6
        self._wst[3] = _RATE_LIMIT_SQ
        self.stop_step = 0
        if self.spawn_motors_stopped:
            model.reset(self.spawn_alt_m, motor_omega_rad_s=(0.0, 0.0, 0.0, 0.0))
        self._fast = all(hasattr(model, n) for n in ("advance_fast", "view", "outputs_into"))
        self._view = model.view() if self._fast else None
        self._state = self._view if self._fast else model.state()
        self.apply_all_params()

    @property
    def consumed_mah(self) -> float:
        """Battery charge drawn since the last reset, mAh."""
        return float(self._wst[0])

    @consumed_mah.setter
    def consumed_mah(self, value: float) -> None:
        self._wst[0] = value

    @property
    def consumed_j(self) -> float:
        """Battery energy drawn since the last reset, J."""
        return float(self._wst[1])

    @consumed_j.setter
    def consumed_j(self, value: float) -> None:
        self._wst[1] = value

    def kernel_arrays(self) -> tuple[np.ndarray, np.ndarray] | None:
        """(view vector, world vector) for the lockstep kernel (`sim.lockstep_kernel`), or None
        when the model has no fast path. The world vector's sub-step entries are set here from
        the model (`VehicleModel.kernel_arrays`); the model's arrays come from the model."""
        if not self._fast:
            return None
        return self._view.buf, self._wst

    def kernel_diverged(self) -> tuple[Truth, SensorReadings]:
        """After the lockstep kernel stepped to a diverged state (`lockstep_kernel.DIVERGED`;
        the step is counted): reset as `step` does; returns (truth, readings) of the step."""
        return self._diverged(self._view)

    def kernel_imu(self) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        """(accel, gyro) of the latest IMU sample, as the sample kernel returned them."""
        o = self.sensors._out.tolist()
        imu = _O_IMU
        return (o[imu], o[imu + 1], o[imu + 2]), (o[imu + 3], o[imu + 4], o[imu + 5])

    @property
    def time_us(self) -> int:
        """Sim time of the latest state, integer microseconds."""
        return self.steps * self.step_us

    @property
    def held(self) -> bool:
        """True while the world is paused at SIM_STOP_AT (see the module doc)."""
        return 0 < self.stop_step <= self.steps

    @property
    def stop_at_us(self) -> int:
        """Sim time at which the world holds (integer µs); 0 = never."""
        return self.stop_step * self.step_us

    @property
    def state(self) -> Truth:
        """Latest ground truth. With a fast-path model this is a live `VehicleView` that the
        next step refills: keep `.snapshot()` (or copies), not the object."""
        return self._state

    def step(self, motor_cmd_norm: Sequence[float]) -> tuple[Truth, SensorReadings]:
        """Hold `motor_cmd_norm` (4 x 0..1) for one step, then sample the sensors.

        The returned truth is valid until the next step (see `state`).
        """
        dt_s = self.step_us * 1e-6
        if self._fast:
            view = self._view
            buf = view.buf
            # any 4 numbers: the model checks them (ValueError "4 numbers" / "finite")
            self.model.advance_fast(motor_cmd_norm, dt_s, buf)
            steps = self.steps + 1
            self.steps = steps
            diverged, current_a, voltage_v = _view_health_entry(buf, _RATE_LIMIT_SQ)
            if not diverged:
                if math.isfinite(current_a):
                    wst = self._wst  # consumed mAh, J
                    wst[0] += current_a * dt_s / 3.6
                    wst[1] += current_a * voltage_v * dt_s
                return view, self.sensors.sample(view, steps * self.step_us)
            state = view
        else:
            state = self.model.advance(motor_cmd_norm, dt_s)
            self.steps += 1
        self._state = state
        if state_diverged(state):
            return self._diverged(state)
        current_a = float(state.battery_current_a)
        if math.isfinite(current_a):
            self.consumed_mah += current_a * dt_s / 3.6
            self.consumed_j += current_a * float(state.battery_voltage_v) * dt_s
        return state, self.sensors.sample(state, self.time_us)

    def _diverged(self, state: Truth) -> tuple[Truth, SensorReadings]:
        """A step ended in a diverged `state`: count it, reset to spawn, report, sample."""
        self._state = state
        self.divergences += 1
        self.reset_vehicle()
        state = self._state
        if self.on_divergence is not None:
            self.on_divergence(self.time_us, self.divergences)
        return state, self.sensors.sample(state, self.time_us)

    def reset_vehicle(self) -> None:
        """Put the vehicle back at the spawn point at rest (sim time keeps running forward).

        Mid-air spawns start with the rotors at hover speed (the physics' trim) unless
        `spawn_motors_stopped`.
        """
        reset_to_spawn(self.model, self.spawn_alt_m, motors_stopped=self.spawn_motors_stopped)
        if self._fast:
            self.model.outputs_into(self._view.buf)
        else:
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
        self._apply_stop_at()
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
        elif name == "SIM_STOP_AT":
            self._apply_stop_at()
        elif name != "SIM_SPEEDUP":
            self._apply_sensor_params()

    def _apply_stop_at(self) -> None:
        self.stop_step = stop_step_for(self.params.get("SIM_STOP_AT"), self.step_us)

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
