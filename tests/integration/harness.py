"""Closed loop in one process, no sockets: sim.physics VehicleModel + sim.sensors SensorSuite
feeding fcu.core.Autopilot at 400 Hz, the way the HIL link would (SI units, sim time)."""

from __future__ import annotations

import math

import numpy as np

from fcu.core import Autopilot, ParameterStore
from fcu.core.sensors import (
    make_baro_sample,
    make_battery_sample,
    make_gps_sample,
    make_imu_sample,
    make_mag_sample,
    make_sensor_frame,
    make_truth_sample,
)
from sim.geo import CMAC_HOME, GeoPoint
from sim.physics import VehicleModel, WindConfig, load_airframe
from sim.sensors import SensorConfig, SensorSuite

LOOP_HZ = 400
DT_S = 1.0 / LOOP_HZ


class Loop:
    """One vehicle: physics + sensors + autopilot, stepped in sim time."""

    def __init__(self, airframe: str = "kisilowski2020", *, seed: int = 1, noiseless: bool = False,
                 wind: WindConfig | None = None, params: ParameterStore | None = None,
                 frame: str | None = None) -> None:  # fmt: skip
        af = load_airframe(airframe)
        self.model = VehicleModel(af, seed=seed, wind=wind, spawn_alt_m=0.0)
        home = GeoPoint(*CMAC_HOME)
        cfg = SensorConfig.noiseless() if noiseless else SensorConfig()
        self.sensors = SensorSuite(cfg, np.random.default_rng(seed + 1000), home)
        self.params = params if params is not None else ParameterStore()
        f = self.sensors.mag_field_ned_gauss
        self.params.set("COMPASS_DEC", math.atan2(float(f[1]), float(f[0])), save=False)
        self.frame = frame or ("+" if af.frame == "+" else "X")
        self.ap = Autopilot(self.params, frame=self.frame)
        self._truth_on = self.params.get("AHRS_EKF_TYPE") == 10
        self.params.subscribe(self._on_param_change)
        self.cmd = (0.0, 0.0, 0.0, 0.0)
        self.state = self.model.state()
        self.time_us = 0
        self.texts: list[tuple[int, str]] = []
        self.home = home

    def _on_param_change(self, name: str, value: float) -> None:
        if name == "AHRS_EKF_TYPE":
            self._truth_on = value == 10

    def step(self) -> None:
        """One 2.5 ms control cycle: advance physics with the last command, sample, run fcu."""
        self.state = self.model.advance(self.cmd, DT_S)
        self.time_us += 2500
        t = self.time_us
        r = self.sensors.sample(self.state, t)
        s = self.state
        gps = None
        if r.gps_updated and r.gps is not None:
            g = r.gps
            gps = make_gps_sample(g.measured_at_us, g.fix_type, g.lat_deg, g.lon_deg,
                                  g.alt_amsl_m, g.vel_ned_m_s, g.eph_m, g.epv_m,
                                  g.satellites)  # fmt: skip
        truth = None
        if self._truth_on:
            geo = self.sensors.frame.ned_to_geodetic(s.pos_ned_m)
            truth = make_truth_sample(
                t, tuple(float(v) for v in s.q_wxyz), tuple(float(v) for v in s.omega_frd_rad_s),
                geo.lat_deg, geo.lon_deg, geo.alt_amsl_m, tuple(float(v) for v in s.vel_ned_m_s),
                tuple(float(v) for v in s.specific_force_frd_m_s2),
            )  # fmt: skip
        # the samples are built positionally (fcu.core.sensors.make_*: no dataclass __init__)
        baro = mag = battery = None
        if r.baro_updated:
            baro = make_baro_sample(t, r.baro.pressure_pa, r.baro.temperature_c)
        if r.mag_updated:
            mag = make_mag_sample(t, r.mag.field_frd_gauss)
        if t % 100_000 == 0:
            battery = make_battery_sample(t, s.battery_voltage_v, s.battery_current_a,
                                          100.0 * s.battery_soc)  # fmt: skip
        imu = make_imu_sample(t, r.imu.accel_frd_m_s2, r.imu.gyro_frd_rad_s)
        frame = make_sensor_frame(t, imu, baro, mag, gps, battery, truth)
        out = self.ap.step(frame)
        self.cmd = out.motor_cmd_norm
        if self.ap.statustext_pending:
            self.texts.extend(self.ap.drain_statustext())

    def run(self, seconds: float, each=None) -> None:
        """Step for `seconds` of sim time, calling `each(loop)` after every step if given."""
        for _ in range(round(seconds * LOOP_HZ)):
            self.step()
            if each is not None:
                each(self)

    @property
    def alt_m(self) -> float:
        """True height above the ground/home (m)."""
        return -float(self.state.pos_ned_m[2])

    @property
    def euler_rad(self) -> tuple[float, float, float]:
        """True roll, pitch, yaw."""
        w, x, y, z = (float(v) for v in self.state.q_wxyz)
        roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
        pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
        yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
        return roll, pitch, yaw

    def wait_ready(self, timeout_s: float = 10.0) -> None:
        """Run until the estimator has a position (pre-arm passes)."""
        for _ in range(round(timeout_s * LOOP_HZ)):
            self.step()
            if self.ap.status.health.horiz_pos_ok and self.ap.estimator.attitude.age_s > 2.0:
                return
        raise AssertionError(f"estimator not ready: {self.ap.prearm_failures()}")
