"""Telemetry messages built from the core's status, as ArduCopter fills them.

`TelemetrySource` keeps what the messages need between cycles: the core's status snapshot
(taken at most once per cycle, and only when something is due), the latest raw sensor samples
(RAW_IMU, SCALED_PRESSURE, GPS_RAW_INT report the sensors, not the estimate, as on a real
autopilot), a vibration estimate, the motor commands and the sim's ESC telemetry.
`builders()` maps message names to zero-argument functions for the stream scheduler and for
MAV_CMD_REQUEST_MESSAGE. Wire units are produced here: degE7, mm, cm/s, cdeg, mG, mrad/s, hPa.

PID_TUNING follows ArduCopter: one message per axis selected by GCS_PID_MASK (1 roll, 2 pitch,
4 yaw, 8 vertical acceleration), rate axes in rad/s, the accel axis in m/s² (up positive),
terms in normalised controller output. WIND reports zero: like ArduCopter without EK3 drag
fusion, this fcu does not estimate wind (the sim's truth wind is deliberately not used).
"""

from __future__ import annotations

import math
from collections.abc import Callable

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from fcu.core.geometry import quat_from_euler
from fcu.core.sensors import (
    BaroSample,
    GpsSample,
    ImuSample,
    MagSample,
    SensorFrame,
    TruthSample,
)
from fcu.core.status import MotorOutputs, VehicleStatus
from fcu.link.heartbeat import FIRMWARE_VERSION, heartbeat_message

_M = mavlink2
G0 = 9.80665
U16_MAX = 65535
I16_MAX = 32767

# SYS_STATUS sensor bits (MAV_SYS_STATUS_SENSOR)
S_GYRO = _M.MAV_SYS_STATUS_SENSOR_3D_GYRO
S_ACCEL = _M.MAV_SYS_STATUS_SENSOR_3D_ACCEL
S_MAG = _M.MAV_SYS_STATUS_SENSOR_3D_MAG
S_BARO = _M.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
S_GPS = _M.MAV_SYS_STATUS_SENSOR_GPS
S_RATE = _M.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
S_ATT = _M.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
S_YAW = _M.MAV_SYS_STATUS_SENSOR_YAW_POSITION
S_Z = _M.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
S_XY = _M.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
S_MOTORS = _M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
S_AHRS = _M.MAV_SYS_STATUS_AHRS
S_BATTERY = _M.MAV_SYS_STATUS_SENSOR_BATTERY
S_PREARM = _M.MAV_SYS_STATUS_PREARM_CHECK
S_FENCE = _M.MAV_SYS_STATUS_GEOFENCE

CAPABILITIES = (
    _M.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    | _M.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT
    | _M.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    | _M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
    | _M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST
    | _M.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
    | _M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
    | _M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT
    | _M.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE
    | _M.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY
    | _M.MAV_PROTOCOL_CAPABILITY_FLIGHT_TERMINATION
    | _M.MAV_PROTOCOL_CAPABILITY_COMPASS_CALIBRATION
)
#: FIRMWARE_VERSION_TYPE_OFFICIAL in the low byte, as ArduPilot packs flight_sw_version.
FLIGHT_SW_VERSION = (
    (FIRMWARE_VERSION[0] << 24) | (FIRMWARE_VERSION[1] << 16) | (FIRMWARE_VERSION[2] << 8) | 255
)


def _clip(value: float, lo: int, hi: int, default: int = 0) -> int:
    if not math.isfinite(value):
        return default
    v = int(round(value))
    return lo if v < lo else hi if v > hi else v


def _i32(value: float) -> int:
    return _clip(value, -(2**31), 2**31 - 1)


def _i16(value: float) -> int:
    return _clip(value, -I16_MAX, I16_MAX)


def _deg_e7(value_deg: float) -> int:
    return _clip(value_deg * 1e7, -1_800_000_000, 1_800_000_000)


def _f(value: float) -> float:
    return float(value) if math.isfinite(value) else 0.0


