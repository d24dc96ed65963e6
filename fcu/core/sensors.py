"""Sensor samples as the fcu core receives them from the HIL link (one SensorFrame per cycle).

Each type mirrors a MAVLink HIL message converted to SI at the edge (the protocol handler does
the unit conversion: degE7 -> deg, mm -> m, cm/s -> m/s, hPa -> Pa, mGauss -> Gauss). Times are
sim microseconds (`HIL_SENSOR.time_usec`), never wall time. Vectors are plain float tuples.
"""

from __future__ import annotations

from dataclasses import dataclass

from fcu.core.frozen_build import positional_builder
from fcu.core.geometry import Quat, Vec3


@dataclass(frozen=True, slots=True)
class ImuSample:
    """Accelerometer specific force (m/s², body FRD) and gyro rate (rad/s, body FRD)."""

    time_us: int
    accel_frd_m_s2: Vec3
    gyro_frd_rad_s: Vec3


@dataclass(frozen=True, slots=True)
class BaroSample:
    """Static pressure (Pa) and temperature (°C)."""

    time_us: int
    pressure_pa: float
    temperature_c: float


@dataclass(frozen=True, slots=True)
class MagSample:
    """Magnetic field in body FRD, Gauss."""

    time_us: int
    field_frd_gauss: Vec3


@dataclass(frozen=True, slots=True)
class GpsSample:
    """One GNSS fix (HIL_GPS). `time_us` is the time the fix refers to.

    fix_type follows GPS_FIX_TYPE (0/1 no fix, 2 2D, 3 3D, 4 DGPS, 5 RTK float, 6 RTK fixed).
    eph_m / epv_m are horizontal / vertical position accuracy (1-sigma, m).
    """

    time_us: int
    fix_type: int
    lat_deg: float
    lon_deg: float
    alt_amsl_m: float
    vel_ned_m_s: Vec3
    eph_m: float
    epv_m: float
    satellites: int


@dataclass(frozen=True, slots=True)
class BatterySample:
    """Battery voltage (V), current (A, positive discharging), remaining 0..100 % (-1 unknown)."""

    time_us: int
    voltage_v: float
    current_a: float
    remaining_pct: float


@dataclass(frozen=True, slots=True)
class TruthSample:
    """Simulator ground truth (HIL_STATE_QUATERNION), used by AHRS_EKF_TYPE = 10 and the logs."""

    time_us: int
    q_wxyz: Quat
    omega_frd_rad_s: Vec3
    lat_deg: float
    lon_deg: float
    alt_amsl_m: float
    vel_ned_m_s: Vec3
    accel_frd_m_s2: Vec3


@dataclass(frozen=True, slots=True)
class SensorFrame:
    """What one HIL_SENSOR (+ any HIL_GPS / HIL_STATE_QUATERNION / battery since) delivers.

    `imu` is always present; the others are None when no new sample arrived this cycle.
    """

    time_us: int
    imu: ImuSample
    baro: BaroSample | None = None
    mag: MagSample | None = None
    gps: GpsSample | None = None
    battery: BatterySample | None = None
    truth: TruthSample | None = None


# Positional constructors for the 400 Hz edge (HIL link, in-process loops): the same frozen
# samples without the dataclass __init__ (see frozen_build); every field must be given.
make_imu_sample = positional_builder(ImuSample)
make_baro_sample = positional_builder(BaroSample)
make_mag_sample = positional_builder(MagSample)
make_gps_sample = positional_builder(GpsSample)
make_battery_sample = positional_builder(BatterySample)
make_truth_sample = positional_builder(TruthSample)
make_sensor_frame = positional_builder(SensorFrame)
