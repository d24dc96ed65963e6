"""Simulated sensors: IMU, barometer, magnetometer and GPS from the physics' ground truth.

Pure: `SensorSuite.sample(state, time_us)` turns a `VehicleState` into noisy readings using only
its explicit `numpy.random.Generator`; no I/O, no wall clock. Each sensor has its own rate and
is due when `time_us` reaches its next sample time (integer microseconds, so 400/100/50/10 Hz
schedules never drift). `SensorReadings` carries the latest value of every sensor and says
which of them updated on this call.

Models (defaults are ArduPilot-SITL-like, per-sample standard deviations as ArduPilot's SIM_*
parameters define them):
- IMU: truth specific force (FRD, m/s^2) and body rates (rad/s) + turn-on bias + bias random walk
  (bias += sigma_walk sqrt(dt) N(0,1)) + white noise + vibration noise whose standard deviation
  is proportional to the mean rotor speed (rad/s) — broadband, not a tone, so it does not alias
  at 400 Hz. Clipped to +/-16 g and +/-2000 deg/s like an ICM-20602/ICM-42688.
- Barometer: ISA troposphere pressure at altitude AMSL (eq. p = p0 (1 - L h / T0)^(g M / R L)),
  white noise specified in metres of altitude (ArduPilot SIM_BARO_RND), ISA temperature.
- Magnetometer: the World Magnetic Model (WMM2025 via PyPI `pygeomag`, a maintained pure-Python
  port of NOAA's model) at the home point and the configured decimal year, in gauss, rotated
  into the body frame (R^T B_ned), plus white noise. Constant over the flying field.
- GPS: position/velocity delayed by `lag_ms` through a delay buffer of truth snapshots; error =
  white noise + a first-order Gauss-Markov drift (exact discretisation a = exp(-dt/tau)), so
  the error wanders slowly like a real receiver's; eph/epv reported from the configured
  sigmas; fix loss on request (fix type NO_FIX, no satellites).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field, replace

import numpy as np

from sim.geo import GeoPoint, LocalTangentFrame
from sim.physics.state import VehicleState

G0_M_S2 = 9.80665

# ISA troposphere (ICAO Doc 7488): sea-level pressure, temperature, lapse rate, exponent g M / R L
ISA_P0_PA = 101_325.0
ISA_T0_K = 288.15
ISA_LAPSE_K_M = 0.0065
ISA_EXPONENT = 5.255_877
ISA_TROPOPAUSE_M = 11_000.0

ACCEL_RANGE_M_S2 = 16.0 * G0_M_S2
GYRO_RANGE_RAD_S = math.radians(2000.0)

# MAVLink GPS_FIX_TYPE values used on the wire
GPS_FIX_TYPE_NO_FIX = 1
GPS_FIX_TYPE_3D_FIX = 3


def isa_pressure_pa(alt_amsl_m: float) -> float:
    """ISA static pressure (Pa) at geopotential altitude AMSL (m), troposphere model."""
    h = min(alt_amsl_m, ISA_TROPOPAUSE_M)
    return ISA_P0_PA * (1.0 - ISA_LAPSE_K_M * h / ISA_T0_K) ** ISA_EXPONENT


def isa_altitude_m(pressure_pa: float) -> float:
    """Inverse of `isa_pressure_pa`: altitude AMSL (m) from static pressure (Pa)."""
    if not (math.isfinite(pressure_pa) and pressure_pa > 0.0):
        raise ValueError(f"pressure must be a positive finite number of Pa, got {pressure_pa!r}")
    return ISA_T0_K / ISA_LAPSE_K_M * (1.0 - (pressure_pa / ISA_P0_PA) ** (1.0 / ISA_EXPONENT))


def isa_temperature_c(alt_amsl_m: float) -> float:
    """ISA temperature (deg C) at altitude AMSL (m), troposphere."""
    h = min(alt_amsl_m, ISA_TROPOPAUSE_M)
    return ISA_T0_K - ISA_LAPSE_K_M * h - 273.15


def _check_rate(name: str, rate_hz: float) -> None:
    if not (math.isfinite(rate_hz) and 0.1 <= rate_hz <= 10_000.0):
        raise ValueError(f"{name} must be in [0.1, 10000] Hz, got {rate_hz!r}")


def _check_nonneg(owner: object) -> None:
    for name in owner.__dataclass_fields__:  # type: ignore[attr-defined]
        value = getattr(owner, name)
        if isinstance(value, bool) or not isinstance(value, int | float):
            continue
        if name.endswith("_hz"):
            _check_rate(f"{type(owner).__name__}.{name}", value)
        elif not (math.isfinite(value) and value >= 0.0):
            raise ValueError(
                f"{type(owner).__name__}.{name} must be finite and >= 0, got {value!r}"
            )


@dataclass(frozen=True, slots=True)
class ImuConfig:
    """IMU noise model. White noise is the per-sample standard deviation."""

    rate_hz: float = 400.0
    accel_noise_m_s2: float = 0.05  # SIM_ACC_RND
    gyro_noise_rad_s: float = math.radians(0.1)  # SIM_GYR_RND (deg/s on the wire)
    accel_bias_init_m_s2: float = 0.02  # turn-on bias sigma per axis
    gyro_bias_init_rad_s: float = math.radians(0.05)
    accel_bias_walk_m_s2_rt_s: float = 1e-3  # bias random walk sigma per sqrt(s)
    gyro_bias_walk_rad_s_rt_s: float = 3e-5
    vib_accel_m_s2_per_rad_s: float = 1e-4  # vibration sigma per rad/s of mean rotor speed
    vib_gyro_rad_s_per_rad_s: float = 2e-6

    def __post_init__(self) -> None:
        _check_nonneg(self)


@dataclass(frozen=True, slots=True)
class BaroConfig:
    """Barometer: white noise as altitude (m), like ArduPilot's SIM_BARO_RND."""

    rate_hz: float = 50.0
    alt_noise_m: float = 0.1  # SIM_BARO_RND
    temperature_noise_c: float = 0.0

    def __post_init__(self) -> None:
        _check_nonneg(self)