def _pid_message(axis: int, pid, sign: float) -> mavlink2.MAVLink_message:
    """One PID_TUNING from a controller's PidStatus (`sign` flips NED-down axes to up)."""
    return _M.MAVLink_pid_tuning_message(
        axis, _f(sign * pid.target), _f(sign * pid.actual), _f(pid.ff), _f(pid.p), _f(pid.i),
        _f(pid.d), 0.0, 1.0,
    )  # fmt: skip


class VibrationEstimate:
    """ArduPilot-style vibration: RMS of the accelerometer's high-passed signal (m/s²).

    Low-pass the accel at 5 Hz (floor), low-pass the squared deviation from that at 2 Hz, square
    root. Clipping counts samples beyond ±(16 g - 0.1 g), the accelerometer's range.
    """

    CLIP_M_S2 = 15.9 * G0

    def __init__(self) -> None:
        self._floor = [0.0, 0.0, 0.0]
        self._var = [0.0, 0.0, 0.0]
        self.clipping = [0, 0, 0]
        self._last_us: int | None = None
        self._dt = math.nan  # the step the filter coefficients below are for
        self._a_floor = self._a_var = 0.0

    def update(self, imu: ImuSample) -> None:
        self.update_many((imu,))

    def update_many(self, samples) -> None:
        """Filter IMU samples in order (the same arithmetic, sample by sample, as `update`)."""
        floor, var, clip = self._floor, self._var, self.CLIP_M_S2
        fx, fy, fz = floor
        vx, vy, vz = var
        last_us, step_dt = self._last_us, self._dt
        a_floor, a_var = self._a_floor, self._a_var
        for imu in samples:
            t = imu.time_us
            dt = 0.0025 if last_us is None else max(1e-4, min(0.05, (t - last_us) * 1e-6))
            last_us = t
            if dt != step_dt:  # the coefficients of the usual fixed step, computed once
                step_dt = dt
                a_floor = dt / (dt + 1.0 / (2 * math.pi * 5.0))
                a_var = dt / (dt + 1.0 / (2 * math.pi * 2.0))
            # the three axes spelled out (400 Hz): same arithmetic as a loop over them
            ax, ay, az = imu.accel_frd_m_s2
            fx = fx + a_floor * (ax - fx)
            fy = fy + a_floor * (ay - fy)
            fz = fz + a_floor * (az - fz)
            dx, dy, dz = ax - fx, ay - fy, az - fz
            vx += a_var * (dx * dx - vx)
            vy += a_var * (dy * dy - vy)
            vz += a_var * (dz * dz - vz)
            if abs(ax) > clip or abs(ay) > clip or abs(az) > clip:
                for i, a in enumerate((ax, ay, az)):
                    if abs(a) > clip:
                        self.clipping[i] += 1
        floor[0], floor[1], floor[2] = fx, fy, fz
        var[0], var[1], var[2] = vx, vy, vz
        self._last_us, self._dt = last_us, step_dt
        self._a_floor, self._a_var = a_floor, a_var

    @property
    def vibe_m_s2(self) -> tuple[float, float, float]:
        return tuple(math.sqrt(max(0.0, v)) for v in self._var)  # type: ignore[return-value]


#: Frames `TelemetrySource` holds before it catches up without being asked (1 s at 400 Hz).
FRAME_BACKLOG = 400


def _nothing() -> None:
    return None


