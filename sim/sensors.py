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

Speed (one sample runs 400 times a second per vehicle): all per-call arithmetic — schedules,
IMU bias walk and noise, baro, mag, GPS error and the latency buffer (a ring of truth rows) —
is one numba call (`_sample_kernel`, no fastmath, no parallelism: bit-reproducible). The noise
comes from the seeded generator in blocks of `_NORMAL_BLOCK` standard normals consumed in a
fixed order (IMU 12, baro 1 (+1 temperature), mag 3, GPS 9 per sample), so a seed gives one
stream of readings whatever the truth's type (a `VehicleState` or the physics' live
`VehicleView`, read as one vector). The field in NED is computed once at home (WMM).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np
from numba import njit, types

from sim.geo import GeoPoint, LocalTangentFrame
from sim.physics import layout as L
from sim.physics.borrow import borrow
from sim.physics.entry import entry_point
from sim.physics.state import VehicleState
from sim.physics.view import VehicleView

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
        imu = config.imu
        # one float vector for the kernel (fewer call arguments): config | state | out | normals
        self._f = np.zeros(_F_N)
        self._cfg = self._f[_F_CFG : _F_CFG + _C_N]
        self._st = self._f[_F_ST : _F_ST + _S_N]
        self._out = self._f[_F_OUT : _F_OUT + _O_N]
        self._normals = self._f[_F_NORMALS:]
        self._st[_S_ACCEL_BIAS : _S_ACCEL_BIAS + 3] = rng.standard_normal(3) * (
            imu.accel_bias_init_m_s2
        )
        self._st[_S_GYRO_BIAS : _S_GYRO_BIAS + 3] = rng.standard_normal(3) * (
            imu.gyro_bias_init_rad_s
        )
        self._ist = np.zeros(_I_N, dtype=np.int64)
        self._ist[_I_LAST_IMU] = _NEVER
        self._ist[_I_LAST_GPS] = _NEVER
        self._apply_config(config)
        self._ist[_I_NORMAL_POS] = _NORMAL_BLOCK  # used up: the first sample draws a block
        self._hist = np.zeros((_HIST_START_ROWS, _H_N))
        self._truth = np.zeros(L.N_VIEW)
        self._imu = ImuReading((0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
        self._baro = BaroReading(isa_pressure_pa(home.alt_amsl_m), home.alt_amsl_m, 15.0)
        self._mag = MagReading((0.0, 0.0, 0.0))
        self._gps: GpsReading | None = None
        o = self._out
        o[_O_PRESSURE] = self._baro.pressure_pa
        o[_O_BARO_ALT] = self._baro.pressure_alt_m
        o[_O_TEMP] = self._baro.temperature_c
        self._refill_normals()

    @property
    def config(self) -> SensorConfig:
        """The models in force."""
        return self._config

    def _apply_config(self, config: SensorConfig) -> None:
        """Write the models' numbers and the sample periods into the kernel arrays."""
        c = self._cfg
        imu, baro, mag, gps = config.imu, config.baro, config.mag, config.gps
        c[_C_ACC_N] = imu.accel_noise_m_s2
        c[_C_GYR_N] = imu.gyro_noise_rad_s
        c[_C_ACC_WALK] = imu.accel_bias_walk_m_s2_rt_s
        c[_C_GYR_WALK] = imu.gyro_bias_walk_rad_s_rt_s
        c[_C_VIB_A] = imu.vib_accel_m_s2_per_rad_s
        c[_C_VIB_G] = imu.vib_gyro_rad_s_per_rad_s
        c[_C_BARO_N] = baro.alt_noise_m
        c[_C_TEMP_N] = baro.temperature_noise_c
        c[_C_MAG_N] = mag.noise_gauss
        c[_C_MAG_FIELD : _C_MAG_FIELD + 3] = self.mag_field_ned_gauss
        c[_C_HOME_ALT] = self.home.alt_amsl_m
        c[_C_LAG_US] = round(gps.lag_ms * 1000.0)
        c[_C_KEEP_US] = int(gps.lag_ms * 1000.0) + 1
        c[_C_DRIFT_H] = gps.drift_h_m
        c[_C_DRIFT_V] = gps.drift_v_m
        c[_C_DRIFT_TAU] = gps.drift_tau_s
        c[_C_POS_H] = gps.pos_noise_h_m
        c[_C_POS_V] = gps.pos_noise_v_m
        c[_C_VEL_N] = gps.vel_noise_m_s
        for k, rate_hz in enumerate((imu.rate_hz, baro.rate_hz, mag.rate_hz, gps.rate_hz)):
            self._ist[_I_PERIOD + k] = SampleSchedule(rate_hz).period_us

    def reconfigure(self, config: SensorConfig) -> None:
        """Replace the noise/rate models at run time (SIM_* params); biases and drift persist."""
        if config.mag.decimal_year != self._config.mag.decimal_year:
            self.mag_field_ned_gauss = earth_field_ned_gauss(self.home, config.mag.decimal_year)
        self._config = config
        self._apply_config(config)

    def set_gps_fix_lost(self, lost: bool) -> None:
        """Force GPS fix loss (True) or restore it (False)."""
        self.reconfigure(replace(self._config, gps=replace(self._config.gps, fix_lost=bool(lost))))

    def sample(self, state: VehicleState, time_us: int) -> SensorReadings:
        """Sample every due sensor from ground truth at sim time `time_us` (integer µs).

        `state`: a `VehicleState` or the physics' live `VehicleView` (the numbers are read
        during the call; the latency buffer keeps its own copies).
        """
        tp = type(state)
        if tp is VehicleView:
            buf = state.buf
        else:
            buf = getattr(state, "_buf", None) if tp is VehicleState else None
            if buf is None:
                buf = self._pack_truth(state)
        if type(time_us) is not int:
            time_us = int(time_us)
        flags, accel, gyro = _sample_entry(buf, time_us, self._f, self._ist, self._hist)
        return self.readings_after(flags, accel, gyro, time_us)

    def kernel_arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(f, ist, hist): the sample kernel's float vector, integer state and latency ring, for
        a caller that runs `_sample_kernel` inside its own kernel (`sim.lockstep_kernel`).

        The ring is replaced when it grows (`upkeep`): fetch it again after a sample whose
        flags had `_F_HIST_FULL`.
        """
        return self._f, self._ist, self._hist

    def kernel_upkeep(self, flags: int) -> None:
        """After `_sample_kernel` ran inside another kernel (which marks the IMU / baro / mag
        readings it updated stale in the integer state, `_I_STALE`) and returned `flags` with
        _F_REFILL or _F_HIST_FULL: draw the next noise block, grow the latency ring."""
        self._slow_sensors(flags & (_F_REFILL | _F_HIST_FULL), 0)

    def _refresh(self) -> None:
        """Rebuild the latest-reading objects a kernel-run sample left stale (`_I_STALE`)."""
        stale = int(self._ist[_I_STALE])
        self._ist[_I_STALE] = 0
        o = self._out.tolist()
        if stale & _F_IMU:
            imu = _new(ImuReading)
            _set_accel(imu, (o[_O_IMU], o[_O_IMU + 1], o[_O_IMU + 2]))
            _set_gyro(imu, (o[_O_IMU + 3], o[_O_IMU + 4], o[_O_IMU + 5]))
            self._imu = imu
        if stale & _F_BARO or stale & _F_MAG:
            self._slow_sensors(stale & (_F_BARO | _F_MAG), 0)

    def readings_after(self, flags: int, accel: tuple, gyro: tuple, time_us: int) -> SensorReadings:
        """The `SensorReadings` of a `_sample_kernel` call that returned (flags, accel, gyro)
        at `time_us`; keeps the latest readings, the noise block and the latency ring."""
        if self._ist[_I_STALE]:
            self._refresh()
        r = _new(SensorReadings)
        if flags & _F_IMU:
            imu = _new(ImuReading)
            _set_accel(imu, accel)
            _set_gyro(imu, gyro)
            self._imu = imu
            _set_imu_up(r, True)
        else:
            imu = self._imu
            _set_imu_up(r, False)
        if flags & _F_SLOW:
            self._slow_sensors(flags, time_us)
            _set_baro_up(r, flags & _F_BARO != 0)
            _set_mag_up(r, flags & _F_MAG != 0)
            _set_gps_up(r, flags & _F_GPS != 0)
        else:
            _set_baro_up(r, False)
            _set_mag_up(r, False)
            _set_gps_up(r, False)
        _set_time_us(r, time_us)
        _set_imu(r, imu)
        _set_baro(r, self._baro)
        _set_mag(r, self._mag)
        _set_gps(r, self._gps)
        return r

    def _pack_truth(self, state: VehicleState) -> np.ndarray:
        """The fields the sensors read, copied into the V_* layout (any VehicleState-like)."""
        t = self._truth
        t[L.V_POS : L.V_POS + 3] = state.pos_ned_m
        t[L.V_VEL : L.V_VEL + 3] = state.vel_ned_m_s
        t[L.V_QUAT : L.V_QUAT + 4] = state.q_wxyz
        t[L.V_OMEGA : L.V_OMEGA + 3] = state.omega_frd_rad_s
        t[L.V_SPECIFIC_FORCE : L.V_SPECIFIC_FORCE + 3] = state.specific_force_frd_m_s2
        t[L.V_MOTOR_W : L.V_MOTOR_W + 4] = state.motor_omega_rad_s
        return t

    def _slow_sensors(self, flags: int, time_us: int) -> None:
        """Readings of the slower sensors from the kernel's output vector; buffer upkeep."""
        if flags & (_F_BARO | _F_MAG | _F_GPS):
            o = self._out.tolist()
            if flags & _F_BARO:
                baro = _new(BaroReading)
                _set_pressure(baro, o[_O_PRESSURE])
                _set_pressure_alt(baro, o[_O_BARO_ALT])
                _set_temperature(baro, o[_O_TEMP])
                self._baro = baro
            if flags & _F_MAG:
                mag = _new(MagReading)
                _set_field(mag, (o[_O_MAG], o[_O_MAG + 1], o[_O_MAG + 2]))
                self._mag = mag
            if flags & _F_GPS:
                self._gps = self._gps_reading(o, time_us)
        if flags & _F_REFILL:
            self._refill_normals()
        if flags & _F_HIST_FULL:
            self._grow_history()

    def _gps_reading(self, o: list[float], time_us: int) -> GpsReading:
        cfg = self._config.gps
        if cfg.fix_lost:
            return GpsReading(
                GPS_FIX_TYPE_NO_FIX, 0.0, 0.0, 0.0, (0.0, 0.0, 0.0), math.inf, math.inf, 0, time_us
            )
        geo = self.frame.ned_to_geodetic(o[_O_GPS_POS : _O_GPS_POS + 3])
        return GpsReading(
            fix_type=GPS_FIX_TYPE_3D_FIX,
            lat_deg=geo.lat_deg,
            lon_deg=geo.lon_deg,
            alt_amsl_m=geo.alt_amsl_m,
            vel_ned_m_s=(o[_O_GPS_VEL], o[_O_GPS_VEL + 1], o[_O_GPS_VEL + 2]),
            eph_m=cfg.eph_m,
            epv_m=cfg.epv_m,
            satellites=int(cfg.satellites),
            measured_at_us=int(o[_O_GPS_MEASURED_US]),
        )

    def _refill_normals(self) -> None:
        self._rng.standard_normal(out=self._normals)
        self._ist[_I_NORMAL_POS] = 0

    def _grow_history(self) -> None:
        """Double the latency ring (unrolled, oldest first) when it is full."""
        old = self._hist
        rows = old.shape[0]
        head = int(self._ist[_I_HIST_HEAD])
        grown = np.zeros((2 * rows, _H_N))
        grown[: rows - head] = old[head:]
        grown[rows - head : rows] = old[:head]
        self._hist = grown
        self._ist[_I_HIST_HEAD] = 0

    @property
    def accel_bias_frd_m_s2(self) -> np.ndarray:
        """Current accelerometer bias (m/s^2, FRD) — truth, for tests and logs."""
        return self._st[_S_ACCEL_BIAS : _S_ACCEL_BIAS + 3].copy()

    @property
    def gyro_bias_frd_rad_s(self) -> np.ndarray:
        """Current gyro bias (rad/s, FRD) — truth, for tests and logs."""
        return self._st[_S_GYRO_BIAS : _S_GYRO_BIAS + 3].copy()


# ---- the sample kernel: index constants of its arrays ------------------------------------
_NEVER = -(2**62)  # "no sample yet" in the integer state
# config vector (float64)
_C_ACC_N, _C_GYR_N, _C_ACC_WALK, _C_GYR_WALK, _C_VIB_A, _C_VIB_G = range(6)
_C_BARO_N, _C_TEMP_N, _C_MAG_N = 6, 7, 8
_C_MAG_FIELD = 9  # 9..11 Earth field NED, gauss
_C_HOME_ALT = 12  # home altitude AMSL, m
_C_LAG_US = 13  # GPS latency, µs (rounded)
_C_KEEP_US = 14  # latency buffer keeps rows newer than time - this, µs
_C_DRIFT_H, _C_DRIFT_V, _C_DRIFT_TAU = 15, 16, 17
_C_POS_H, _C_POS_V, _C_VEL_N = 18, 19, 20
_C_N = 21
# float state
_S_ACCEL_BIAS = 0  # 0..2 accelerometer bias, FRD m/s^2
_S_GYRO_BIAS = 3  # 3..5 gyro bias, FRD rad/s
_S_GPS_DRIFT = 6  # 6..8 GPS Gauss-Markov error, NED m
_S_N = 9
# integer state (int64)
_I_NEXT = 0  # 0..3 next sample time of imu, baro, mag, gps, µs
_I_PERIOD = 4  # 4..7 sample periods, µs
_I_LAST_IMU = 8
_I_LAST_GPS = 9
_I_DRIFT_STARTED = 10
_I_NORMAL_POS = 11  # next unused entry of the normal block
_I_HIST_HEAD = 12  # oldest row of the latency ring
_I_HIST_COUNT = 13
#: _F_IMU | _F_BARO | _F_MAG of samples taken inside another kernel (`sim.lockstep_kernel`):
#: their reading objects are rebuilt from the out vector when next needed
_I_STALE = 14
_I_N = 15
# latency ring rows: time_us, pos NED (3), vel NED (3)
_H_N = 7
_HIST_START_ROWS = 256
# output vector of the slower sensors
_O_PRESSURE, _O_BARO_ALT, _O_TEMP = 0, 1, 2
_O_MAG = 3  # 3..5 field FRD, gauss
_O_GPS_MEASURED_US = 6
_O_GPS_POS = 7  # 7..9 reported NED position (truth lag_ms ago + error), m
_O_GPS_VEL = 10  # 10..12 reported NED velocity, m/s
_O_IMU = 13  # 13..18 the latest IMU reading: accel FRD m/s^2, gyro FRD rad/s
_O_N = 19
# result flags
_F_IMU, _F_BARO, _F_MAG, _F_GPS, _F_REFILL, _F_HIST_FULL = 1, 2, 4, 8, 16, 32
_F_SLOW = _F_BARO | _F_MAG | _F_GPS | _F_REFILL | _F_HIST_FULL
_NORMALS_PER_CALL_MAX = 27  # IMU 12 + baro 2 + mag 3 + GPS 9, plus one spare
_NORMAL_BLOCK = 4096  # standard normals drawn per generator call
# sections of the one float vector
_F_CFG = 0
_F_ST = _F_CFG + _C_N
_F_OUT = _F_ST + _S_N
_F_NORMALS = _F_OUT + _O_N
_F_N = _F_NORMALS + _NORMAL_BLOCK


@njit(cache=True)
def _due(ist, k: int, time_us: int) -> bool:
    """`SampleSchedule.due` on the integer state: slot k (imu, baro, mag, gps)."""
    nxt = ist[_I_NEXT + k]
    if time_us < nxt:
        return False
    nxt += ist[_I_PERIOD + k]
    if nxt <= time_us:  # skipped slots: restart from now rather than burst
        nxt = time_us + ist[_I_PERIOD + k]
    ist[_I_NEXT + k] = nxt
    return True


@njit(cache=True)
def _isa_pressure(alt_amsl_m: float) -> float:
    h = min(alt_amsl_m, ISA_TROPOPAUSE_M)
    return ISA_P0_PA * (1.0 - ISA_LAPSE_K_M * h / ISA_T0_K) ** ISA_EXPONENT


@njit(cache=True)
def _clip(v: float, lim: float) -> float:
    return min(lim, max(-lim, v))


_F8_1D = types.float64[::1]
_TRIPLE = types.UniTuple(types.float64, 3)
_SAMPLE_SIG = types.Tuple((types.int64, _TRIPLE, _TRIPLE))(
    _F8_1D, types.int64, _F8_1D, types.int64[::1], types.float64[:, ::1]
)


@njit(_SAMPLE_SIG, cache=True)
def _sample_kernel(truth, time_us, f, ist, hist):
    """One `SensorSuite.sample`: schedules, latency ring, IMU and the due slower sensors.

    `truth`: the V_* vector (layout.N_VIEW); `f`: config | float state | out | normals (the
    _F_* sections). Returns (flags, (accel x, y, z), (gyro x, y, z)); the baro / mag / GPS numbers
    go to `out` (see the _O_* indices), and so does the IMU reading (the latest, for callers
    that run this kernel inside their own: `sim.lockstep_kernel`). Normals are taken from
    ist[_I_NORMAL_POS] on; the _F_REFILL flag asks for a new block. The IMU triples come back
    as tuples (the reading's own fields, boxed once by numba). The arrays are borrowed for the
    call (`sim.physics.borrow`: no reference counting in the helper calls).
    """
    truth = borrow(truth)
    f = borrow(f)
    ist = borrow(ist)
    hist = borrow(hist)
    cfg = f[_F_CFG : _F_CFG + _C_N]
    st = f[_F_ST : _F_ST + _S_N]
    out = f[_F_OUT : _F_OUT + _O_N]
    normals = f[_F_NORMALS:]
    flags = 0
    imu_up = _due(ist, 0, time_us)
    baro_up = _due(ist, 1, time_us)
    mag_up = _due(ist, 2, time_us)
    gps_up = _due(ist, 3, time_us)
    # latency ring: append this truth, drop rows older than the lag (keep one before it)
    rows = hist.shape[0]
    head = ist[_I_HIST_HEAD]
    count = ist[_I_HIST_COUNT]
    r = (head + count) % rows
    hist[r, 0] = time_us
    for k in range(3):
        hist[r, 1 + k] = truth[L.V_POS + k]
        hist[r, 4 + k] = truth[L.V_VEL + k]
    count += 1
    keep_from_us = time_us - cfg[_C_KEEP_US]
    while count > 1 and hist[(head + 1) % rows, 0] <= keep_from_us:
        head = (head + 1) % rows
        count -= 1
    ist[_I_HIST_HEAD] = head
    ist[_I_HIST_COUNT] = count
    if count == rows:
        flags |= _F_HIST_FULL
    pos = ist[_I_NORMAL_POS]
    ax = 0.0
    ay = 0.0
    az = 0.0
    gx = 0.0
    gy = 0.0
    gz = 0.0
    if imu_up:
        flags |= _F_IMU
        last = ist[_I_LAST_IMU]
        dt_s = 0.0 if last == _NEVER else (time_us - last) * 1e-6
        ist[_I_LAST_IMU] = time_us
        if dt_s > 0.0:
            rt = math.sqrt(dt_s)
            wa = cfg[_C_ACC_WALK] * rt
            wg = cfg[_C_GYR_WALK] * rt
            for k in range(3):
                st[_S_ACCEL_BIAS + k] += normals[pos + 6 + k] * wa
                st[_S_GYRO_BIAS + k] += normals[pos + 9 + k] * wg
        w_mean = 0.25 * (
            truth[L.V_MOTOR_W]
            + truth[L.V_MOTOR_W + 1]
            + truth[L.V_MOTOR_W + 2]
            + truth[L.V_MOTOR_W + 3]
        )
        sigma_a = math.hypot(cfg[_C_ACC_N], cfg[_C_VIB_A] * w_mean)
        sigma_g = math.hypot(cfg[_C_GYR_N], cfg[_C_VIB_G] * w_mean)
        sf = L.V_SPECIFIC_FORCE
        om = L.V_OMEGA
        lim_a = ACCEL_RANGE_M_S2
        lim_g = GYRO_RANGE_RAD_S
        ax = _clip(truth[sf] + st[_S_ACCEL_BIAS] + normals[pos] * sigma_a, lim_a)
        ay = _clip(truth[sf + 1] + st[_S_ACCEL_BIAS + 1] + normals[pos + 1] * sigma_a, lim_a)
        az = _clip(truth[sf + 2] + st[_S_ACCEL_BIAS + 2] + normals[pos + 2] * sigma_a, lim_a)
        gx = _clip(truth[om] + st[_S_GYRO_BIAS] + normals[pos + 3] * sigma_g, lim_g)
        gy = _clip(truth[om + 1] + st[_S_GYRO_BIAS + 1] + normals[pos + 4] * sigma_g, lim_g)
        gz = _clip(truth[om + 2] + st[_S_GYRO_BIAS + 2] + normals[pos + 5] * sigma_g, lim_g)
        out[_O_IMU] = ax
        out[_O_IMU + 1] = ay
        out[_O_IMU + 2] = az
        out[_O_IMU + 3] = gx
        out[_O_IMU + 4] = gy
        out[_O_IMU + 5] = gz
        pos += 12
    if baro_up:
        flags |= _F_BARO
        alt_true_m = cfg[_C_HOME_ALT] - truth[L.V_POS + 2]
        alt_m = alt_true_m + normals[pos] * cfg[_C_BARO_N]
        pos += 1
        temp_c = ISA_T0_K - ISA_LAPSE_K_M * min(alt_true_m, ISA_TROPOPAUSE_M) - 273.15
        if cfg[_C_TEMP_N] > 0.0:
            temp_c += normals[pos] * cfg[_C_TEMP_N]
            pos += 1
        out[_O_PRESSURE] = _isa_pressure(alt_m)
        out[_O_BARO_ALT] = alt_m
        out[_O_TEMP] = temp_c
    if mag_up:
        flags |= _F_MAG
        qw = truth[L.V_QUAT]
        qx = truth[L.V_QUAT + 1]
        qy = truth[L.V_QUAT + 2]
        qz = truth[L.V_QUAT + 3]
        vx = cfg[_C_MAG_FIELD]
        vy = cfg[_C_MAG_FIELD + 1]
        vz = cfg[_C_MAG_FIELD + 2]
        bx = (
            (1 - 2 * (qy * qy + qz * qz)) * vx
            + 2 * (qx * qy + qw * qz) * vy
            + 2 * (qx * qz - qw * qy) * vz
        )
        by = (
            2 * (qx * qy - qw * qz) * vx
            + (1 - 2 * (qx * qx + qz * qz)) * vy
            + 2 * (qy * qz + qw * qx) * vz
        )
        bz = (
            2 * (qx * qz + qw * qy) * vx
            + 2 * (qy * qz - qw * qx) * vy
            + (1 - 2 * (qx * qx + qy * qy)) * vz
        )
        n = cfg[_C_MAG_N]
        out[_O_MAG] = bx + normals[pos] * n
        out[_O_MAG + 1] = by + normals[pos + 1] * n
        out[_O_MAG + 2] = bz + normals[pos + 2] * n
        pos += 3
    if gps_up:
        flags |= _F_GPS
        last = ist[_I_LAST_GPS]
        dt_s = 0.0 if last == _NEVER else (time_us - last) * 1e-6
        ist[_I_LAST_GPS] = time_us
        for k in range(3):
            sigma = cfg[_C_DRIFT_V] if k == 2 else cfg[_C_DRIFT_H]
            if ist[_I_DRIFT_STARTED] == 0:
                st[_S_GPS_DRIFT + k] = normals[pos + k] * sigma
            elif dt_s > 0.0:
                a = math.exp(-dt_s / cfg[_C_DRIFT_TAU])
                st[_S_GPS_DRIFT + k] = a * st[_S_GPS_DRIFT + k] + normals[pos + k] * (
                    sigma * math.sqrt(1.0 - a * a)
                )
        ist[_I_DRIFT_STARTED] = 1
        pos += 3
        # the newest truth row at or before time - lag
        target_us = time_us - cfg[_C_LAG_US]
        best = head
        for j in range(count):
            row = (head + j) % rows
            if hist[row, 0] > target_us:
                break
            best = row
        out[_O_GPS_MEASURED_US] = hist[best, 0]
        for k in range(3):
            white = cfg[_C_POS_V] if k == 2 else cfg[_C_POS_H]
            out[_O_GPS_POS + k] = hist[best, 1 + k] + (
                st[_S_GPS_DRIFT + k] + normals[pos + k] * white
            )
            out[_O_GPS_VEL + k] = hist[best, 4 + k] + normals[pos + 3 + k] * cfg[_C_VEL_N]
        pos += 6
    ist[_I_NORMAL_POS] = pos
    if pos + _NORMALS_PER_CALL_MAX > normals.shape[0]:
        flags |= _F_REFILL
    return flags, (ax, ay, az), (gx, gy, gz)


# the kernel's compiled wrapper, called without the dispatcher's type resolution (see
# sim.physics.entry): `sample` passes its own arrays and a C-contiguous float64 truth vector
_sample_entry = entry_point(_sample_kernel)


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


# Fast construction of the readings built at the sensor rates (400 Hz per vehicle for the IMU,
# in `SensorSuite.sample` and `_slow_sensors`): the same objects as `ImuReading(...)`,
# `SensorReadings(...)`, ..., with the frozen slots set directly instead of through the
# generated `object.__setattr__` calls.
_new = object.__new__
_set_accel, _set_gyro = (getattr(ImuReading, n).__set__ for n in ImuReading.__dataclass_fields__)
_set_pressure, _set_pressure_alt, _set_temperature = (
    getattr(BaroReading, n).__set__ for n in BaroReading.__dataclass_fields__
)
(_set_field,) = (getattr(MagReading, n).__set__ for n in MagReading.__dataclass_fields__)
(
    _set_time_us,
    _set_imu,
    _set_baro,
    _set_mag,
    _set_gps,
    _set_imu_up,
    _set_baro_up,
    _set_mag_up,
    _set_gps_up,
) = (getattr(SensorReadings, n).__set__ for n in SensorReadings.__dataclass_fields__)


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