@dataclass(frozen=True, slots=True)
class MagConfig:
    """Magnetometer: WMM field at home for `decimal_year`, white noise in gauss."""

    rate_hz: float = 100.0
    noise_gauss: float = 0.003  # SIM_MAG_RND (mGauss on the wire)
    decimal_year: float = 2025.5  # fixed, so runs are reproducible (no wall clock)

    def __post_init__(self) -> None:
        _check_nonneg(self)
        if not 2025.0 <= self.decimal_year < 2030.0:
            raise ValueError(
                f"MagConfig.decimal_year must be in WMM2025's span, got {self.decimal_year}"
            )


@dataclass(frozen=True, slots=True)
class GpsConfig:
    """GPS receiver: rate, latency, white + slowly drifting error, reported accuracy."""

    rate_hz: float = 10.0
    lag_ms: float = 120.0  # SIM_GPS_LAG_MS (u-blox M8-like latency)
    pos_noise_h_m: float = 0.05  # white, per axis
    pos_noise_v_m: float = 0.1
    drift_h_m: float = 0.4  # Gauss-Markov steady-state sigma per axis
    drift_v_m: float = 0.7
    drift_tau_s: float = 60.0
    vel_noise_m_s: float = 0.05
    satellites: int = 16
    fix_lost: bool = False  # SIM_GPS_DISABLE

    def __post_init__(self) -> None:
        _check_nonneg(self)
        if self.drift_tau_s <= 0.0:
            raise ValueError(f"GpsConfig.drift_tau_s must be > 0, got {self.drift_tau_s}")
        if not 0 <= int(self.satellites) <= 64:
            raise ValueError(f"GpsConfig.satellites must be in [0, 64], got {self.satellites}")
        if self.lag_ms > 2000.0:
            raise ValueError(f"GpsConfig.lag_ms must be <= 2000 ms, got {self.lag_ms}")

    @property
    def eph_m(self) -> float:
        """Horizontal 1-sigma accuracy (m) implied by the noise model (per-axis RMS x sqrt 2)."""
        return math.sqrt(2.0 * (self.pos_noise_h_m**2 + self.drift_h_m**2))

    @property
    def epv_m(self) -> float:
        """Vertical 1-sigma accuracy (m) implied by the noise model."""
        return math.sqrt(self.pos_noise_v_m**2 + self.drift_v_m**2)


