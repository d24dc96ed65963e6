"""The fcu's side of PX4's `simulator_mavlink` protocol: sensor frames in, motor commands out.

The sim sends HIL_SENSOR every lockstep step and, between them, HIL_GPS, HIL_STATE_QUATERNION
(ground truth), BATTERY_STATUS and ESC_TELEMETRY_1_TO_4 (motor rpm). This module turns each
HIL_SENSOR, together with whatever else arrived since the previous one, into one `SensorFrame`
for the control core, and answers with HIL_ACTUATOR_CONTROLS (lockstep flag set). The core never
sees MAVLink.

Wire units are converted here, once: hPa → Pa, degE7 → deg, mm → m, cm/s → m/s, mG → m/s².

Two ways in, one behaviour: `feed(rx)` takes a pymavlink message (what any `Link.poll()` gives),
`feed_payload(msg_id, payload)` takes the payload bytes of a whole, CRC-checked frame of one of
`WIRE_IDS` (the fcu's per-step receive path, `HilClientLink.next_frame`: no message objects on
the hot path). Both unpack with pymavlink's own wire layout and share the checks below, so they
give the same frames and counters (`tests/unit/fcu/test_hil_codec.py` holds them together).
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass
from operator import itemgetter

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from fcu.core.sensors import (  # make_*: the samples built positionally (no dataclass __init__)
    BatterySample,
    GpsSample,
    SensorFrame,
    TruthSample,
    make_baro_sample,
    make_imu_sample,
    make_mag_sample,
    make_sensor_frame,
    make_truth_sample,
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


class _Wire:
    """pymavlink's wire layout of one message: the payload struct and where each field starts
    in its unpacked tuple (fields are in wire order there, not in declaration order)."""

    __slots__ = ("at", "id", "size", "unpack")

    def __init__(self, cls) -> None:
        layout = struct.Struct(cls.unpacker.format)
        self.id = cls.id
        self.size = layout.size
        self.unpack = layout.unpack
        self.at = {
            name: sum(cls.lengths[:order])
            for name, order in zip(cls.fieldnames, cls.orders, strict=True)
        }


_W_SENSOR = _Wire(mavlink2.MAVLink_hil_sensor_message)
_W_GPS = _Wire(mavlink2.MAVLink_hil_gps_message)
_W_TRUTH = _Wire(mavlink2.MAVLink_hil_state_quaternion_message)
_W_BATTERY = _Wire(mavlink2.MAVLink_battery_status_message)
_W_ESC = _Wire(mavlink2.MAVLink_esc_telemetry_1_to_4_message)
_W_ARRAY = _Wire(mavlink2.MAVLink_debug_float_array_message)
HIL_SENSOR_ID = _W_SENSOR.id
#: Messages `HilDecoder.feed_payload` takes straight from the wire.
WIRE_IDS = frozenset(w.id for w in (_W_SENSOR, _W_GPS, _W_TRUTH, _W_BATTERY, _W_ESC, _W_ARRAY))
_WIRE = {w.id: w for w in (_W_SENSOR, _W_GPS, _W_TRUTH, _W_BATTERY, _W_ESC, _W_ARRAY)}
# HIL_SENSOR's wire order is its declaration order (8-byte time first, then the floats)
assert list(_W_SENSOR.at.values()) == list(range(16))
assert mavlink2.MAVLink_hil_sensor_message.unpacker.format == "<QfffffffffffffIB"
#: HIL_SENSOR's time, 13 floats and `fields_updated` unpacked in place by `sensor_from`, by
#: the payload's (trimmed) length: the flags' trailing zero bytes (and the zero `id`) are cut
#: off on the wire, so a frame with only IMU bits (< 256) is 61 bytes long, one with mag or
#: baro bits (< 65536) 62. Other lengths (63, or shorter than the floats) take the padded path.
_SENSOR_BY_LEN = {
    61: struct.Struct("<Q13fB"),
    62: struct.Struct("<Q13fH"),
    64: struct.Struct("<Q13fI"),
    65: struct.Struct("<Q13fI"),  # the `id` byte (the last) is not read
}
assert all(len(s.unpack(bytes(s.size))) == 15 for s in _SENSOR_BY_LEN.values())
_G = _W_GPS.at
_GPS_FIELDS = itemgetter(*(_G[n] for n in ("time_usec", "fix_type", "lat", "lon", "alt", "eph",
                                           "epv", "vn", "ve", "vd",
                                           "satellites_visible")))  # fmt: skip
_T = _W_TRUTH.at
_TRUTH_FIELDS = itemgetter(*(_T[n] for n in ("time_usec", "rollspeed", "pitchspeed", "yawspeed",
                                             "lat", "lon", "alt", "vx", "vy", "vz", "xacc", "yacc",
                                             "zacc")))  # fmt: skip
_TRUTH_Q = _T["attitude_quaternion"]
_BAT_V = _W_BATTERY.at["voltages"]
_BAT_I = _W_BATTERY.at["current_battery"]
_BAT_R = _W_BATTERY.at["battery_remaining"]
_ESC_RPM = _W_ESC.at["rpm"]
_ARR_T, _ARR_DATA = _W_ARRAY.at["time_usec"], _W_ARRAY.at["data"]
_ARR_LEN = mavlink2.MAVLink_debug_float_array_message.lengths[3]  # 58 floats
# the name's byte offset in the payload: after time_usec (uint64) and array_id (uint16)
assert mavlink2.MAVLink_debug_float_array_message.unpacker.format.startswith("<QH10s")
_ARR_NAME_AT = struct.calcsize("<QH")
_TRUTH_NAME_BYTES = TRUTH_ARRAY_NAME.encode()
# `HilDecoder.feed_from`'s in-place reads: the truth message whole (its wire order below), the
# array's name ("TRUTH" up to its first NUL, as `feed_payload` and pymavlink read it), the ESC rpm
_TRUTH_ID, _ARRAY_ID, _ESC_ID = _W_TRUTH.id, _W_ARRAY.id, _W_ESC.id
assert mavlink2.MAVLink_hil_state_quaternion_message.unpacker.format == "<Q4ffffiiihhhHHhhh"
_W_TRUTH_UNPACK_FROM = struct.Struct("<Q4ffffiiihhhHHhhh").unpack_from
_ARR_NAME_END = _ARR_NAME_AT + 10
assert len(_TRUTH_NAME_BYTES) == 5
_ESC_RPM_AT = struct.calcsize("<4H4H4H")  # voltage, current, totalcurrent before rpm
assert mavlink2.MAVLink_esc_telemetry_1_to_4_message.unpacker.format == "<4H4H4H4H4H4B"
assert _W_ESC.at["rpm"] == 12  # the fourth u16[4] in wire order
_ESC_RPM_END = _ESC_RPM_AT + 8
_ESC_RPM_UNPACK_FROM = struct.Struct("<4H").unpack_from


def _padded(payload, size: int):
    """A (possibly trimmed) MAVLink 2 payload at its full size, zero-padded as pymavlink pads."""
    n = len(payload)
    if n == size:
        return payload
    if n < size:
        return bytes(payload) + bytes(size - n)
    return payload[:size]


class HilDecoder:
    """Collects HIL messages into `SensorFrame`s (pure: no sockets, no clock)."""

    def __init__(self) -> None:
        self.counters = HilCounters()
        self._gps: GpsSample | None = None
        self._truth: TruthSample | None = None
        self._battery: BatterySample | None = None
        self.esc_rpm: tuple[float, ...] | None = None
        self._truth_array: tuple[int, object] | None = None  # (time_us, DEBUG_FLOAT_ARRAY.data)
        self._truth_raw: bytes | None = None  # the latest TRUTH array payload, not unpacked yet
        self.last_time_us = -1

    @property
    def truth_array(self) -> tuple[int, object] | None:
        """The latest DEBUG_FLOAT_ARRAY "TRUTH": (time_us, its data list), or None."""
        raw = self._truth_raw
        if raw is not None:  # from `feed_payload`: unpacked on first read (the recorder's)
            v = _W_ARRAY.unpack(_padded(raw, _W_ARRAY.size))
            self._truth_array = (int(v[_ARR_T]), list(v[_ARR_DATA : _ARR_DATA + _ARR_LEN]))
            self._truth_raw = None
        return self._truth_array

    @truth_array.setter
    def truth_array(self, value: tuple[int, object] | None) -> None:
        self._truth_array = value
        self._truth_raw = None

    @property
    def has_truth_array(self) -> bool:
        """Whether a DEBUG_FLOAT_ARRAY "TRUTH" came since `truth_array` was last cleared, without
        unpacking it (a recorder that builds /sim/truth from the HIL frames needs only this)."""
        return self._truth_raw is not None or self._truth_array is not None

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

    def feed_payload(self, msg_id: int, payload: bytes | memoryview) -> SensorFrame | None:
        """Take the payload of one whole, CRC-checked frame of a `WIRE_IDS` message (trimmed or
        not); return a frame when it completes one (HIL_SENSOR). Same result as `feed`."""
        if msg_id == HIL_SENSOR_ID:
            return self._sensor_values(_W_SENSOR.unpack(_padded(payload, _W_SENSOR.size))[:15])
        w = _WIRE[msg_id]
        if w is _W_ARRAY:
            raw = bytes(_padded(payload, w.size))
            if raw[_ARR_NAME_AT : _ARR_NAME_AT + 10].split(b"\x00", 1)[0] == _TRUTH_NAME_BYTES:
                self._truth_raw = raw  # unpacked when read: only the recorder reads it
            else:
                self.counters.other += 1
            return None
        v = w.unpack(_padded(payload, w.size))
        if w is _W_TRUTH:
            q = v[_TRUTH_Q : _TRUTH_Q + 4]
            self._truth_values(q, *_TRUTH_FIELDS(v))
        elif w is _W_ESC:
            r0, r1, r2, r3 = v[_ESC_RPM : _ESC_RPM + 4]
            self.esc_rpm = (float(r0), float(r1), float(r2), float(r3))
        elif w is _W_GPS:
            self._gps_values(*_GPS_FIELDS(v))
        else:
            self._battery_values(v[_BAT_V : _BAT_V + 10], v[_BAT_I], v[_BAT_R])
        return None

    def feed_from(self, msg_id: int, buf: bytearray, at: int, length: int) -> None:
        """`feed_payload(msg_id, buf[at:at + length])` for a message other than HIL_SENSOR,
        unpacked in place where the (trimmed) payload holds what is read: the truth quaternion
        message whole, the ESC rpm, the array's name (its payload is kept as it came).
        Same result as `feed_payload`."""
        if msg_id == _TRUTH_ID and length == _W_TRUTH.size:
            (t, qw, qx, qy, qz, p, q, r, lat, lon, alt, vx, vy, vz, _ias, _tas, xacc, yacc,
             zacc) = _W_TRUTH_UNPACK_FROM(buf, at)  # fmt: skip
            self._truth_values((qw, qx, qy, qz), t, p, q, r, lat, lon, alt, vx, vy, vz, xacc,
                               yacc, zacc)  # fmt: skip
            return
        if msg_id == _ARRAY_ID and length >= _ARR_NAME_END:
            name_at = at + _ARR_NAME_AT
            if buf.startswith(_TRUTH_NAME_BYTES, name_at) and not buf[name_at + 5]:
                self._truth_raw = bytes(buf[at : at + length])  # padded when read
            else:
                self.counters.other += 1
            return
        if msg_id == _ESC_ID and length >= _ESC_RPM_END:
            r0, r1, r2, r3 = _ESC_RPM_UNPACK_FROM(buf, at + _ESC_RPM_AT)
            self.esc_rpm = (float(r0), float(r1), float(r2), float(r3))
            return
        self.feed_payload(msg_id, memoryview(buf)[at : at + length])

    def sensor_from(self, buf: bytearray, at: int, length: int) -> SensorFrame | None:
        """`feed_payload(HIL_SENSOR_ID, buf[at:at + length])` without copying the payload out:
        the time, the 13 floats and the flags in one `unpack_from` for the usual (trimmed)
        lengths, the rest of `buf` beyond the payload not read. Same result as `feed_payload`."""
        layout = _SENSOR_BY_LEN.get(length)
        if layout is not None:
            return self._sensor_values(layout.unpack_from(buf, at))
        v = _W_SENSOR.unpack(_padded(buf[at : at + length], _W_SENSOR.size))
        return self._sensor_values(v[:15])

    def _sensor(self, m: mavlink2.MAVLink_hil_sensor_message) -> SensorFrame | None:
        return self._sensor_values(
            (int(m.time_usec), m.xacc, m.yacc, m.zacc, m.xgyro, m.ygyro, m.zgyro, m.xmag,
             m.ymag, m.zmag, m.abs_pressure, m.diff_pressure, m.pressure_alt, m.temperature,
             int(m.fields_updated)),
        )  # fmt: skip

    def _sensor_values(self, v: tuple) -> SensorFrame | None:
        """HIL_SENSOR fields in wire order (time_usec: int, xacc, ..., temperature,
        fields_updated: int), 15 values."""
        # Runs every control cycle: one tuple unpack, finiteness tested value by value.
        t, ax, ay, az, gx, gy, gz, mx, my, mz, p_hpa, _diff, _alt, temp_c, flags = v
        isfinite = math.isfinite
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
        imu = make_imu_sample(t, (ax, ay, az), (gx, gy, gz))
        baro = None
        if flags & _ABS_PRESSURE:
            if isfinite(p_hpa) and isfinite(temp_c) and p_hpa > 0:
                baro = make_baro_sample(t, p_hpa * 100.0, temp_c)
            else:
                self.counters.rejected += 1
        mag = None
        if flags & _MAG:
            if isfinite(mx) and isfinite(my) and isfinite(mz):
                mag = make_mag_sample(t, (mx, my, mz))
            else:
                self.counters.rejected += 1
        frame = make_sensor_frame(t, imu, baro, mag, self._gps, self._battery, self._truth)
        self._gps = self._battery = self._truth = None
        self.last_time_us = t
        self.counters.sensor_frames += 1
        return frame

    def _gps_msg(self, m: mavlink2.MAVLink_hil_gps_message) -> None:
        self._gps_values(m.time_usec, m.fix_type, m.lat, m.lon, m.alt, m.eph, m.epv, m.vn, m.ve,
                         m.vd, m.satellites_visible)  # fmt: skip

    def _gps_values(self, time_usec, fix_type, lat_e7, lon_e7, alt_mm, eph_cm, epv_cm, vn_cm_s,
                    ve_cm_s, vd_cm_s, satellites) -> None:  # fmt: skip
        lat, lon, alt = lat_e7 * 1e-7, lon_e7 * 1e-7, alt_mm * 1e-3
        vel = (vn_cm_s * 0.01, ve_cm_s * 0.01, vd_cm_s * 0.01)
        if not (-90 <= lat <= 90 and -180 <= lon <= 180):
            self.counters.rejected += 1
            return
        eph = eph_cm * 0.01 if eph_cm != 65535 else math.inf
        epv = epv_cm * 0.01 if epv_cm != 65535 else math.inf
        self._gps = GpsSample(
            time_us=int(time_usec),
            fix_type=int(fix_type),
            lat_deg=lat,
            lon_deg=lon,
            alt_amsl_m=alt,
            vel_ned_m_s=vel,
            eph_m=eph,
            epv_m=epv,
            satellites=int(satellites),
        )
        self.counters.gps += 1

    def _truth_msg(self, m: mavlink2.MAVLink_hil_state_quaternion_message) -> None:
        self._truth_values(m.attitude_quaternion, m.time_usec, m.rollspeed, m.pitchspeed,
                           m.yawspeed, m.lat, m.lon, m.alt, m.vx, m.vy, m.vz, m.xacc, m.yacc,
                           m.zacc)  # fmt: skip

    def _truth_values(self, quaternion, time_usec, p, q_rate, r, lat_e7, lon_e7, alt_mm, vx_cm_s,
                      vy_cm_s, vz_cm_s, xacc_mg, yacc_mg, zacc_mg) -> None:  # fmt: skip
        qw, qx, qy, qz = quaternion
        q = (float(qw), float(qx), float(qy), float(qz))
        isfinite = math.isfinite
        if not (
            isfinite(q[0]) and isfinite(q[1]) and isfinite(q[2]) and isfinite(q[3])
            and isfinite(p) and isfinite(q_rate) and isfinite(r)
        ):  # fmt: skip
            self.counters.rejected += 1
            return
        self._truth = make_truth_sample(
            int(time_usec),
            q,
            (p, q_rate, r),
            lat_e7 * 1e-7,
            lon_e7 * 1e-7,
            alt_mm * 1e-3,
            (vx_cm_s * 0.01, vy_cm_s * 0.01, vz_cm_s * 0.01),
            (xacc_mg * 1e-3 * G0_M_S2, yacc_mg * 1e-3 * G0_M_S2, zacc_mg * 1e-3 * G0_M_S2),
        )
        self.counters.truth += 1

    def _battery_msg(self, m: mavlink2.MAVLink_battery_status_message) -> None:
        self._battery_values(m.voltages, m.current_battery, m.battery_remaining)

    def _battery_values(self, voltages_mv, current_ca, remaining_pct) -> None:
        # Total voltage: the sum of the valid cell entries (UINT16_MAX = unused), as ArduPilot
        # splits a pack voltage that does not fit one uint16 over several entries.
        mv = [v for v in voltages_mv if v != 65535]
        if not mv:
            self.counters.rejected += 1
            return
        current = current_ca * 0.01 if current_ca >= 0 else math.nan
        self._battery = BatterySample(
            time_us=self.last_time_us,
            voltage_v=sum(mv) * 1e-3,
            current_a=current,
            remaining_pct=float(remaining_pct),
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
