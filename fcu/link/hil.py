"""The fcu's side of PX4's `simulator_mavlink` protocol: sensor frames in, motor commands out.

The sim sends HIL_SENSOR every lockstep step and, between them, HIL_GPS, HIL_STATE_QUATERNION
(ground truth), BATTERY_STATUS and ESC_TELEMETRY_1_TO_4 (motor rpm). This module turns each
HIL_SENSOR, together with whatever else arrived since the previous one, into one `SensorFrame`
for the control core, and answers with HIL_ACTUATOR_CONTROLS (lockstep flag set). The core never
sees MAVLink.

Wire units are converted here, once: hPa → Pa, degE7 → deg, mm → m, cm/s → m/s, mG → m/s².
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from fcu.core.sensors import (
    BaroSample,
    BatterySample,
    GpsSample,
    ImuSample,
    MagSample,
    SensorFrame,
    TruthSample,
)
from fcu.link.transports import Received

# HIL_SENSOR.fields_updated bits (MAVLink HIL_SENSOR_UPDATED_FLAGS)
_ACC = 0b111
_GYRO = 0b111 << 3
_MAG = 0b111 << 6
_ABS_PRESSURE = 1 << 9
_TEMPERATURE = 1 << 12
_RESET = 1 << 31

G0_M_S2 = 9.80665
HIL_LOCKSTEP_FLAG = 1  # HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP
ARMED_MODE_FLAG = mavlink2.MAV_MODE_FLAG_SAFETY_ARMED


#: Layout of the sim's full ground truth, DEBUG_FLOAT_ARRAY name "TRUTH", array_id 1 (a wire
#: format: it must equal `sim.hil_messages.TRUTH_GROUPS`, which a test checks). The fcu does not
#: use it for control — it goes to the recording as /sim/truth (forces, moments, rotor speeds).
TRUTH_ARRAY_NAME = "TRUTH"
TRUTH_GROUPS: tuple[tuple[str, int], ...] = (
    ("pos_ned_m", 3),
    ("vel_ned_m_s", 3),
    ("q_wxyz", 4),
    ("omega_frd_rad_s", 3),
    ("accel_ned_m_s2", 3),
    ("motor_omega_rad_s", 4),
    ("motor_current_a", 4),
    ("rotor_thrust_n", 4),
    ("force_frd_n", 3),
    ("moment_frd_nm", 3),
    ("battery_voltage_v", 1),
    ("battery_current_a", 1),
    ("battery_soc", 1),
    ("wind_ned_m_s", 3),
    ("on_ground", 1),
)


def decode_truth_array(data) -> dict[str, object]:
    """DEBUG_FLOAT_ARRAY "TRUTH" data -> {field: float or tuple} by `TRUTH_GROUPS`."""
    out: dict[str, object] = {}
    i = 0
    for name, size in TRUTH_GROUPS:
        out[name] = float(data[i]) if size == 1 else tuple(float(v) for v in data[i : i + size])
        i += size
    out["on_ground"] = bool(out["on_ground"])
    return out


@dataclass(slots=True)
class HilCounters:
    sensor_frames: int = 0
    gps: int = 0
    truth: int = 0
    battery: int = 0
    rejected: int = 0  # non-finite or out-of-range sensor values dropped
    other: int = 0


def _finite(*values: float) -> bool:
    return all(math.isfinite(v) for v in values)


class HilDecoder:
    """Collects HIL messages into `SensorFrame`s (pure: no sockets, no clock)."""

    def __init__(self) -> None:
        self.counters = HilCounters()
        self._gps: GpsSample | None = None
        self._truth: TruthSample | None = None
        self._battery: BatterySample | None = None
        self.esc_rpm: tuple[float, ...] | None = None
        self.truth_array: tuple[int, object] | None = None  # (time_us, DEBUG_FLOAT_ARRAY.data)
        self.last_time_us = -1

    def feed(self, rx: Received) -> SensorFrame | None:
        """Take one message from the sim; return a frame when it completes one (HIL_SENSOR)."""
        msg = rx.msg
        kind = msg.get_type()
        if kind == "HIL_SENSOR":
            return self._sensor(msg)
        if kind == "HIL_GPS":
            self._gps_msg(msg)
        elif kind == "HIL_STATE_QUATERNION":
            self._truth_msg(msg)
        elif kind == "BATTERY_STATUS":
            self._battery_msg(msg)
        elif kind in ("ESC_TELEMETRY_1_TO_4", "ESC_STATUS"):
            self.esc_rpm = tuple(float(r) for r in msg.rpm)
        elif kind == "DEBUG_FLOAT_ARRAY" and msg.name == TRUTH_ARRAY_NAME:
            self.truth_array = (int(msg.time_usec), msg.data)
        else:
            self.counters.other += 1
        return None

    def _sensor(self, m: mavlink2.MAVLink_hil_sensor_message) -> SensorFrame | None:
        # Runs every control cycle: finiteness tested value by value, no generators.
        isfinite = math.isfinite
        t = int(m.time_usec)
        flags = int(m.fields_updated)
        ax, ay, az, gx, gy, gz = m.xacc, m.yacc, m.zacc, m.xgyro, m.ygyro, m.zgyro
        if not (
            isfinite(ax)
            and isfinite(ay)
            and isfinite(az)
            and isfinite(gx)
            and isfinite(gy)
            and isfinite(gz)
            and t >= 0
        ):
            self.counters.rejected += 1
            return None
        imu = ImuSample(t, (ax, ay, az), (gx, gy, gz))
        baro = None
        if flags & _ABS_PRESSURE:
            p_hpa, temp_c = m.abs_pressure, m.temperature
            if isfinite(p_hpa) and isfinite(temp_c) and p_hpa > 0:
                baro = BaroSample(t, p_hpa * 100.0, temp_c)
            else:
                self.counters.rejected += 1
        mag = None
        if flags & _MAG:
            mx, my, mz = m.xmag, m.ymag, m.zmag
            if isfinite(mx) and isfinite(my) and isfinite(mz):
                mag = MagSample(t, (mx, my, mz))
            else:
                self.counters.rejected += 1
        frame = SensorFrame(
            time_us=t,
            imu=imu,
            baro=baro,
            mag=mag,
            gps=self._gps,
            battery=self._battery,
            truth=self._truth,
        )
        self._gps = None
        self._battery = None
        self._truth = None
        self.last_time_us = t
        self.counters.sensor_frames += 1
        return frame

    def _gps_msg(self, m: mavlink2.MAVLink_hil_gps_message) -> None:
        lat, lon, alt = m.lat * 1e-7, m.lon * 1e-7, m.alt * 1e-3
        vel = (m.vn * 0.01, m.ve * 0.01, m.vd * 0.01)
        if not (-90 <= lat <= 90 and -180 <= lon <= 180):
            self.counters.rejected += 1
            return
        eph = m.eph * 0.01 if m.eph != 65535 else math.inf
        epv = m.epv * 0.01 if m.epv != 65535 else math.inf
        self._gps = GpsSample(
            time_us=int(m.time_usec),
            fix_type=int(m.fix_type),
            lat_deg=lat,
            lon_deg=lon,
            alt_amsl_m=alt,
            vel_ned_m_s=vel,
            eph_m=eph,
            epv_m=epv,
            satellites=int(m.satellites_visible),
        )
        self.counters.gps += 1

    def _truth_msg(self, m: mavlink2.MAVLink_hil_state_quaternion_message) -> None:
        q = tuple(float(x) for x in m.attitude_quaternion)
        if not _finite(*q, m.rollspeed, m.pitchspeed, m.yawspeed):
            self.counters.rejected += 1
            return
        self._truth = TruthSample(
            time_us=int(m.time_usec),
            q_wxyz=q,
            omega_frd_rad_s=(m.rollspeed, m.pitchspeed, m.yawspeed),
            lat_deg=m.lat * 1e-7,
            lon_deg=m.lon * 1e-7,
            alt_amsl_m=m.alt * 1e-3,
            vel_ned_m_s=(m.vx * 0.01, m.vy * 0.01, m.vz * 0.01),
            accel_frd_m_s2=(
                m.xacc * 1e-3 * G0_M_S2,
                m.yacc * 1e-3 * G0_M_S2,
                m.zacc * 1e-3 * G0_M_S2,
            ),
        )
        self.counters.truth += 1

    def _battery_msg(self, m: mavlink2.MAVLink_battery_status_message) -> None:
        # Total voltage: the sum of the valid cell entries (UINT16_MAX = unused), as ArduPilot
        # splits a pack voltage that does not fit one uint16 over several entries.
        mv = [v for v in m.voltages if v != 65535]
        if not mv:
            self.counters.rejected += 1
            return
        current = m.current_battery * 0.01 if m.current_battery >= 0 else math.nan
        self._battery = BatterySample(
            time_us=self.last_time_us,
            voltage_v=sum(mv) * 1e-3,
            current_a=current,
            remaining_pct=float(m.battery_remaining),
        )
        self.counters.battery += 1


def actuator_message(
    time_us: int, motors: tuple[float, ...] | list[float], armed: bool
) -> mavlink2.MAVLink_hil_actuator_controls_message:
    """HIL_ACTUATOR_CONTROLS answering the sensor frame of `time_us` (lockstep flag set)."""
    controls = [0.0] * 16
    for i, v in enumerate(motors[:16]):
        controls[i] = v if math.isfinite(v) else 0.0
    mode = ARMED_MODE_FLAG if armed else 0
    return mavlink2.MAVLink_hil_actuator_controls_message(
        time_us, controls, mode, HIL_LOCKSTEP_FLAG
    )