@dataclass(frozen=True, slots=True)
class SensorConfig:
    """All sensor models of the suite."""

    imu: ImuConfig = field(default_factory=ImuConfig)
    baro: BaroConfig = field(default_factory=BaroConfig)
    mag: MagConfig = field(default_factory=MagConfig)
    gps: GpsConfig = field(default_factory=GpsConfig)

    @staticmethod
    def noiseless() -> SensorConfig:
        """Ideal sensors (no noise, bias, drift, vibration); GPS latency kept."""
        return SensorConfig(
            imu=_NOISELESS_IMU,
            baro=BaroConfig(alt_noise_m=0.0),
            mag=MagConfig(noise_gauss=0.0),
            gps=GpsConfig(
                pos_noise_h_m=0.0,
                pos_noise_v_m=0.0,
                drift_h_m=0.0,
                drift_v_m=0.0,
                vel_noise_m_s=0.0,
            ),
        )


_NOISELESS_IMU = ImuConfig(
    accel_noise_m_s2=0.0,
    gyro_noise_rad_s=0.0,
    accel_bias_init_m_s2=0.0,
    gyro_bias_init_rad_s=0.0,
    accel_bias_walk_m_s2_rt_s=0.0,
    gyro_bias_walk_rad_s_rt_s=0.0,
    vib_accel_m_s2_per_rad_s=0.0,
    vib_gyro_rad_s_per_rad_s=0.0,
)


@dataclass(frozen=True, slots=True)
class ImuReading:
    """Accelerometer specific force (m/s^2) and gyro rate (rad/s), both body FRD."""

    accel_frd_m_s2: tuple[float, float, float]
    gyro_frd_rad_s: tuple[float, float, float]


@dataclass(frozen=True, slots=True)
class BaroReading:
    """Static pressure (Pa), the ISA altitude AMSL it implies (m), temperature (deg C)."""

    pressure_pa: float
    pressure_alt_m: float
    temperature_c: float


@dataclass(frozen=True, slots=True)
class MagReading:
    """Magnetic field in body FRD, gauss."""

    field_frd_gauss: tuple[float, float, float]


@dataclass(frozen=True, slots=True)
class GpsReading:
    """One GPS solution as a receiver reports it (already `lag_ms` old)."""

    fix_type: int  # MAVLink GPS_FIX_TYPE: 1 no fix, 3 3D
    lat_deg: float
    lon_deg: float
    alt_amsl_m: float
    vel_ned_m_s: tuple[float, float, float]
    eph_m: float
    epv_m: float
    satellites: int
    measured_at_us: int  # sim time of the truth this solution describes


@dataclass(frozen=True, slots=True)
class SensorReadings:
    """Latest value of every sensor at `time_us`, and which ones updated on this sample."""

    time_us: int
    imu: ImuReading
    baro: BaroReading
    mag: MagReading
    gps: GpsReading | None  # None until the first solution exists
    imu_updated: bool
    baro_updated: bool
    mag_updated: bool
    gps_updated: bool


class SampleSchedule:
    """Integer-microsecond sample schedule: due when time reaches the next slot (rate in Hz)."""

    __slots__ = ("next_us", "period_us")

    def __init__(self, rate_hz: float) -> None:
        self.period_us = max(1, round(1e6 / rate_hz))
        self.next_us = 0

    def due(self, time_us: int) -> bool:
        if time_us < self.next_us:
            return False
        self.next_us += self.period_us
        if self.next_us <= time_us:  # skipped slots: restart from now rather than burst
            self.next_us = time_us + self.period_us
        return True


