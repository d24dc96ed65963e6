"""The fcu's estimator: attitude filter + position Kalman filter + health, or SITL truth.

`Estimator.update(frame, dt_s)` runs once per HIL_SENSOR. The EKF origin is the first good GPS
fix (3D, >= GPS_MIN_SATS, eph <= EK3_GPS_CHECK_H); height comes from the barometer relative to
its first reading. AHRS_EKF_TYPE = 10 bypasses the filters and reports the simulator truth
(HIL_STATE_QUATERNION), like ArduPilot's SITL "EKF type 10", for debugging controllers.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from fcu.core.control.pid import lowpass_alpha
from fcu.core.estimator.attitude import AttitudeFilter
from fcu.core.estimator.geodesy import lla_to_ne_m, ne_m_to_lla, pressure_to_altitude_m
from fcu.core.estimator.navstate import NavHealth, NavState
from fcu.core.estimator.position import PositionFilter
from fcu.core.geometry import (
    GRAVITY_M_S2,
    Vec3,
    quat_from_euler,
    quat_multiply,
    quat_normalize,
    quat_rotate,
    quat_to_euler,
)
from fcu.core.sensors import SensorFrame

_NAN = float("nan")
SENSOR_TIMEOUT_US = 500_000
GPS_TIMEOUT_US = 1_000_000
ATTITUDE_SETTLE_S = 0.5
HORIZ_POS_MAX_STD_M = 5.0


@dataclass(frozen=True, slots=True)
class EstimatorConfig:
    """Estimator parameters in SI."""

    use_truth: bool = False
    ahrs_rp_p: float = 0.2
    ahrs_yaw_p: float = 0.2
    ahrs_gyro_bias_i: float = 0.01
    declination_rad: float = 0.0
    gyro_filter_hz: float = 40.0
    gps_delay_s: float = 0.0
    accel_noise_m_s2: float = 0.35
    accel_bias_noise_m_s3: float = 0.003
    baro_noise_m: float = 0.5
    gps_pos_noise_m: float = 0.5
    gps_vel_noise_m_s: float = 0.3
    gps_veld_noise_m_s: float = 0.5
    gps_max_eph_m: float = 2.5
    gps_min_sats: int = 6


def _finite3(v: object) -> bool:
    try:
        return (
            len(v) == 3  # type: ignore[arg-type]
            and math.isfinite(v[0]) and math.isfinite(v[1]) and math.isfinite(v[2])  # type: ignore[index]
        )  # fmt: skip
    except TypeError:
        return False


class Estimator:
    """Attitude + position estimation with health flags; pure (time comes from the samples)."""

    def __init__(self, config: EstimatorConfig) -> None:
        self.cfg = config
        self.attitude = AttitudeFilter(
            config.ahrs_rp_p, config.ahrs_yaw_p, config.ahrs_gyro_bias_i, config.declination_rad
        )
        self.position = PositionFilter(config.accel_noise_m_s2, config.accel_bias_noise_m_s3)
        self.origin: tuple[float, float, float] | None = None  # lat, lon, alt_amsl
        self._baro_ref_m: float | None = None
        self._last_imu_us = -(10**12)
        self._last_baro_us = -(10**12)
        self._last_mag_us = -(10**12)
        self._last_gps_good_us = -(10**12)
        self._last_gps_fused_us = -(10**12)
        self._last_truth_us = -(10**12)
        self._gyro_filt: Vec3 = (0.0, 0.0, 0.0)
        self._gyro: Vec3 = (0.0, 0.0, 0.0)
        self._accel: Vec3 = (0.0, 0.0, -GRAVITY_M_S2)
        self._gps_vel_prev: tuple[int, Vec3] | None = None
        self._gps_accel: Vec3 = (0.0, 0.0, 0.0)
        self._accel_ned: Vec3 = (0.0, 0.0, 0.0)
        self.gps_fix_type = 0
        self.gps_satellites = 0
        self.baro_alt_m = _NAN
        self.state = self._empty_state(0)

    def configure(self, config: EstimatorConfig) -> None:
        """Apply new parameters (filters keep their state)."""
        self.cfg = config
        a = self.attitude
        a.kp_rp, a.kp_yaw, a.ki = config.ahrs_rp_p, config.ahrs_yaw_p, config.ahrs_gyro_bias_i
        a.declination_rad = config.declination_rad
        self.position.set_noise(config.accel_noise_m_s2, config.accel_bias_noise_m_s3)

    def shift_heading(self, delta_rad: float) -> None:
        """Rotate the attitude estimate about world down by `delta_rad` (declination changed:
        the heading jumps at once instead of converging at AHRS_YAW_P)."""
        a = self.attitude
        if a.initialised and math.isfinite(delta_rad):
            a.q_wxyz = quat_normalize(quat_multiply(quat_from_euler(0.0, 0.0, delta_rad), a.q_wxyz))

    def _empty_state(self, time_us: int) -> NavState:
        return NavState(
            time_us, (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0),
            (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), _NAN, _NAN, _NAN, False, NavHealth(),
        )  # fmt: skip

    # ------------------------------------------------------------------------------------------
    def update(self, frame: SensorFrame, dt_s: float) -> NavState:
        """Fuse one frame; returns (and stores in `state`) the new NavState."""
        t = frame.time_us
        if self.cfg.use_truth:
            self.state = self._from_truth(frame, dt_s)
            return self.state
        imu = frame.imu
        if imu is not None and _finite3(imu.gyro_frd_rad_s) and _finite3(imu.accel_frd_m_s2):
            self._gyro = imu.gyro_frd_rad_s
            self._accel = imu.accel_frd_m_s2
            self._last_imu_us = t
        cfg = self.cfg
        field = None
        mag = frame.mag
        if mag is not None and _finite3(mag.field_frd_gauss):
            n = math.sqrt(sum(c * c for c in mag.field_frd_gauss))
            if 0.05 < n < 2.0:
                field = mag.field_frd_gauss
                self._last_mag_us = t
        gps = frame.gps
        gps_good = gps is not None and self._gps_quality(gps)
        if gps_good:
            self._update_gps_accel(gps.time_us, gps.vel_ned_m_s)  # type: ignore[union-attr]
        elif t - self._last_gps_good_us > GPS_TIMEOUT_US:
            self._gps_accel = (0.0, 0.0, 0.0)
        att = self.attitude
        q = att.update(self._gyro, self._accel, field, dt_s, self._gps_accel)
        bx, by, bz = att.gyro_bias_frd_rad_s
        g = self._gyro
        omega = (g[0] - bx, g[1] - by, g[2] - bz)
        al = lowpass_alpha(cfg.gyro_filter_hz, dt_s)
        gf = self._gyro_filt
        self._gyro_filt = (
            gf[0] + al * (omega[0] - gf[0]),
            gf[1] + al * (omega[1] - gf[1]),
            gf[2] + al * (omega[2] - gf[2]),
        )
        fa = quat_rotate(q, self._accel)
        a_ned = (fa[0], fa[1], fa[2] + GRAVITY_M_S2)
        pf = self.position
        pf.predict(t, a_ned, dt_s)
        n_ax, e_ax, d_ax = pf.axes
        self._accel_ned = (a_ned[0] - n_ax.b, a_ned[1] - e_ax.b, a_ned[2] - d_ax.b)
        # --- barometer -> height ---
        baro = frame.baro
        if baro is not None and math.isfinite(baro.pressure_pa) and baro.pressure_pa > 1000.0:
            h = pressure_to_altitude_m(baro.pressure_pa)
            self.baro_alt_m = h
            if self._baro_ref_m is None:
                self._baro_ref_m = h
                d_ax.reset(0.0, 0.0, pos_var=cfg.baro_noise_m**2, vel_var=0.25, time_us=t)
                pf.clear_history()
            else:
                pf.fuse(2, 0, -(h - self._baro_ref_m), cfg.baro_noise_m**2, time_us=t)
            self._last_baro_us = t
        # --- GPS ---
        if gps is not None:
            self.gps_fix_type = gps.fix_type
            self.gps_satellites = gps.satellites
        if gps_good:
            self._fuse_gps(frame, gps)  # type: ignore[arg-type]
        self.state = self._build_state(t, q, self._gyro_filt)
        return self.state

    def _gps_quality(self, gps) -> bool:
        cfg = self.cfg
        ok = (
            gps.fix_type >= 3
            and gps.satellites >= cfg.gps_min_sats
            and math.isfinite(gps.lat_deg) and math.isfinite(gps.lon_deg)
            and math.isfinite(gps.alt_amsl_m) and _finite3(gps.vel_ned_m_s)
            and -90.0 <= gps.lat_deg <= 90.0 and -180.0 <= gps.lon_deg <= 180.0
            and (not math.isfinite(gps.eph_m) or gps.eph_m <= cfg.gps_max_eph_m)
        )  # fmt: skip
        return bool(ok)

    def _update_gps_accel(self, time_us: int, vel: Vec3) -> None:
        prev = self._gps_vel_prev
        self._gps_vel_prev = (time_us, vel)
        if prev is None:
            return
        dt = (time_us - prev[0]) * 1e-6
        if not 0.02 < dt < 1.0:
            return
        raw = tuple((vel[i] - prev[1][i]) / dt for i in range(3))
        a = dt / (dt + 1.0 / (2.0 * math.pi * 2.0))
        ga = self._gps_accel
        self._gps_accel = (
            ga[0] + a * (raw[0] - ga[0]),
            ga[1] + a * (raw[1] - ga[1]),
            ga[2] + a * (raw[2] - ga[2]),
        )

    def _fuse_gps(self, frame: SensorFrame, gps) -> None:
        cfg = self.cfg
        t = frame.time_us
        pf = self.position
        self._last_gps_good_us = t
        measured_at = min(gps.time_us, t - int(cfg.gps_delay_s * 1e6))
        if self.origin is None:
            if not self.attitude.initialised:
                return
            z = pf.axes[2].p
            self.origin = (gps.lat_deg, gps.lon_deg, gps.alt_amsl_m + z)
            v = gps.vel_ned_m_s
            pos_var = max(cfg.gps_pos_noise_m, gps.eph_m if math.isfinite(gps.eph_m) else 0.0) ** 2
            for i in (0, 1):
                pf.axes[i].reset(0.0, v[i], pos_var=pos_var, vel_var=cfg.gps_vel_noise_m_s**2,
                                 time_us=t)  # fmt: skip
            pf.clear_history()
            self._last_gps_fused_us = t
            return
        lat0, lon0, alt0 = self.origin
        n, e = lla_to_ne_m(gps.lat_deg, gps.lon_deg, lat0, lon0)
        eph = gps.eph_m if math.isfinite(gps.eph_m) else cfg.gps_pos_noise_m
        r_pos = max(cfg.gps_pos_noise_m, eph) ** 2
        r_vel = cfg.gps_vel_noise_m_s**2
        pf.fuse(0, 0, n, r_pos, time_us=t, measured_at_us=measured_at)
        pf.fuse(1, 0, e, r_pos, time_us=t, measured_at_us=measured_at)
        v = gps.vel_ned_m_s
        pf.fuse(0, 1, v[0], r_vel, time_us=t, measured_at_us=measured_at)
        pf.fuse(1, 1, v[1], r_vel, time_us=t, measured_at_us=measured_at)
        pf.fuse(2, 1, v[2], cfg.gps_veld_noise_m_s**2, time_us=t, measured_at_us=measured_at)
        if t - self._last_baro_us > SENSOR_TIMEOUT_US:
            # no barometer: fall back to GPS height
            epv = gps.epv_m if math.isfinite(gps.epv_m) else 3.0
            pf.fuse(2, 0, -(gps.alt_amsl_m - alt0), max(epv, 1.0) ** 2, time_us=t,
                    measured_at_us=measured_at)  # fmt: skip
        self._last_gps_fused_us = t

    def _build_state(self, t: int, q, omega: Vec3) -> NavState:
        cfg = self.cfg
        att = self.attitude
        n_ax, e_ax, d_ax = self.position.axes
        origin = self.origin
        pos = (n_ax.p, e_ax.p, d_ax.p) if origin is not None else (0.0, 0.0, d_ax.p)
        vel = (n_ax.v, e_ax.v, d_ax.v) if origin is not None else (0.0, 0.0, d_ax.v)
        if origin is not None:
            lat, lon = ne_m_to_lla(pos[0], pos[1], origin[0], origin[1])
            alt = origin[2] - pos[2]
        else:
            lat = lon = alt = _NAN
        imu_ok = t - self._last_imu_us <= SENSOR_TIMEOUT_US
        gps_ok = t - self._last_gps_good_us <= GPS_TIMEOUT_US
        n_ax.propagate_covariance(t)
        e_ax.propagate_covariance(t)
        horiz_ok = (
            origin is not None
            and t - self._last_gps_fused_us <= GPS_TIMEOUT_US
            and max(n_ax.p00, e_ax.p00) < HORIZ_POS_MAX_STD_M**2
        )
        vert_ok = self._baro_ref_m is not None and (
            t - self._last_baro_us <= SENSOR_TIMEOUT_US or horiz_ok
        )
        health = NavHealth(
            attitude_ok=att.initialised and att.age_s >= ATTITUDE_SETTLE_S and imu_ok,
            horiz_pos_ok=bool(horiz_ok) and imu_ok,
            vert_ok=vert_ok and imu_ok,
            gps_ok=gps_ok,
            mag_ok=t - self._last_mag_us <= SENSOR_TIMEOUT_US,
        )
        del cfg
        return NavState(
            t, q, quat_to_euler(q), omega, pos, vel, self._accel_ned, lat, lon, alt,
            origin is not None, health,
        )  # fmt: skip

    # ------------------------------------------------------------------------------------------
    def _from_truth(self, frame: SensorFrame, dt_s: float) -> NavState:
        t = frame.time_us
        truth = frame.truth
        prev = self.state
        if frame.gps is not None:
            self.gps_fix_type = frame.gps.fix_type
            self.gps_satellites = frame.gps.satellites
        if truth is None:
            # hold the last truth; health lapses after the timeout
            ok = t - self._last_truth_us <= SENSOR_TIMEOUT_US
            h = NavHealth(ok, ok, ok, ok, ok) if self._last_truth_us >= 0 else NavHealth()
            return NavState(
                t, prev.q_wxyz, prev.euler_rad, prev.omega_frd_rad_s, prev.pos_ned_m,
                prev.vel_ned_m_s, prev.accel_ned_m_s2, prev.lat_deg, prev.lon_deg,
                prev.alt_amsl_m, prev.origin_set, h,
            )  # fmt: skip
        q = quat_normalize(truth.q_wxyz)
        if self.origin is None:
            self.origin = (truth.lat_deg, truth.lon_deg, truth.alt_amsl_m)
        lat0, lon0, alt0 = self.origin
        n, e = lla_to_ne_m(truth.lat_deg, truth.lon_deg, lat0, lon0)
        fa = quat_rotate(q, truth.accel_frd_m_s2)
        self._last_truth_us = t
        self._last_baro_us = t
        del dt_s
        return NavState(
            t, q, quat_to_euler(q), truth.omega_frd_rad_s, (n, e, alt0 - truth.alt_amsl_m),
            truth.vel_ned_m_s, (fa[0], fa[1], fa[2] + GRAVITY_M_S2), truth.lat_deg,
            truth.lon_deg, truth.alt_amsl_m, True, NavHealth(True, True, True, True, True),
        )  # fmt: skip