class TelemetrySource:
    """Everything the telemetry messages are built from; fed once per control cycle.

    `on_frame` only queues the frame (400 Hz); the latest samples, the time and the vibration
    filter catch up on the queued frames, in order, when a message is built from them (a few
    times a second) or when `FRAME_BACKLOG` frames wait: the same values as updating every
    cycle, one loop instead of a dozen attribute writes per cycle. The motor outputs and the
    sim's ESC rpm are read when a message needs them, from `outputs_of` / `esc_rpm_of` (the
    runtime's last answer and the HIL decoder's latest ESC_TELEMETRY), or as set.
    """

    def __init__(self, autopilot, *, sysid: int, pid_mask: Callable[[], int] | None = None) -> None:
        self.autopilot = autopilot
        self.sysid = sysid
        #: GCS_PID_MASK source (ArduCopter default 0 = no PID_TUNING); read when due.
        self.pid_mask = pid_mask or (lambda: 0)
        self._time_us = 0
        self._imu: ImuSample | None = None
        self._baro: BaroSample | None = None
        self._mag: MagSample | None = None
        self._gps: GpsSample | None = None
        self._truth: TruthSample | None = None
        self._vibration = VibrationEstimate()
        self._frames: list[SensorFrame] = []  # fed, not caught up yet
        #: Where the motor outputs and the ESC rpm come from when a message is built.
        self.outputs_of: Callable[[], MotorOutputs | None] = _nothing
        self.esc_rpm_of: Callable[[], tuple[float, ...] | None] = _nothing
        self._outputs: MotorOutputs | None = None  # the last outputs seen (kept over None)
        self._status: VehicleStatus | None = None
        self._status_time_us = -1

    def on_frame(self, frame: SensorFrame) -> None:
        """Queue this cycle's frame (every control cycle: an append and a length check)."""
        frames = self._frames
        frames.append(frame)
        if len(frames) >= FRAME_BACKLOG:
            self._catch_up()

    @property
    def time_us(self) -> int:
        """The sim time (µs) of the last frame fed."""
        frames = self._frames
        return frames[-1].time_us if frames else self._time_us

    @property
    def outputs(self) -> MotorOutputs | None:
        """The last motor outputs the fcu answered with (None before the first)."""
        outputs = self.outputs_of()
        if outputs is not None:
            self._outputs = outputs
        return self._outputs

    @outputs.setter
    def outputs(self, value: MotorOutputs | None) -> None:
        self.outputs_of = lambda: value

    @property
    def esc_rpm(self) -> tuple[float, ...] | None:
        """The sim's latest motor rpm (ESC_TELEMETRY_1_TO_4), None before any."""
        return self.esc_rpm_of()

    @esc_rpm.setter
    def esc_rpm(self, value: tuple[float, ...] | None) -> None:
        self.esc_rpm_of = lambda: value

    def _catch_up(self) -> None:
        """Apply the queued frames in order: latest samples, vibration filter."""
        frames = self._frames
        if not frames:
            return
        self._vibration.update_many([f.imu for f in frames])
        self._imu = frames[-1].imu
        self._time_us = frames[-1].time_us
        baro, mag, gps, truth = self._baro, self._mag, self._gps, self._truth
        for f in frames:
            if f.baro is not None:
                baro = f.baro
            if f.mag is not None:
                mag = f.mag
            if f.gps is not None:
                gps = f.gps
            if f.truth is not None:
                truth = f.truth
        self._baro, self._mag, self._gps, self._truth = baro, mag, gps, truth
        frames.clear()

    @property
    def imu(self) -> ImuSample | None:
        """The latest IMU sample."""
        self._catch_up()
        return self._imu

    @property
    def baro(self) -> BaroSample | None:
        """The latest barometer sample (frames without one keep the previous)."""
        self._catch_up()
        return self._baro

    @property
    def mag(self) -> MagSample | None:
        self._catch_up()
        return self._mag

    @property
    def gps(self) -> GpsSample | None:
        self._catch_up()
        return self._gps

    @property
    def truth(self) -> TruthSample | None:
        """The sim's latest ground truth (HIL_STATE_QUATERNION), for SIM_STATE."""
        self._catch_up()
        return self._truth

    @property
    def vibration(self) -> VibrationEstimate:
        self._catch_up()
        return self._vibration

    @property
    def status(self) -> VehicleStatus:
        if self._status is None or self._status_time_us != self.time_us:
            self._status = self.autopilot.status
            self._status_time_us = self.time_us
        return self._status

    @property
    def time_boot_ms(self) -> int:
        return (self.time_us // 1000) & 0xFFFFFFFF

    # -- the messages ------------------------------------------------------------------------
    def heartbeat(self):
        st = self.status
        return heartbeat_message(int(st.mode), st.armed, int(st.system_status))

    def sys_status(self):
        st = self.status
        present = (
            S_GYRO | S_ACCEL | S_MAG | S_BARO | S_GPS | S_RATE | S_ATT | S_YAW | S_Z | S_XY
            | S_MOTORS | S_AHRS | S_BATTERY | S_PREARM
        )  # fmt: skip
        enabled = present & ~(S_Z | S_XY | S_MOTORS)
        if st.armed:
            enabled |= S_MOTORS | S_Z
            if st.health.horiz_pos_ok:
                enabled |= S_XY
        h = st.health
        health = S_RATE | S_ATT | S_YAW | S_Z | S_XY | S_MOTORS | S_BATTERY
        if self.imu is not None:
            health |= S_GYRO | S_ACCEL
        if self.mag is not None and h.mag_ok:
            health |= S_MAG
        if self.baro is not None:
            health |= S_BARO
        if h.gps_ok:
            health |= S_GPS
        if h.attitude_ok and h.vert_ok:
            health |= S_AHRS
        if not st.prearm_failures:
            health |= S_PREARM
        if st.battery.failsafe:
            health &= ~S_BATTERY
        b = st.battery
        volts_mv = _clip((b.voltage_v or 0.0) * 1000.0, 0, U16_MAX - 1) if b.voltage_v else U16_MAX
        current_ca = _clip(b.current_a * 100.0, -1, I16_MAX, default=-1)
        remaining = _clip(b.remaining_pct, -1, 100, default=-1)
        return _M.MAVLink_sys_status_message(
            present, enabled, health, 100, volts_mv, current_ca, remaining, 0, 0, 0, 0, 0, 0
        )

    def attitude(self):
        n = self.status.nav
        r, p, y = n.euler_rad
        wx, wy, wz = n.omega_frd_rad_s
        return _M.MAVLink_attitude_message(
            self.time_boot_ms, _f(r), _f(p), _f(y), _f(wx), _f(wy), _f(wz)
        )

    def attitude_quaternion(self):
        n = self.status.nav
        w, x, y, z = n.q_wxyz
        wx, wy, wz = n.omega_frd_rad_s
        return _M.MAVLink_attitude_quaternion_message(
            self.time_boot_ms, _f(w), _f(x), _f(y), _f(z), _f(wx), _f(wy), _f(wz), [0.0] * 4
        )

    def attitude_target(self):
        st = self.status
        sp = st.setpoints
        q = sp.q_sp
        if q is None:
            q = quat_from_euler(sp.roll_rad, sp.pitch_rad, sp.yaw_rad)
        # type_mask: body rates ignored (ATTITUDE_TARGET_TYPEMASK_BODY_*_RATE_IGNORE)
        return _M.MAVLink_attitude_target_message(
            self.time_boot_ms, 0b0000_0111, [_f(c) for c in q], 0.0, 0.0, _f(sp.yaw_rate_rad_s),
            _f(st.throttle),
        )  # fmt: skip

    def global_position_int(self):
        st = self.status
        n = st.nav
        if not n.origin_set:
            return None
        home_alt = st.home.alt_amsl_m if st.home is not None else n.alt_amsl_m
        vn, ve, vd = n.vel_ned_m_s
        hdg = math.degrees(n.euler_rad[2]) % 360.0
        return _M.MAVLink_global_position_int_message(
            self.time_boot_ms,
            _deg_e7(n.lat_deg),
            _deg_e7(n.lon_deg),
            _i32(n.alt_amsl_m * 1000.0),
            _i32((n.alt_amsl_m - home_alt) * 1000.0),
            _i16(vn * 100.0),
            _i16(ve * 100.0),
            _i16(vd * 100.0),
            _clip(hdg * 100.0, 0, 35999),
        )

    def local_position_ned(self):
        n = self.status.nav
        if not n.origin_set:
            return None
        x, y, z = n.pos_ned_m
        vx, vy, vz = n.vel_ned_m_s
        return _M.MAVLink_local_position_ned_message(
            self.time_boot_ms, _f(x), _f(y), _f(z), _f(vx), _f(vy), _f(vz)
        )

    def gps_raw_int(self):
        g = self.gps
        t = self.time_us
        if g is None:
            return _M.MAVLink_gps_raw_int_message(
                t, _M.GPS_FIX_TYPE_NO_GPS, 0, 0, 0, U16_MAX, U16_MAX, U16_MAX, U16_MAX, 0
            )
        vn, ve, _vd = g.vel_ned_m_s
        ground = math.hypot(vn, ve)
        cog = math.degrees(math.atan2(ve, vn)) % 360.0 if ground > 0.2 else 0.0
        # eph/epv are HDOP/VDOP x 100 on the wire; report accuracy-derived DOPs (~1.2 nominal).
        hdop = _clip(g.eph_m * 100.0 / 2.0, 0, U16_MAX - 1, default=U16_MAX)
        vdop = _clip(g.epv_m * 100.0 / 3.0, 0, U16_MAX - 1, default=U16_MAX)
        return _M.MAVLink_gps_raw_int_message(
            t, g.fix_type, _deg_e7(g.lat_deg), _deg_e7(g.lon_deg), _i32(g.alt_amsl_m * 1000.0),
            hdop, vdop, _clip(ground * 100.0, 0, U16_MAX - 1), _clip(cog * 100.0, 0, 35999),
            _clip(g.satellites, 0, 255), _i32(g.alt_amsl_m * 1000.0),
            _clip(g.eph_m * 1000.0, 0, 2**32 - 1), _clip(g.epv_m * 1000.0, 0, 2**32 - 1),
            300, 0, 0,
        )  # fmt: skip

    def vfr_hud(self):
        st = self.status
        n = st.nav
        vn, ve, vd = n.vel_ned_m_s
        ground = math.hypot(vn, ve)
        heading = _clip(math.degrees(n.euler_rad[2]) % 360.0, 0, 359)
        alt = n.alt_amsl_m if n.origin_set else 0.0
        throttle = _clip(st.throttle * 100.0, 0, 100)
        return _M.MAVLink_vfr_hud_message(
            _f(ground), _f(ground), heading, throttle, _f(alt), _f(-vd)
        )

    def battery_status(self):
        b = self.status.battery
        volts = b.voltage_v or 0.0
        voltages = [U16_MAX] * 10
        mv = _clip(volts * 1000.0, 0, 10 * (U16_MAX - 1))
        i = 0
        while mv > 0 and i < 10:
            part = min(mv, U16_MAX - 1)
            voltages[i] = part
            mv -= part
            i += 1
        return _M.MAVLink_battery_status_message(
            0, _M.MAV_BATTERY_FUNCTION_ALL, _M.MAV_BATTERY_TYPE_LIPO, I16_MAX, voltages,
            _clip(b.current_a * 100.0, -1, I16_MAX, default=-1),
            _clip(b.consumed_mah, -1, 2**31 - 1, default=-1), -1,
            _clip(b.remaining_pct, -1, 100, default=-1),
        )  # fmt: skip

    def extended_sys_state(self):
        return _M.MAVLink_extended_sys_state_message(
            _M.MAV_VTOL_STATE_UNDEFINED, int(self.status.landed_state)
        )

    def home_position(self):
        home = self.status.home
        if home is None:
            return None
        x, y, z = home.pos_ned_m if home.pos_ned_m is not None else (0.0, 0.0, 0.0)
        return _M.MAVLink_home_position_message(
            _deg_e7(home.lat_deg), _deg_e7(home.lon_deg), _i32(home.alt_amsl_m * 1000.0),
            _f(x), _f(y), _f(z), [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, self.time_us,
        )  # fmt: skip

    def ekf_status_report(self):
        h = self.status.health
        flags = 0
        if h.attitude_ok:
            flags |= _M.EKF_ATTITUDE
        if h.vert_ok:
            flags |= _M.EKF_VELOCITY_VERT | _M.EKF_POS_VERT_ABS | _M.EKF_POS_VERT_AGL
        if h.horiz_pos_ok:
            flags |= (
                _M.EKF_VELOCITY_HORIZ | _M.EKF_POS_HORIZ_REL | _M.EKF_POS_HORIZ_ABS
                | _M.EKF_PRED_POS_HORIZ_REL | _M.EKF_PRED_POS_HORIZ_ABS
            )  # fmt: skip
        elif h.attitude_ok:
            flags |= _M.EKF_CONST_POS_MODE
        if not self.status.nav.origin_set:
            flags |= _M.EKF_UNINITIALIZED
        return _M.MAVLink_ekf_status_report_message(flags, 0.05, 0.05, 0.05, 0.05, 0.0, 0.0)

    def vibration_msg(self):
        vx, vy, vz = self.vibration.vibe_m_s2
        c = self.vibration.clipping
        return _M.MAVLink_vibration_message(self.time_us, vx, vy, vz, c[0], c[1], c[2])

    def servo_output_raw(self):
        motors = self.outputs.motor_cmd_norm if self.outputs is not None else (0.0,) * 4
        armed = self.outputs.armed if self.outputs is not None else False
        pwm = [_clip(1000.0 + 1000.0 * m, 1000, 2000) if armed else 1000 for m in motors]
        pwm += [0] * (16 - len(pwm))
        return _M.MAVLink_servo_output_raw_message(
            self.time_us & 0xFFFFFFFF, 0, *pwm[:8], *pwm[8:16]
        )

    def rc_channels(self):
        pilot = getattr(self.autopilot, "pilot", None)
        if pilot is None:
            chans = [1500, 1500, 1000, 1500]
        else:
            chans = [
                _clip(1500 + 500 * pilot.roll, 1000, 2000),
                _clip(1500 + 500 * pilot.pitch, 1000, 2000),  # stick back = nose up = high PWM
                _clip(1000 + 1000 * pilot.throttle, 1000, 2000),
                _clip(1500 + 500 * pilot.yaw, 1000, 2000),
            ]
        chans += [U16_MAX] * (18 - len(chans))
        return _M.MAVLink_rc_channels_message(self.time_boot_ms, 4, *chans, 255)

    def raw_imu(self):
        imu = self.imu
        if imu is None:
            return None
        ax, ay, az = (_i16(a / G0 * 1000.0) for a in imu.accel_frd_m_s2)
        gx, gy, gz = (_i16(g * 1000.0) for g in imu.gyro_frd_rad_s)
        mx, my, mz = (_i16(m * 1000.0) for m in self.mag.field_frd_gauss) if self.mag else (0, 0, 0)
        return _M.MAVLink_raw_imu_message(self.time_us, ax, ay, az, gx, gy, gz, mx, my, mz, 0, 0)

    def scaled_imu(self):
        imu = self.imu
        if imu is None:
            return None
        ax, ay, az = (_i16(a / G0 * 1000.0) for a in imu.accel_frd_m_s2)
        gx, gy, gz = (_i16(g * 1000.0) for g in imu.gyro_frd_rad_s)
        mx, my, mz = (_i16(m * 1000.0) for m in self.mag.field_frd_gauss) if self.mag else (0, 0, 0)
        return _M.MAVLink_scaled_imu_message(
            self.time_boot_ms, ax, ay, az, gx, gy, gz, mx, my, mz, 0
        )

    def scaled_pressure(self):
        b = self.baro
        if b is None:
            return None
        return _M.MAVLink_scaled_pressure_message(
            self.time_boot_ms, b.pressure_pa * 0.01, 0.0, _i16(b.temperature_c * 100.0), 0
        )

    def system_time(self):
        # No GPS time in HIL_GPS: unix time unknown (0), as ArduPilot reports before a GPS time.
        return _M.MAVLink_system_time_message(0, self.time_boot_ms)

    def power_status(self):
        return _M.MAVLink_power_status_message(5000, 0, 0)

    def meminfo(self):
        return _M.MAVLink_meminfo_message(65535, 65535, 131072)

    def nav_controller_output(self):
        sp = self.status.setpoints
        n = self.status.nav
        return _M.MAVLink_nav_controller_output_message(
            math.degrees(_f(sp.roll_rad)), math.degrees(_f(sp.pitch_rad)),
            _i16(math.degrees(_f(sp.yaw_rad))), _i16(math.degrees(_f(sp.yaw_rad))), 0,
            0.0, 0.0, 0.0,
        ) if n.origin_set else None  # fmt: skip

    def esc_telemetry(self):
        if self.esc_rpm is None:
            return None
        rpm = [_clip(r, 0, U16_MAX) for r in self.esc_rpm[:4]]
        return _M.MAVLink_esc_telemetry_1_to_4_message([0] * 4, [0] * 4, [0] * 4, [0] * 4, rpm,
                                                        [0] * 4)  # fmt: skip

    def pid_tuning(self) -> list[mavlink2.MAVLink_message] | None:
        """PID_TUNING per GCS_PID_MASK axis, from the controllers' last update."""
        try:
            mask = int(self.pid_mask())
        except (TypeError, ValueError):
            return None
        if mask <= 0:
            return None
        internals = self.autopilot.internals()
        out = []
        rate = internals.get("rate")
        if rate is not None:
            for bit, axis, pid in (
                (1, _M.PID_TUNING_ROLL, rate.roll),
                (2, _M.PID_TUNING_PITCH, rate.pitch),
                (4, _M.PID_TUNING_YAW, rate.yaw),
            ):
                if mask & bit:
                    out.append(_pid_message(axis, pid, 1.0))
        alt = internals.get("altitude")
        if mask & 8 and alt is not None:
            out.append(_pid_message(_M.PID_TUNING_ACCZ, alt.accel, -1.0))  # NED down -> up
        return out or None

    def wind(self):
        # No wind estimate (ArduCopter without EK3_DRAG fusion also reports zero).
        return _M.MAVLink_wind_message(0.0, 0.0, 0.0)

    def autopilot_version(self):
        uid = 0x5153_0000_0000_0000 | (self.sysid & 0xFFFF)  # "QS" + sysid: stable, non-zero
        return _M.MAVLink_autopilot_version_message(
            CAPABILITIES, FLIGHT_SW_VERSION, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0x1209, 0x5153,
            uid,
        )  # fmt: skip

    def builders(self) -> dict[str, Callable[[], mavlink2.MAVLink_message | None]]:
        return {
            "HEARTBEAT": self.heartbeat,
            "SYS_STATUS": self.sys_status,
            "ATTITUDE": self.attitude,
            "ATTITUDE_QUATERNION": self.attitude_quaternion,
            "ATTITUDE_TARGET": self.attitude_target,
            "GLOBAL_POSITION_INT": self.global_position_int,
            "LOCAL_POSITION_NED": self.local_position_ned,
            "GPS_RAW_INT": self.gps_raw_int,
            "VFR_HUD": self.vfr_hud,
            "BATTERY_STATUS": self.battery_status,
            "EXTENDED_SYS_STATE": self.extended_sys_state,
            "HOME_POSITION": self.home_position,
            "EKF_STATUS_REPORT": self.ekf_status_report,
            "VIBRATION": self.vibration_msg,
            "SERVO_OUTPUT_RAW": self.servo_output_raw,
            "RC_CHANNELS": self.rc_channels,
            "RAW_IMU": self.raw_imu,
            "SCALED_IMU": self.scaled_imu,
            "SCALED_PRESSURE": self.scaled_pressure,
            "SYSTEM_TIME": self.system_time,
            "POWER_STATUS": self.power_status,
            "MEMINFO": self.meminfo,
            "NAV_CONTROLLER_OUTPUT": self.nav_controller_output,
            "ESC_TELEMETRY_1_TO_4": self.esc_telemetry,
            "AUTOPILOT_VERSION": self.autopilot_version,
            "PID_TUNING": self.pid_tuning,
            "WIND": self.wind,
        }