class SensorSuite:
    """All sensors of one vehicle; `sample(state, time_us)` once per sim step.

    `rng` is the only source of randomness (seeded by the caller); `home` anchors NED to WGS-84
    and picks the magnetic field.
    """

    def __init__(self, config: SensorConfig, rng: np.random.Generator, home: GeoPoint) -> None:
        if not isinstance(rng, np.random.Generator):
            raise TypeError("rng must be a numpy.random.Generator (explicitly seeded)")
        self._rng = rng
        self.home = home
        self.frame = LocalTangentFrame(home)
        self.mag_field_ned_gauss = earth_field_ned_gauss(home, config.mag.decimal_year)
        self._config = config
        self._apply_schedules(config)
        imu = config.imu
        self._accel_bias = (rng.standard_normal(3) * imu.accel_bias_init_m_s2).tolist()
        self._gyro_bias = (rng.standard_normal(3) * imu.gyro_bias_init_rad_s).tolist()
        self._normal_buf: list[float] = []
        self._normal_pos = 0
        self._gps_drift_ned_m = np.zeros(3)
        self._gps_drift_started = False
        self._history: deque[tuple[int, np.ndarray, np.ndarray]] = deque()
        self._last_imu_us: int | None = None
        self._imu = ImuReading((0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
        self._baro = BaroReading(isa_pressure_pa(home.alt_amsl_m), home.alt_amsl_m, 15.0)
        self._mag = MagReading((0.0, 0.0, 0.0))
        self._gps: GpsReading | None = None
        self._last_gps_us: int | None = None

    @property
    def config(self) -> SensorConfig:
        """The models in force."""
        return self._config

    def _apply_schedules(self, config: SensorConfig) -> None:
        old = getattr(self, "_sched", None)
        self._sched = {
            "imu": SampleSchedule(config.imu.rate_hz),
            "baro": SampleSchedule(config.baro.rate_hz),
            "mag": SampleSchedule(config.mag.rate_hz),
            "gps": SampleSchedule(config.gps.rate_hz),
        }
        if old is not None:
            for name, sched in self._sched.items():
                sched.next_us = old[name].next_us

    def reconfigure(self, config: SensorConfig) -> None:
        """Replace the noise/rate models at run time (SIM_* params); biases and drift persist."""
        if config.mag.decimal_year != self._config.mag.decimal_year:
            self.mag_field_ned_gauss = earth_field_ned_gauss(self.home, config.mag.decimal_year)
        self._config = config
        self._apply_schedules(config)

    def set_gps_fix_lost(self, lost: bool) -> None:
        """Force GPS fix loss (True) or restore it (False)."""
        self.reconfigure(replace(self._config, gps=replace(self._config.gps, fix_lost=bool(lost))))

    def sample(self, state: VehicleState, time_us: int) -> SensorReadings:
        """Sample every due sensor from ground truth at sim time `time_us` (integer µs)."""
        cfg = self._config
        sched = self._sched
        imu_up = sched["imu"].due(time_us)
        baro_up = sched["baro"].due(time_us)
        mag_up = sched["mag"].due(time_us)
        gps_up = sched["gps"].due(time_us)
        self._record_history(state, time_us, cfg.gps)
        if imu_up:
            self._imu = self._sample_imu(state, time_us, cfg.imu)
        if baro_up:
            self._baro = self._sample_baro(state, cfg.baro)
        if mag_up:
            self._mag = self._sample_mag(state, cfg.mag)
        if gps_up:
            self._gps = self._sample_gps(time_us, cfg.gps)
        return SensorReadings(
            time_us, self._imu, self._baro, self._mag, self._gps, imu_up, baro_up, mag_up, gps_up
        )

    # --- IMU -------------------------------------------------------------------------------
    def _normals(self, n: int) -> list[float]:
        """n standard normal draws from the seeded rng, buffered (same sequence as one-by-one)."""
        buf = self._normal_buf
        i = self._normal_pos
        if i + n > len(buf):
            buf = self._normal_buf = self._rng.standard_normal(_NORMAL_BLOCK).tolist()
            i = 0
        self._normal_pos = i + n
        return buf[i : i + n]

    def _sample_imu(self, state: VehicleState, time_us: int, cfg: ImuConfig) -> ImuReading:
        # plain floats: numpy's per-call overhead on 3-vectors dominates at 400 Hz
        dt_s = 0.0 if self._last_imu_us is None else (time_us - self._last_imu_us) * 1e-6
        self._last_imu_us = time_us
        nz = self._normals(12)
        ba = self._accel_bias
        bg = self._gyro_bias
        if dt_s > 0.0:
            rt = math.sqrt(dt_s)
            wa = cfg.accel_bias_walk_m_s2_rt_s * rt
            wg = cfg.gyro_bias_walk_rad_s_rt_s * rt
            for k in range(3):
                ba[k] += nz[6 + k] * wa
                bg[k] += nz[9 + k] * wg
        w = state.motor_omega_rad_s.tolist()
        omega_mean = 0.25 * (w[0] + w[1] + w[2] + w[3])
        sigma_a = math.hypot(cfg.accel_noise_m_s2, cfg.vib_accel_m_s2_per_rad_s * omega_mean)
        sigma_g = math.hypot(cfg.gyro_noise_rad_s, cfg.vib_gyro_rad_s_per_rad_s * omega_mean)
        sf = state.specific_force_frd_m_s2.tolist()
        om = state.omega_frd_rad_s.tolist()
        lim_a = ACCEL_RANGE_M_S2
        lim_g = GYRO_RANGE_RAD_S
        accel = tuple(min(lim_a, max(-lim_a, sf[k] + ba[k] + nz[k] * sigma_a)) for k in range(3))
        gyro = tuple(min(lim_g, max(-lim_g, om[k] + bg[k] + nz[3 + k] * sigma_g)) for k in range(3))
        return ImuReading(accel, gyro)  # type: ignore[arg-type]

    @property
    def accel_bias_frd_m_s2(self) -> np.ndarray:
        """Current accelerometer bias (m/s^2, FRD) — truth, for tests and logs."""
        return np.array(self._accel_bias)

    @property
    def gyro_bias_frd_rad_s(self) -> np.ndarray:
        """Current gyro bias (rad/s, FRD) — truth, for tests and logs."""
        return np.array(self._gyro_bias)

    # --- barometer -------------------------------------------------------------------------
    def _sample_baro(self, state: VehicleState, cfg: BaroConfig) -> BaroReading:
        alt_true_m = self.home.alt_amsl_m - float(state.pos_ned_m[2])
        alt_m = alt_true_m + float(self._rng.standard_normal()) * cfg.alt_noise_m
        temp_c = isa_temperature_c(alt_true_m)
        if cfg.temperature_noise_c > 0.0:
            temp_c += float(self._rng.standard_normal()) * cfg.temperature_noise_c
        return BaroReading(isa_pressure_pa(alt_m), alt_m, temp_c)

    # --- magnetometer ----------------------------------------------------------------------
    def _sample_mag(self, state: VehicleState, cfg: MagConfig) -> MagReading:
        field_frd = rotate_world_to_body(state.q_wxyz, self.mag_field_ned_gauss)
        field_frd = field_frd + self._rng.standard_normal(3) * cfg.noise_gauss
        return MagReading((float(field_frd[0]), float(field_frd[1]), float(field_frd[2])))

    # --- GPS -------------------------------------------------------------------------------
    def _record_history(self, state: VehicleState, time_us: int, cfg: GpsConfig) -> None:
        hist = self._history
        # copies: `state` may be the physics' live view, refilled at the next step
        hist.append((time_us, state.pos_ned_m.copy(), state.vel_ned_m_s.copy()))
        keep_from_us = time_us - int(cfg.lag_ms * 1000.0) - 1
        while len(hist) > 1 and hist[1][0] <= keep_from_us:
            hist.popleft()

    def _delayed_truth(self, time_us: int, lag_ms: float) -> tuple[int, np.ndarray, np.ndarray]:
        target_us = time_us - round(lag_ms * 1000.0)
        best = self._history[0]
        for entry in self._history:
            if entry[0] > target_us:
                break
            best = entry
        return best

    def _sample_gps(self, time_us: int, cfg: GpsConfig) -> GpsReading:
        rng = self._rng
        dt_s = 0.0 if self._last_gps_us is None else (time_us - self._last_gps_us) * 1e-6
        self._last_gps_us = time_us
        sigma = np.array([cfg.drift_h_m, cfg.drift_h_m, cfg.drift_v_m])
        if not self._gps_drift_started:
            self._gps_drift_ned_m = rng.standard_normal(3) * sigma
            self._gps_drift_started = True
        elif dt_s > 0.0:
            a = math.exp(-dt_s / cfg.drift_tau_s)
            self._gps_drift_ned_m = a * self._gps_drift_ned_m + rng.standard_normal(3) * (
                sigma * math.sqrt(1.0 - a * a)
            )
        white = rng.standard_normal(6)
        if cfg.fix_lost:
            return GpsReading(
                GPS_FIX_TYPE_NO_FIX, 0.0, 0.0, 0.0, (0.0, 0.0, 0.0), math.inf, math.inf, 0, time_us
            )
        measured_us, pos_ned, vel_ned = self._delayed_truth(time_us, cfg.lag_ms)
        err = self._gps_drift_ned_m + white[0:3] * np.array(
            [cfg.pos_noise_h_m, cfg.pos_noise_h_m, cfg.pos_noise_v_m]
        )
        geo = self.frame.ned_to_geodetic(pos_ned + err)
        vel = vel_ned + white[3:6] * cfg.vel_noise_m_s
        return GpsReading(
            fix_type=GPS_FIX_TYPE_3D_FIX,
            lat_deg=geo.lat_deg,
            lon_deg=geo.lon_deg,
            alt_amsl_m=geo.alt_amsl_m,
            vel_ned_m_s=(float(vel[0]), float(vel[1]), float(vel[2])),
            eph_m=cfg.eph_m,
            epv_m=cfg.epv_m,
            satellites=int(cfg.satellites),
            measured_at_us=measured_us,
        )


def rotate_world_to_body(q_wxyz: np.ndarray, v_world: np.ndarray) -> np.ndarray:
    """v_body = R(q)^T v_world for q rotating body -> world (w, x, y, z)."""
    w, x, y, z = (float(c) for c in q_wxyz)
    vx, vy, vz = (float(c) for c in v_world)
    return np.array(
        [
            (1 - 2 * (y * y + z * z)) * vx + 2 * (x * y + w * z) * vy + 2 * (x * z - w * y) * vz,
            2 * (x * y - w * z) * vx + (1 - 2 * (x * x + z * z)) * vy + 2 * (y * z + w * x) * vz,
            2 * (x * z + w * y) * vx + 2 * (y * z - w * x) * vy + (1 - 2 * (x * x + y * y)) * vz,
        ]
    )


_NORMAL_BLOCK = 4096

_FIELD_CACHE: dict[tuple[float, float, float, float], np.ndarray] = {}


def earth_field_ned_gauss(home: GeoPoint, decimal_year: float) -> np.ndarray:
    """Earth's main field (north, east, down) in gauss at `home` from WMM2025 (pygeomag).

    Deterministic (the model is data); cached per location and date because loading the
    coefficients costs milliseconds.
    """
    key = (home.lat_deg, home.lon_deg, home.alt_amsl_m, decimal_year)
    cached = _FIELD_CACHE.get(key)
    if cached is None:
        from pygeomag import GeoMag  # imported lazily: coefficient parsing is not free

        result = GeoMag(coefficients_file="wmm/WMM_2025.COF").calculate(
            glat=home.lat_deg,
            glon=home.lon_deg,
            alt=home.alt_amsl_m / 1000.0,  # km
            time=decimal_year,
            allow_date_outside_lifespan=True,
        )
        cached = np.array([result.x, result.y, result.z]) * 1e-5  # nT -> gauss
        _FIELD_CACHE[key] = cached
    return cached.copy()
