"""The fcu's estimator: attitude filter + position Kalman filter + health, or SITL truth.

`Estimator.update(frame, dt_s)` runs once per HIL_SENSOR. The EKF origin is the first good GPS
fix (3D, >= GPS_MIN_SATS, eph <= EK3_GPS_CHECK_H); height comes from the barometer relative to
its first reading. AHRS_EKF_TYPE = 10 bypasses the filters and reports the simulator truth
(HIL_STATE_QUATERNION), like ArduPilot's SITL "EKF type 10", for debugging controllers.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from itertools import product

import numpy as np
from numba import boolean, float64, njit, types

from fcu.core import geometry_jit as gj
from fcu.core.control.pid import lowpass_alpha
from fcu.core.estimator import attitude as att_layout
from fcu.core.estimator import position as pos_layout
from fcu.core.estimator.attitude import AttitudeFilter, attitude_filter_step
from fcu.core.estimator.geodesy import lla_to_ne_m, ne_m_to_lla, pressure_to_altitude_m
from fcu.core.estimator.navstate import NavHealth, NavState
from fcu.core.estimator.position import (
    AXIS_SIZE,
    PositionFilter,
    axis_propagate,
    filter_fuse,
    filter_predict,
)
from fcu.core.frozen_build import positional_builder
from fcu.core.geometry import (
    GRAVITY_M_S2,
    Vec3,
    quat_from_euler,
    quat_multiply,
    quat_normalize,
    quat_rotate,
    quat_to_euler,
    tilt_rad,
)
from fcu.core.kernel_entry import entry_point
from fcu.core.sensors import SensorFrame

_NAN = float("nan")
SENSOR_TIMEOUT_US = 500_000
GPS_TIMEOUT_US = 1_000_000
ATTITUDE_SETTLE_S = 0.5
HORIZ_POS_MAX_STD_M = 5.0

# Layout of the Estimator's own float64 array (the filters keep theirs).
GYRO, ACCEL, GYRO_FILT, GPS_ACCEL, GYRO_HZ, ORIGIN_SET, LAT0, LON0, ALT0, ACCEL_NED = (
    0, 3, 6, 9, 12, 13, 14, 15, 16, 17,
)  # fmt: skip
# when each sensor was last used (sim µs, as float64: exact below 2**53) and whether the
# barometer height reference is set: the kernel computes the health flags from them
LAST_IMU, LAST_MAG, LAST_BARO, LAST_GPS_GOOD, LAST_GPS_FUSED, BARO_REF_SET = range(20, 26)
EST_SIZE = 26
NEVER_US = -1e12  # "long ago" for the LAST_* times
# One buffer holds the attitude filter's, the position filter's and the Estimator's own arrays
# (views into it), so the 400 Hz kernel takes one state array (each array argument costs the
# call ~0.15 µs to unbox) plus the position history ring.
O_ATT = 0
O_PF = O_ATT + att_layout.ATT_FILTER_SIZE
O_EST = O_PF + pos_layout.PF_SIZE
STATE_SIZE = O_EST + EST_SIZE
HORIZ_POS_MAX_VAR_M2 = HORIZ_POS_MAX_STD_M**2
# Health flags are a handful of bools: one shared NavHealth per combination, none built per
# step, indexed by the flags as bits (attitude 1, horiz 2, vert 4, gps 8, mag 16).
_HEALTH = tuple(NavHealth(*reversed(bits)) for bits in product((False, True), repeat=5))
_HEALTH_OF_BITS = {float(bits): health for bits, health in enumerate(_HEALTH)}  # kernel's float
_ne_m_to_lla = njit(cache=True)(ne_m_to_lla)
_A_Q, _A_BIAS, _A_INIT, _A_AGE = att_layout.Q, att_layout.BIAS, att_layout.INIT, att_layout.AGE
_P, _V, _B, _P00 = pos_layout.P, pos_layout.V, pos_layout.B, pos_layout.P00


@njit(cache=True)
def health_bits(att: np.ndarray, n_p00: float, e_p00: float, s: np.ndarray,
                time_us: float) -> float:  # fmt: skip
    """The estimator health flags as bits (attitude 1, horiz 2, vert 4, gps 8, mag 16; see
    `_HEALTH`) at `time_us` from the LAST_* sensor times, the attitude filter's settling and
    the N/E position variances (m², already propagated to `time_us`)."""
    imu_ok = time_us - s[LAST_IMU] <= SENSOR_TIMEOUT_US
    horiz_ok = (
        imu_ok and s[ORIGIN_SET] != 0.0 and time_us - s[LAST_GPS_FUSED] <= GPS_TIMEOUT_US
        and n_p00 < HORIZ_POS_MAX_VAR_M2 and e_p00 < HORIZ_POS_MAX_VAR_M2
    )  # fmt: skip
    bits = 0.0
    if imu_ok:
        if att[_A_INIT] != 0.0 and att[_A_AGE] >= ATTITUDE_SETTLE_S:
            bits = 1.0
        if horiz_ok:
            bits += 2.0
        if s[BARO_REF_SET] != 0.0 and (
            horiz_ok or time_us - s[LAST_BARO] <= SENSOR_TIMEOUT_US
        ):  # fmt: skip
            bits += 4.0
    if time_us - s[LAST_GPS_GOOD] <= GPS_TIMEOUT_US:
        bits += 8.0
    if time_us - s[LAST_MAG] <= SENSOR_TIMEOUT_US:
        bits += 16.0
    return bits


@njit(cache=True)
def estimator_outputs(att: np.ndarray, pf: np.ndarray, s: np.ndarray, time_us: float) -> tuple:
    """The numbers a NavState needs: the tuples q (4), euler (3), ω (3), pos (3), vel (3),
    kinematic accel NED (3) as NavState holds them, then the floats lat, lon, alt, the health
    bits (`health_bits`), cos(tilt) (as cos(geometry.tilt_rad(q))). Propagates the N/E
    covariance to `time_us` (for the health check)."""
    n, e, d = pf[0:AXIS_SIZE], pf[AXIS_SIZE : 2 * AXIS_SIZE], pf[2 * AXIS_SIZE : 3 * AXIS_SIZE]
    qw, qx, qy, qz = att[_A_Q], att[_A_Q + 1], att[_A_Q + 2], att[_A_Q + 3]
    roll, pitch, yaw = gj.quat_to_euler(qw, qx, qy, qz)
    if s[ORIGIN_SET] != 0.0:
        pn, pe, vn, ve = n[_P], e[_P], n[_V], e[_V]
        lat, lon = _ne_m_to_lla(pn, pe, s[LAT0], s[LON0])
        alt = s[ALT0] - d[_P]
    else:
        pn = pe = vn = ve = 0.0
        lat = lon = alt = np.nan
    axis_propagate(n, time_us)
    axis_propagate(e, time_us)
    return (
        (qw, qx, qy, qz), (roll, pitch, yaw), (s[GYRO_FILT], s[GYRO_FILT + 1], s[GYRO_FILT + 2]),
        (pn, pe, d[_P]), (vn, ve, d[_V]), (s[ACCEL_NED], s[ACCEL_NED + 1], s[ACCEL_NED + 2]),
        lat, lon, alt, health_bits(att, n[_P00], e[_P00], s, time_us),
        math.cos(math.acos(gj.clamp(1.0 - 2.0 * (qx * qx + qy * qy), -1.0, 1.0))),
    )  # fmt: skip


_A = float64[::1]
_F, _B3 = float64, types.UniTuple(float64, 3)
# explicit signature: one specialisation, called through its entry point (kernel_entry)
_STEP_SIGNATURE = types.Tuple(
    (types.UniTuple(float64, 4), _B3, _B3, _B3, _B3, _B3) + (float64,) * 5
)(
    _A, float64[:, ::1], _F, boolean, _F, _F, _F, _F, _F, _F, boolean, _F, _F, _F, _F, boolean,
    _F, _F, boolean,
)  # fmt: skip


@njit(_STEP_SIGNATURE, cache=True)
def estimator_step(state: np.ndarray, hist: np.ndarray, time_us: float, has_imu: bool,
                   gx: float, gy: float, gz: float, ax: float, ay: float, az: float,
                   has_mag: bool, mx: float, my: float, mz: float, dt_s: float, baro_fuse: bool,
                   baro_d_m: float, baro_var: float, baro_reset: bool) -> tuple:  # fmt: skip
    """The 400 Hz estimator: IMU (rad/s, m/s² FRD) and compass into the attitude filter, gyro
    low-pass, NED acceleration into the position filter's prediction, barometer height
    (`baro_d_m`, NED down, variance m²) fused; returns `estimator_outputs` (before GPS).
    `state` is the packed buffer (O_ATT attitude filter, O_PF position filter, O_EST own);
    the times a sample was used are kept there (LAST_*) for the health flags."""
    att, pf, s = state[O_ATT:O_PF], state[O_PF:O_EST], state[O_EST:]
    if (
        has_imu and math.isfinite(gx) and math.isfinite(gy) and math.isfinite(gz)
        and math.isfinite(ax) and math.isfinite(ay) and math.isfinite(az)
    ):  # fmt: skip
        s[GYRO], s[GYRO + 1], s[GYRO + 2] = gx, gy, gz
        s[ACCEL], s[ACCEL + 1], s[ACCEL + 2] = ax, ay, az
        s[LAST_IMU] = time_us
    field_used = False
    if has_mag and math.isfinite(mx) and math.isfinite(my) and math.isfinite(mz):
        norm = math.sqrt(mx * mx + my * my + mz * mz)
        if 0.05 < norm < 2.0:
            field_used = True
            s[LAST_MAG] = time_us
    if baro_fuse or baro_reset:
        s[LAST_BARO] = time_us
    g0, g1, g2 = s[GYRO], s[GYRO + 1], s[GYRO + 2]
    attitude_filter_step(att, g0, g1, g2, s[ACCEL], s[ACCEL + 1], s[ACCEL + 2],
                         field_used, mx, my, mz, dt_s, s[GPS_ACCEL],
                         s[GPS_ACCEL + 1], s[GPS_ACCEL + 2])  # fmt: skip
    o0, o1, o2 = g0 - att[_A_BIAS], g1 - att[_A_BIAS + 1], g2 - att[_A_BIAS + 2]
    al = lowpass_alpha(s[GYRO_HZ], dt_s)
    f0, f1, f2 = s[GYRO_FILT], s[GYRO_FILT + 1], s[GYRO_FILT + 2]
    s[GYRO_FILT] = f0 + al * (o0 - f0)
    s[GYRO_FILT + 1] = f1 + al * (o1 - f1)
    s[GYRO_FILT + 2] = f2 + al * (o2 - f2)
    qw, qx, qy, qz = att[_A_Q], att[_A_Q + 1], att[_A_Q + 2], att[_A_Q + 3]
    fa0, fa1, fa2 = gj.quat_rotate(qw, qx, qy, qz, s[ACCEL], s[ACCEL + 1], s[ACCEL + 2])
    a_d = fa2 + GRAVITY_M_S2
    filter_predict(pf, hist, time_us, fa0, fa1, a_d, dt_s)
    # kinematic acceleration, with the bias as it stood at the prediction
    s[ACCEL_NED] = fa0 - pf[_B]
    s[ACCEL_NED + 1] = fa1 - pf[AXIS_SIZE + _B]
    s[ACCEL_NED + 2] = a_d - pf[2 * AXIS_SIZE + _B]
    if baro_reset:
        # first barometer reading: height reference, D axis restarts at 0
        pos_layout.axis_reset(pf[2 * AXIS_SIZE : 3 * AXIS_SIZE], 0.0, 0.0, baro_var, 0.25,
                              time_us)  # fmt: skip
        pf[pos_layout.CORR : pos_layout.PF_SIZE] = 0.0
        s[BARO_REF_SET] = 1.0
    elif baro_fuse:
        filter_fuse(pf, hist, 2, 0, baro_d_m, baro_var, time_us, False, 0.0)
    return estimator_outputs(att, pf, s, time_us)


_estimator_step = entry_point(estimator_step)

_GPS_SIGNATURE = _STEP_SIGNATURE.return_type(
    _A, float64[:, ::1], _F, _F, _F, _F, _F, _F, _F, _F, _F, _F, boolean, _F, _F,
)  # fmt: skip


@njit(_GPS_SIGNATURE, cache=True)
def gps_fuse_step(state: np.ndarray, hist: np.ndarray, time_us: float, pos_n_m: float,
                  pos_e_m: float, vel_n_m_s: float, vel_e_m_s: float, vel_d_m_s: float,
                  pos_var: float, vel_var: float, vel_d_var: float, measured_at_us: float,
                  fuse_height: bool, pos_d_m: float, pos_d_var: float) -> tuple:  # fmt: skip
    """One GPS fix into the position filter of the packed `state` (after `estimator_step`):
    N, E position (m from the origin), N, E, D velocity (m/s), and with `fuse_height` the
    height (NED down, m) when the barometer is stale, each compared with the state the
    history held at `measured_at_us` (variances m², m²/s²); returns `estimator_outputs`.
    One call for what were six (`PositionFilter.fuse` each), same order and arithmetic."""
    att, pf, s = state[O_ATT:O_PF], state[O_PF:O_EST], state[O_EST:]
    filter_fuse(pf, hist, 0, 0, pos_n_m, pos_var, time_us, True, measured_at_us)
    filter_fuse(pf, hist, 1, 0, pos_e_m, pos_var, time_us, True, measured_at_us)
    filter_fuse(pf, hist, 0, 1, vel_n_m_s, vel_var, time_us, True, measured_at_us)
    filter_fuse(pf, hist, 1, 1, vel_e_m_s, vel_var, time_us, True, measured_at_us)
    filter_fuse(pf, hist, 2, 1, vel_d_m_s, vel_d_var, time_us, True, measured_at_us)
    if fuse_height:
        filter_fuse(pf, hist, 2, 0, pos_d_m, pos_d_var, time_us, True, measured_at_us)
    s[LAST_GPS_FUSED] = time_us
    return estimator_outputs(att, pf, s, time_us)


_gps_fuse_step = entry_point(gps_fuse_step)
_make_nav_state = positional_builder(NavState)


def _checked_imu_mag(frame: SensorFrame) -> tuple:
    """(has_imu, gyro xyz, accel xyz, has_mag, field xyz) of a frame as floats, a sample that
    is not three numbers counting as absent (the slow path of `Estimator.update`)."""
    try:
        g0, g1, g2 = (float(v) for v in frame.imu.gyro_frd_rad_s)
        a0, a1, a2 = (float(v) for v in frame.imu.accel_frd_m_s2)
        imu = (True, g0, g1, g2, a0, a1, a2)
    except (AttributeError, TypeError, ValueError, OverflowError):
        imu = (False, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    try:
        m0, m1, m2 = (float(v) for v in frame.mag.field_frd_gauss)  # type: ignore[union-attr]
        mag = (frame.mag is not None, m0, m1, m2)
    except (AttributeError, TypeError, ValueError, OverflowError):
        mag = (False, 0.0, 0.0, 0.0)
    return imu + mag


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
        self._state = np.zeros(STATE_SIZE)
        self.attitude = AttitudeFilter(
            config.ahrs_rp_p, config.ahrs_yaw_p, config.ahrs_gyro_bias_i, config.declination_rad,
            buf=self._state[O_ATT:O_PF],
        )  # fmt: skip
        self.position = PositionFilter(config.accel_noise_m_s2, config.accel_bias_noise_m_s3,
                                       buf=self._state[O_PF:O_EST])  # fmt: skip
        self._s = self._state[O_EST:]
        self._s[ACCEL + 2] = -GRAVITY_M_S2
        self._s[GYRO_HZ] = config.gyro_filter_hz
        self._baro_var_m2 = config.baro_noise_m**2
        self._origin: tuple[float, float, float] | None = None
        self._baro_ref_m: float | None = None
        self._s[LAST_IMU : LAST_GPS_FUSED + 1] = NEVER_US  # the kernel's sensor times
        self._last_gps_good_us = -(10**12)  # (mirrored in the buffer: LAST_GPS_GOOD)
        self._last_truth_us = -(10**12)
        self._gps_vel_prev: tuple[int, Vec3] | None = None
        self._gps_accel: Vec3 = (0.0, 0.0, 0.0)
        self._gps_accel_set = False  # _gps_accel is not all zero
        # the kernels' state arrays (updated in place, never replaced)
        self._pf_hist = self.position.hist
        self.gps_fix_type = 0
        self.gps_satellites = 0
        self.baro_alt_m = _NAN
        self.tilt_cos = 1.0  # cos of the angle between body down and world down
        self.state = self._empty_state(0)

    def configure(self, config: EstimatorConfig) -> None:
        """Apply new parameters (filters keep their state)."""
        self.cfg = config
        a = self.attitude
        a.kp_rp, a.kp_yaw, a.ki = config.ahrs_rp_p, config.ahrs_yaw_p, config.ahrs_gyro_bias_i
        a.declination_rad = config.declination_rad
        self.position.set_noise(config.accel_noise_m_s2, config.accel_bias_noise_m_s3)
        self._s[GYRO_HZ] = config.gyro_filter_hz
        self._baro_var_m2 = config.baro_noise_m**2

    @property
    def origin(self) -> tuple[float, float, float] | None:
        """EKF origin (lat, lon deg, alt AMSL m): the first good GPS fix; None before."""
        return self._origin

    @origin.setter
    def origin(self, origin: tuple[float, float, float] | None) -> None:
        self._origin = origin
        s = self._s
        s[ORIGIN_SET] = 0.0 if origin is None else 1.0
        if origin is not None:
            s[LAT0], s[LON0], s[ALT0] = origin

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
            self.tilt_cos = math.cos(tilt_rad(self.state.q_wxyz))
            return self.state
        imu = frame.imu
        # the values go to the kernel as they are (its entry point converts ints and numpy
        # scalars to float64); anything it cannot take is sorted out in `_checked_imu_mag`
        try:
            g0, g1, g2 = imu.gyro_frd_rad_s  # type: ignore[union-attr]
            a0, a1, a2 = imu.accel_frd_m_s2  # type: ignore[union-attr]
            has_imu = True
        except (AttributeError, TypeError, ValueError):
            has_imu = False
            g0 = g1 = g2 = a0 = a1 = a2 = 0.0
        mag = frame.mag
        has_mag = False
        m0 = m1 = m2 = 0.0
        if mag is not None:
            try:
                m0, m1, m2 = mag.field_frd_gauss
                has_mag = True
            except (AttributeError, TypeError, ValueError):
                m0 = m1 = m2 = 0.0
        gps = frame.gps
        gps_good = gps is not None and self._gps_quality(gps)
        if gps_good:
            self._update_gps_accel(gps.time_us, gps.vel_ned_m_s)  # type: ignore[union-attr]
        elif self._gps_accel_set and t - self._last_gps_good_us > GPS_TIMEOUT_US:
            self._set_gps_accel((0.0, 0.0, 0.0))
        # --- barometer -> height (fused in the kernel, after the prediction) ---
        baro = frame.baro
        baro_fuse = baro_reset = False
        baro_d = 0.0
        if baro is not None and math.isfinite(baro.pressure_pa) and baro.pressure_pa > 1000.0:
            h = pressure_to_altitude_m(baro.pressure_pa)
            self.baro_alt_m = h
            if self._baro_ref_m is None:
                self._baro_ref_m = h
                baro_reset = True
            else:
                baro_fuse = True
                baro_d = -(h - self._baro_ref_m)
        try:
            out = _estimator_step(
                self._state, self._pf_hist, t, has_imu, g0, g1, g2, a0, a1, a2, has_mag, m0, m1,
                m2, dt_s, baro_fuse, baro_d, self._baro_var_m2, baro_reset,
            )  # fmt: skip
        except (TypeError, ValueError, OverflowError):  # a sample the kernel cannot take
            has_imu, g0, g1, g2, a0, a1, a2, has_mag, m0, m1, m2 = _checked_imu_mag(frame)
            out = _estimator_step(
                self._state, self._pf_hist, float(t), has_imu, g0, g1, g2, a0, a1, a2, has_mag,
                m0, m1, m2, float(dt_s), baro_fuse, baro_d, self._baro_var_m2, baro_reset,
            )  # fmt: skip
        # --- GPS ---
        if gps is not None:
            self.gps_fix_type = gps.fix_type
            self.gps_satellites = gps.satellites
        if gps_good:
            out = self._fuse_gps(frame, gps)  # type: ignore[arg-type]
        q, euler, omega, pos, vel, accel, lat, lon, alt, bits, self.tilt_cos = out
        health = _HEALTH_OF_BITS[bits]
        nav = self.state = _make_nav_state(t, q, euler, omega, pos, vel, accel, lat, lon, alt,
                                           self._origin is not None, health)  # fmt: skip
        return nav

    def _set_gps_accel(self, accel_ned_m_s2: Vec3) -> None:
        self._gps_accel = accel_ned_m_s2
        self._gps_accel_set = accel_ned_m_s2 != (0.0, 0.0, 0.0)
        self._s[GPS_ACCEL : GPS_ACCEL + 3] = accel_ned_m_s2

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
        self._set_gps_accel(
            (
                ga[0] + a * (raw[0] - ga[0]),
                ga[1] + a * (raw[1] - ga[1]),
                ga[2] + a * (raw[2] - ga[2]),
            )
        )

    def _fuse_gps(self, frame: SensorFrame, gps) -> tuple:
        """A good fix: sets the origin (the first) or fuses it; returns `estimator_outputs`."""
        cfg = self.cfg
        t = frame.time_us
        pf = self.position
        self._last_gps_good_us = t
        self._s[LAST_GPS_GOOD] = t
        measured_at = min(gps.time_us, t - int(cfg.gps_delay_s * 1e6))
        if self.origin is None:
            if not self.attitude.initialised:
                return estimator_outputs(self.attitude.a, pf.f, self._s, float(t))
            z = pf.axes[2].p
            self.origin = (gps.lat_deg, gps.lon_deg, gps.alt_amsl_m + z)
            v = gps.vel_ned_m_s
            pos_var = max(cfg.gps_pos_noise_m, gps.eph_m if math.isfinite(gps.eph_m) else 0.0) ** 2
            for i in (0, 1):
                pf.axes[i].reset(0.0, v[i], pos_var=pos_var, vel_var=cfg.gps_vel_noise_m_s**2,
                                 time_us=t)  # fmt: skip
            pf.clear_history()
            self._s[LAST_GPS_FUSED] = t
            return estimator_outputs(self.attitude.a, pf.f, self._s, float(t))
        lat0, lon0, alt0 = self.origin
        n, e = lla_to_ne_m(gps.lat_deg, gps.lon_deg, lat0, lon0)
        eph = gps.eph_m if math.isfinite(gps.eph_m) else cfg.gps_pos_noise_m
        r_pos = max(cfg.gps_pos_noise_m, eph) ** 2
        v = gps.vel_ned_m_s
        # no barometer: fall back to GPS height
        fuse_height = t - self._s[LAST_BARO] > SENSOR_TIMEOUT_US
        height_d = height_var = 0.0
        if fuse_height:
            epv = gps.epv_m if math.isfinite(gps.epv_m) else 3.0
            height_d, height_var = -(gps.alt_amsl_m - alt0), max(epv, 1.0) ** 2
        return _gps_fuse_step(
            self._state, self._pf_hist, float(t), n, e, float(v[0]), float(v[1]), float(v[2]),
            r_pos, cfg.gps_vel_noise_m_s**2, cfg.gps_veld_noise_m_s**2, float(measured_at),
            fuse_height, height_d, height_var,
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
        self._s[LAST_BARO] = t
        del dt_s
        return NavState(
            t, q, quat_to_euler(q), truth.omega_frd_rad_s, (n, e, alt0 - truth.alt_amsl_m),
            truth.vel_ned_m_s, (fa[0], fa[1], fa[2] + GRAVITY_M_S2), truth.lat_deg,
            truth.lon_deg, truth.alt_amsl_m, True, NavHealth(True, True, True, True, True),
        )  # fmt: skip
