"""The HIL wire format (PX4 `simulator_mavlink`): sim readings -> MAVLink bytes, bytes -> events.

Sans-I/O: `HilEncoder` builds frames with pymavlink, `HilDecoder` parses a byte stream with
pymavlink (robust parsing: garbage and bad CRC come back as BAD_DATA instead of raising) into
typed events, and counts everything it drops. The per-step and 100 Hz frames (HIL_SENSOR,
HIL_STATE_QUATERNION, DEBUG_FLOAT_ARRAY, ESC_TELEMETRY_1_TO_4 out; HIL_ACTUATOR_CONTROLS in) go
through `sim.hil_codec` instead: the same bytes and values, without pymavlink's per-frame
overhead (tests/unit/sim/test_hil_codec.py checks them against pymavlink byte for byte).
Dialect: ardupilotmega (a superset of common), so whatever an ArduPilot- or PX4-flavoured
autopilot sends parses.

Wire units (MAVLink): HIL_SENSOR pressure hPa, mag gauss, SI otherwise; HIL_GPS degE7, mm, cm,
cm/s, cdeg; HIL_STATE_QUATERNION degE7, mm, cm/s, milli-g; BATTERY_STATUS mV, cA, mAh, %.
ESC telemetry goes out as ArduPilot's ESC_TELEMETRY_1_TO_4 (rpm, V, A): pymavlink 2.4.50 ships no
ESC_STATUS (291) in any dialect, and ArduPilot GCSs (MAVProxy, Mission Planner) display this one.

Full ground truth (forces, moments, motor and battery internals) goes out beside
HIL_STATE_QUATERNION as DEBUG_FLOAT_ARRAY (350): name "TRUTH", array_id 1, time_usec = sim time,
`data[58]` float32 in the order of `TRUTH_FIELDS` (SI, NED/FRD, unused tail zero).

Identity: the sim sends as sysid 1, compid 51 (MAV_COMP_ID_USER27) by default. PX4's side of the
protocol ignores the ids; a distinct component id keeps sim traffic recognisable in merged logs.
"""

from __future__ import annotations

import math
import operator
import struct
from dataclasses import dataclass, field

import numpy as np
from fastcrc.crc16 import mcrf4xx
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from sim.geo import LocalTangentFrame
from sim.hil_codec import (
    HEADER_LEN,
    HIL_ACTUATOR_CONTROLS_ID,
    clean_actuator_frame,
    decode_actuator_payload,
    finish_frame,
    frame_plan,
    lean_frame,
    split_frames,
    write_frame,
)
from sim.physics import layout as L
from sim.physics.state import VehicleState
from sim.physics.view import VehicleView
from sim.sensors import G0_M_S2, GpsReading, SensorReadings

DEFAULT_SYSID = 1
DEFAULT_COMPID = 51  # MAV_COMP_ID_USER27

# HIL_SENSOR.fields_updated (MAVLink HIL_SENSOR_UPDATED_FLAGS)
FIELDS_ACCEL = 0b111
FIELDS_GYRO = 0b111 << 3
FIELDS_MAG = 0b111 << 6
FIELD_ABS_PRESSURE = 1 << 9
FIELD_PRESSURE_ALT = 1 << 11
FIELD_TEMPERATURE = 1 << 12
FIELDS_BARO = FIELD_ABS_PRESSURE | FIELD_PRESSURE_ALT | FIELD_TEMPERATURE

LOCKSTEP_FLAG = 1  # HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP
_RAD_S_TO_RPM = 60.0 / (2.0 * math.pi)
_ZEROS4 = (0, 0, 0, 0)
_ESC_MSG = mavlink2.MAVLink_esc_telemetry_1_to_4_message

#: DEBUG_FLOAT_ARRAY carrying the full ground truth: its name and array_id.
TRUTH_NAME = "TRUTH"
TRUTH_ARRAY_ID = 1
TRUTH_DATA_LEN = 58  # DEBUG_FLOAT_ARRAY.data length on the wire

#: The truth array's groups in wire order: (VehicleState field, number of floats). SI units;
#: world NED, body FRD, q rotates body -> world; motors in ArduCopter order; on_ground 1.0/0.0.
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

#: One name per float of DEBUG_FLOAT_ARRAY "TRUTH".data, in order: "pos_ned_m[0]" ... for
#: vectors, the bare field name for scalars. data[len(TRUTH_FIELDS):] is zero.
TRUTH_FIELDS: tuple[str, ...] = tuple(
    name if size == 1 else f"{name}[{i}]" for name, size in TRUTH_GROUPS for i in range(size)
)
assert len(TRUTH_FIELDS) == 41 <= TRUTH_DATA_LEN
_TRUTH_PAD = [0.0] * (TRUTH_DATA_LEN - len(TRUTH_FIELDS))
#: Where each TRUTH group sits in a `VehicleView`'s vector (sim.physics.layout), for reading
#: the truth of the lockstep fast path with one fancy index instead of 15 attribute reads.
_VIEW_OFFSETS = {
    "pos_ned_m": L.V_POS,
    "vel_ned_m_s": L.V_VEL,
    "q_wxyz": L.V_QUAT,
    "omega_frd_rad_s": L.V_OMEGA,
    "accel_ned_m_s2": L.V_ACCEL_NED,
    "motor_omega_rad_s": L.V_MOTOR_W,
    "motor_current_a": L.V_MOTOR_I,
    "rotor_thrust_n": L.V_THRUST,
    "force_frd_n": L.V_FORCE_FRD,
    "moment_frd_nm": L.V_MOMENT_FRD,
    "battery_voltage_v": L.V_BATT_V,
    "battery_current_a": L.V_BATT_I,
    "battery_soc": L.V_BATT_SOC,
    "wind_ned_m_s": L.V_WIND_NED,
}
_TRUTH_VIEW_INDEX = np.array(
    [_VIEW_OFFSETS[name] + i for name, size in TRUTH_GROUPS[:-1] for i in range(size)]
)  # every field but on_ground, a bool on the view
assert TRUTH_GROUPS[-1] == ("on_ground", 1)
#: TRUTH's 40 view floats taken from `VehicleView.buf.tolist()` in one C call.
_TRUTH_GET = operator.itemgetter(*_TRUTH_VIEW_INDEX.tolist())
_TRUTH_F32 = struct.Struct(f"<{len(TRUTH_FIELDS)}f")  # the 41 floats, as struct's 'f' packs
_STATE_Q_MSG = mavlink2.MAVLink_hil_state_quaternion_message
_SENSOR_MSG = mavlink2.MAVLink_hil_sensor_message
assert _SENSOR_MSG.unpacker.format.endswith("IB") and _SENSOR_MSG.id < 0x10000
#: Where HIL_SENSOR.fields_updated starts in the payload (60; `id` is the last byte, 64).
_SENSOR_BITS_AT = struct.calcsize(_SENSOR_MSG.unpacker.format) - 5
_SENSOR_ID_LO = _SENSOR_MSG.id
_SENSOR_CRC_EXTRA = _SENSOR_MSG.crc_extra
_TRUTH_HEAD = struct.Struct("<QH10s")  # DEBUG_FLOAT_ARRAY wire order: time_usec, array_id, name
_TRUTH_ZERO_TAIL = bytes(4 * len(_TRUTH_PAD))
_TRUTH_NAME_BYTES = TRUTH_NAME.encode("ascii")
UINT16_UNKNOWN = 65535
MOTOR_COUNT = 4


def fields_updated(readings: SensorReadings) -> int:
    """HIL_SENSOR `fields_updated` bitmask for the sensors that updated on this step."""
    bits = 0
    if readings.imu_updated:
        bits |= FIELDS_ACCEL | FIELDS_GYRO
    if readings.mag_updated:
        bits |= FIELDS_MAG
    if readings.baro_updated:
        bits |= FIELDS_BARO
    return bits


def _clip_int(value: float, lo: int, hi: int) -> int:
    """Round half to even and clip to lo..hi; NaN and infinities -> 0."""
    try:
        v = round(value)
    except (ValueError, OverflowError):  # NaN, +-inf
        return 0
    return lo if v < lo else hi if v > hi else v


def _u16_cm(value_m: float) -> int:
    if not math.isfinite(value_m):
        return UINT16_UNKNOWN
    return _clip_int(value_m * 100.0, 0, UINT16_UNKNOWN - 1)


class HilEncoder:
    """Packs the sim's outgoing HIL messages. Holds one pymavlink encoder (sequence numbers).

    Each message has a `*_fields` method (the constructor-order field values, wire units), a
    bytes method (one frame) and, for the lockstep step, `write(cls, fields, buf, view, off)`
    which packs the frame straight into the caller's step buffer.
    """

    def __init__(
        self, sysid: int = DEFAULT_SYSID, compid: int = DEFAULT_COMPID, *, lean: bool = True
    ) -> None:
        if not (1 <= sysid <= 255 and 0 <= compid <= 255):
            raise ValueError(f"sysid must be 1..255 and compid 0..255, got {sysid}, {compid}")
        self._mav = mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        #: Pack the per-step and 100 Hz messages with `sim.hil_codec` (same bytes as pymavlink);
        #: False packs everything with pymavlink (the reference, for tests and the benchmark).
        self.lean = lean
        self._sensor_plan = frame_plan(mavlink2.MAVLink_hil_sensor_message)
        self._truth_plan = frame_plan(mavlink2.MAVLink_debug_float_array_message)
        self._truth_f32 = np.zeros(len(TRUTH_FIELDS), dtype="<f4")
        self._esc_plan = frame_plan(_ESC_MSG)
        self._state_q_plan = frame_plan(_STATE_Q_MSG)
        assert self._state_q_plan.parts[1] == (1, 4)  # the quaternion: wire = constructor order
        assert self._esc_plan.parts == ((1, 4), (2, 4), (3, 4), (4, 4), (5, 4), (0, 4))

    @property
    def signing(self) -> bool:
        """True while outgoing frames are signed (then pymavlink packs every frame)."""
        return self._mav.signing.sign_outgoing

    @property
    def seq(self) -> int:
        """MAVLink sequence number of the next frame (0..255); frames packed elsewhere in this
        link's name (`sim.lockstep_kernel`) advance it here."""
        return self._mav.seq

    @seq.setter
    def seq(self, value: int) -> None:
        self._mav.seq = value

    @property
    def ids(self) -> tuple[int, int]:
        """(sysid, compid) the frames are sent as."""
        return self._mav.srcSystem, self._mav.srcComponent

    def _lean_pack(self, cls, fields: tuple) -> bytes | None:
        """`cls(*fields).pack()` bytes via `sim.hil_codec` when lean (None: use pymavlink)."""
        mav = self._mav
        if not self.lean or mav.signing.sign_outgoing:
            return None
        frame = lean_frame(cls, fields, mav.seq, mav.srcSystem, mav.srcComponent)
        mav.seq = (mav.seq + 1) & 0xFF
        return frame

    def _frame(self, cls, fields: tuple) -> bytes:
        return self._lean_pack(cls, fields) or self.pack(cls(*fields))

    def write(self, cls, fields: tuple, buf: bytearray, view: memoryview, offset: int) -> int:
        """Write `cls(*fields)` as the next frame into `buf` at `offset`; returns its end.

        `view` is `memoryview(buf)`. Lean: packed in place (`sim.hil_codec.write_frame`);
        otherwise (reference encoder, or signing) pymavlink's bytes are copied in.
        """
        mav = self._mav
        if self.lean and not mav.signing.sign_outgoing:
            plan = frame_plan(cls)
            seq = mav.seq
            mav.seq = (seq + 1) & 0xFF
            return write_frame(
                plan, buf, view, offset, seq, mav.srcSystem, mav.srcComponent,
                plan.wire_values(fields),
            )  # fmt: skip
        frame = self.pack(cls(*fields))
        end = offset + len(frame)
        buf[offset:end] = frame
        return end

    def gather(self, state: VehicleState | VehicleView) -> list[float] | None:
        """A live `VehicleView`'s whole vector as floats (`layout.V_*` order), read once for
        this step's TRUTH, HIL_STATE_QUATERNION and ESC frames (the `gathered` argument of
        their writers: Python floats and struct calls, no numpy call per frame); None where
        those read `state` themselves (a `VehicleState`, the reference encoder, signing)."""
        if type(state) is not VehicleView or not self.lean or self._mav.signing.sign_outgoing:
            return None
        return state.buf.tolist()

    def write_hil_sensor(
        self, r: SensorReadings, buf: bytearray, view: memoryview, offset: int
    ) -> int:
        """`write` of this step's HIL_SENSOR (the every-step frame, packed without a tuple)."""
        mav = self._mav
        if not self.lean or mav.signing.sign_outgoing:
            return self.write(
                mavlink2.MAVLink_hil_sensor_message, self.hil_sensor_fields(r), buf, view, offset
            )
        ax, ay, az = r.imu.accel_frd_m_s2
        gx, gy, gz = r.imu.gyro_frd_rad_s
        mx, my, mz = r.mag.field_frd_gauss
        baro = r.baro
        bits = FIELDS_ACCEL | FIELDS_GYRO if r.imu_updated else 0
        if r.mag_updated:
            bits |= FIELDS_MAG
        if r.baro_updated:
            bits |= FIELDS_BARO
        seq = mav.seq
        mav.seq = (seq + 1) & 0xFF
        if not bits:  # nothing updated (an IMU slower than the step): the general trim
            return write_frame(
                self._sensor_plan, buf, view, offset, seq, mav.srcSystem, mav.srcComponent,
                (r.time_us, ax, ay, az, gx, gy, gz, mx, my, mz, baro.pressure_pa * 0.01, 0.0,
                 baro.pressure_alt_m, baro.temperature_c, 0, 0),
            )  # fmt: skip
        # The payload ends with fields_updated (uint32 LE, bits < 2**13) and id (0): trimmed
        # to the last non-zero byte of `bits`, as MAVLink 2 trims trailing zeros.
        plen = _SENSOR_BITS_AT + 2 if bits >> 8 else _SENSOR_BITS_AT + 1
        self._sensor_plan.struct.pack_into(
            buf, offset, 0xFD, plen, 0, 0, seq, mav.srcSystem, mav.srcComponent,
            _SENSOR_ID_LO, 0, r.time_us, ax, ay, az, gx, gy, gz, mx, my, mz,
            baro.pressure_pa * 0.01, 0.0, baro.pressure_alt_m, baro.temperature_c, bits, 0,
        )  # fmt: skip
        end = offset + HEADER_LEN + plen
        buf[end] = _SENSOR_CRC_EXTRA  # the CRC covers len..payload, then CRC_EXTRA
        crc = mcrf4xx(view[offset + 1 : end + 1])
        buf[end] = crc & 0xFF
        buf[end + 1] = crc >> 8
        return end + 2

    def write_truth(
        self,
        state: VehicleState | VehicleView,
        time_us: int,
        buf: bytearray,
        view: memoryview,
        offset: int,
        gathered: list[float] | None = None,
    ) -> int:
        """`write` of DEBUG_FLOAT_ARRAY "TRUTH"; from a live `VehicleView` the 41 floats go
        straight into the frame (float32, round to nearest, as struct's 'f'), packed from
        `gathered` (this step's `gather(state)`) or converted by numpy; a finite value beyond
        float32 becomes inf instead of raising (numpy's cast, where struct would raise)."""
        mav = self._mav
        if type(state) is not VehicleView or not self.lean or mav.signing.sign_outgoing:
            return self.write(
                mavlink2.MAVLink_debug_float_array_message, self.truth_fields(state, time_us),
                buf, view, offset,
            )  # fmt: skip
        start = offset + HEADER_LEN
        _TRUTH_HEAD.pack_into(buf, start, time_us, TRUTH_ARRAY_ID, _TRUTH_NAME_BYTES)
        data = start + _TRUTH_HEAD.size
        tail = data + _TRUTH_F32.size
        packed = False
        if gathered is not None:
            try:
                _TRUTH_F32.pack_into(
                    buf, data, *_TRUTH_GET(gathered), 1.0 if gathered[L.V_ON_GROUND] > 0.5 else 0.0
                )
                packed = True
            except OverflowError:  # a finite value beyond float32: numpy's cast makes it inf
                pass
        if not packed:
            f32 = self._truth_f32
            f32[:-1] = state.buf[_TRUTH_VIEW_INDEX]
            f32[-1] = 1.0 if state.on_ground else 0.0
            buf[data:tail] = f32.tobytes()
        buf[tail : tail + len(_TRUTH_ZERO_TAIL)] = _TRUTH_ZERO_TAIL
        seq = mav.seq
        mav.seq = (seq + 1) & 0xFF
        return finish_frame(
            self._truth_plan, buf, view, offset, seq, mav.srcSystem, mav.srcComponent
        )

    def pack(self, msg: mavlink2.MAVLink_message) -> bytes:
        """Serialise any message with this link's ids and the next sequence number.

        pymavlink's `msg.pack(mav)` does not advance `mav.seq` (only `mav.send` does), so it
        is advanced here: receivers use the sequence to count lost frames.
        """
        mav = self._mav
        frame = msg.pack(mav)
        mav.seq = (mav.seq + 1) & 0xFF
        return frame

    @staticmethod
    def hil_sensor_fields(r: SensorReadings, sensor_id: int = 0) -> tuple:
        """HIL_SENSOR fields: every sensor's latest value, the updated bits of this step."""
        ax, ay, az = r.imu.accel_frd_m_s2
        gx, gy, gz = r.imu.gyro_frd_rad_s
        mx, my, mz = r.mag.field_frd_gauss
        baro = r.baro
        return (
            r.time_us,
            ax,
            ay,
            az,
            gx,
            gy,
            gz,
            mx,
            my,
            mz,
            baro.pressure_pa * 0.01,  # hPa
            0.0,  # no airspeed sensor
            baro.pressure_alt_m,
            baro.temperature_c,
            fields_updated(r),
            sensor_id,
        )

    def hil_sensor(self, r: SensorReadings, sensor_id: int = 0) -> bytes:
        """HIL_SENSOR with every field's latest value and the updated bits of this step."""
        return self._frame(
            mavlink2.MAVLink_hil_sensor_message, self.hil_sensor_fields(r, sensor_id)
        )

    @staticmethod
    def hil_gps_fields(gps: GpsReading, time_us: int) -> tuple:
        """HIL_GPS fields for one receiver solution (stamped with the time it is delivered)."""
        vn, ve, vd = gps.vel_ned_m_s
        ground_m_s = math.hypot(vn, ve)
        if gps.fix_type >= 2 and ground_m_s > 0.2:
            cog_cdeg = _clip_int(math.degrees(math.atan2(ve, vn)) % 360.0 * 100.0, 0, 35999)
        else:
            cog_cdeg = UINT16_UNKNOWN
        return (
            time_us,
            gps.fix_type,
            _clip_int(gps.lat_deg * 1e7, -900_000_000, 900_000_000),
            _clip_int(gps.lon_deg * 1e7, -1_800_000_000, 1_800_000_000),
            _clip_int(gps.alt_amsl_m * 1000.0, -(2**31), 2**31 - 1),
            _u16_cm(gps.eph_m),
            _u16_cm(gps.epv_m),
            _u16_cm(ground_m_s) if gps.fix_type >= 2 else UINT16_UNKNOWN,
            _clip_int(vn * 100.0, -32767, 32767),
            _clip_int(ve * 100.0, -32767, 32767),
            _clip_int(vd * 100.0, -32767, 32767),
            cog_cdeg,
            _clip_int(gps.satellites, 0, 254),
            0,
            0,  # yaw: not available
        )

    def hil_gps(self, gps: GpsReading, time_us: int) -> bytes:
        """HIL_GPS for one receiver solution (stamped with the time it is delivered).

        Packed by pymavlink (10 Hz: not worth a lean path of its own here; `write` packs it
        lean inside a lockstep step).
        """
        return self.pack(mavlink2.MAVLink_hil_gps_message(*self.hil_gps_fields(gps, time_us)))

    @staticmethod
    def hil_state_quaternion_fields(
        state: VehicleState, time_us: int, frame: LocalTangentFrame
    ) -> tuple:
        """HIL_STATE_QUATERNION fields: ground truth attitude, rates, position, velocity, accel."""
        geo = frame.ned_to_geodetic(state.pos_ned_m)
        vn, ve, vd = state.vel_ned_m_s.tolist()
        wn, we, wd = state.wind_ned_m_s.tolist()
        airspeed_m_s = math.sqrt((vn - wn) ** 2 + (ve - we) ** 2 + (vd - wd) ** 2)
        p, q, r = state.omega_frd_rad_s.tolist()
        k = 1000.0 / G0_M_S2  # m/s^2 -> milli-g
        sx, sy, sz = state.specific_force_frd_m_s2.tolist()
        return (
            time_us,
            state.q_wxyz.tolist(),
            p,
            q,
            r,
            _clip_int(geo.lat_deg * 1e7, -900_000_000, 900_000_000),
            _clip_int(geo.lon_deg * 1e7, -1_800_000_000, 1_800_000_000),
            _clip_int(geo.alt_amsl_m * 1000.0, -(2**31), 2**31 - 1),
            _clip_int(vn * 100.0, -32767, 32767),
            _clip_int(ve * 100.0, -32767, 32767),
            _clip_int(vd * 100.0, -32767, 32767),
            _u16_cm(airspeed_m_s),
            _u16_cm(airspeed_m_s),
            _clip_int(sx * k, -32767, 32767),
            _clip_int(sy * k, -32767, 32767),
            _clip_int(sz * k, -32767, 32767),
        )

    def write_state_quaternion(
        self,
        state: VehicleState | VehicleView,
        time_us: int,
        frame: LocalTangentFrame,
        buf: bytearray,
        view: memoryview,
        offset: int,
        gathered: list[float] | None = None,
    ) -> int:
        """`write` of HIL_STATE_QUATERNION; from a live `VehicleView` its 19 inputs come from
        one read of the vector (`gathered`: this step's `gather(state)`, if made) and the
        payload values are laid out directly (same values as `hil_state_quaternion_fields`:
        the same float64 numbers in the same arithmetic)."""
        mav = self._mav
        if type(state) is not VehicleView or not self.lean or mav.signing.sign_outgoing:
            fields = self.hil_state_quaternion_fields(state, time_us, frame)
            return self.write(_STATE_Q_MSG, fields, buf, view, offset)
        g = gathered or state.buf.tolist()
        n, e, d = g[L.V_POS : L.V_POS + 3]
        vn, ve, vd = g[L.V_VEL : L.V_VEL + 3]
        wn, we, wd = g[L.V_WIND_NED : L.V_WIND_NED + 3]
        qw, qx, qy, qz = g[L.V_QUAT : L.V_QUAT + 4]
        p, q, r = g[L.V_OMEGA : L.V_OMEGA + 3]
        sx, sy, sz = g[L.V_SPECIFIC_FORCE : L.V_SPECIFIC_FORCE + 3]
        geo = frame.ned_to_geodetic((n, e, d))
        airspeed_cm = _u16_cm(math.sqrt((vn - wn) ** 2 + (ve - we) ** 2 + (vd - wd) ** 2))
        k = 1000.0 / G0_M_S2  # m/s^2 -> milli-g
        seq = mav.seq
        mav.seq = (seq + 1) & 0xFF
        return write_frame(
            self._state_q_plan, buf, view, offset, seq, mav.srcSystem, mav.srcComponent,
            (time_us, qw, qx, qy, qz, p, q, r,
             _clip_int(geo.lat_deg * 1e7, -900_000_000, 900_000_000),
             _clip_int(geo.lon_deg * 1e7, -1_800_000_000, 1_800_000_000),
             _clip_int(geo.alt_amsl_m * 1000.0, -(2**31), 2**31 - 1),
             _clip_int(vn * 100.0, -32767, 32767), _clip_int(ve * 100.0, -32767, 32767),
             _clip_int(vd * 100.0, -32767, 32767), airspeed_cm, airspeed_cm,
             _clip_int(sx * k, -32767, 32767), _clip_int(sy * k, -32767, 32767),
             _clip_int(sz * k, -32767, 32767)),
        )  # fmt: skip

    def hil_state_quaternion(
        self, state: VehicleState, time_us: int, frame: LocalTangentFrame
    ) -> bytes:
        """HIL_STATE_QUATERNION: ground truth attitude, rates, position, velocity, accel."""
        return self._frame(
            mavlink2.MAVLink_hil_state_quaternion_message,
            self.hil_state_quaternion_fields(state, time_us, frame),
        )

    @staticmethod
    def truth_fields(state: VehicleState | VehicleView, time_us: int) -> tuple:
        """DEBUG_FLOAT_ARRAY "TRUTH" fields: `TRUTH_FIELDS` of `state`, stamped with sim time."""
        if type(state) is VehicleView:  # the lockstep fast path: one gather from its vector
            data = state.buf[_TRUTH_VIEW_INDEX].tolist()
            data.append(1.0 if state.on_ground else 0.0)
        else:
            data = []
            for name, size in TRUTH_GROUPS:
                value = getattr(state, name)
                if size == 1:
                    data.append(float(value))
                else:
                    data += value.tolist()
        data += _TRUTH_PAD
        return (time_us, _TRUTH_NAME_BYTES, TRUTH_ARRAY_ID, data)

    def truth_array(self, state: VehicleState, time_us: int) -> bytes:
        """DEBUG_FLOAT_ARRAY "TRUTH": the `TRUTH_FIELDS` of `state`, stamped with sim time."""
        return self._frame(
            mavlink2.MAVLink_debug_float_array_message, self.truth_fields(state, time_us)
        )

    @staticmethod
    def battery_status_fields(state: VehicleState, consumed_mah: float, consumed_j: float) -> tuple:
        """BATTERY_STATUS fields: voltage (split over cells above 65.534 V), current, %."""
        total_mv = max(0, round(state.battery_voltage_v * 1000.0))
        voltages = [UINT16_UNKNOWN] * 10
        i = 0
        while total_mv > 0 and i < 10:
            part = min(total_mv, UINT16_UNKNOWN - 1)
            voltages[i] = part
            total_mv -= part
            i += 1
        if i == 0:
            voltages[0] = 0
        return (
            0,  # id
            mavlink2.MAV_BATTERY_FUNCTION_ALL,
            mavlink2.MAV_BATTERY_TYPE_LIPO,
            32767,  # INT16_MAX: temperature unknown
            voltages,
            _clip_int(state.battery_current_a * 100.0, -1, 32767),
            _clip_int(consumed_mah, -1, 2**31 - 1),
            _clip_int(consumed_j / 100.0, -1, 2**31 - 1),  # hJ
            _clip_int(state.battery_soc * 100.0, 0, 100),
        )

    def battery_status(self, state: VehicleState, consumed_mah: float, consumed_j: float) -> bytes:
        """BATTERY_STATUS: pack voltage (split over cell entries above 65.534 V), current, %.

        Packed by pymavlink (10 Hz); `write` packs it lean inside a lockstep step.
        """
        fields = self.battery_status_fields(state, consumed_mah, consumed_j)
        return self.pack(mavlink2.MAVLink_battery_status_message(*fields))

    def write_esc_telemetry(
        self,
        state: VehicleState,
        buf: bytearray,
        view: memoryview,
        offset: int,
        gathered: list[float] | None = None,
    ) -> int:
        """`write` of ESC_TELEMETRY_1_TO_4 with its payload values laid out directly
        (`gathered`: this step's `gather(state)`, if made)."""
        mav = self._mav
        if not self.lean or mav.signing.sign_outgoing:
            return self.write(_ESC_MSG, self.esc_telemetry_fields(state), buf, view, offset)
        k = _RAD_S_TO_RPM
        if gathered is None:
            w0, w1, w2, w3 = state.motor_omega_rad_s.tolist()
            a0, a1, a2, a3 = state.motor_current_a.tolist()
            volts = state.battery_voltage_v
        else:
            g = gathered
            w0, w1, w2, w3 = g[L.V_MOTOR_W : L.V_MOTOR_W + 4]
            a0, a1, a2, a3 = g[L.V_MOTOR_I : L.V_MOTOR_I + 4]
            volts = g[L.V_BATT_V]
        cv = _clip_int(volts * 100.0, 0, 65535)
        seq = mav.seq
        mav.seq = (seq + 1) & 0xFF
        return write_frame(
            self._esc_plan, buf, view, offset, seq, mav.srcSystem, mav.srcComponent,
            (cv, cv, cv, cv,  # wire order: voltage, current, totalcurrent, rpm, count, temperature
             _clip_int(a0 * 100.0, 0, 65535), _clip_int(a1 * 100.0, 0, 65535),
             _clip_int(a2 * 100.0, 0, 65535), _clip_int(a3 * 100.0, 0, 65535),
             0, 0, 0, 0,
             _clip_int(w0 * k, 0, 65535), _clip_int(w1 * k, 0, 65535),
             _clip_int(w2 * k, 0, 65535), _clip_int(w3 * k, 0, 65535),
             0, 0, 0, 0, 0, 0, 0, 0),
        )  # fmt: skip

    @staticmethod
    def esc_telemetry_fields(state: VehicleState) -> tuple:
        """ESC_TELEMETRY_1_TO_4 fields: rpm, voltage (cV), current (cA) of the four motors."""
        rpm = [_clip_int(w * _RAD_S_TO_RPM, 0, 65535) for w in state.motor_omega_rad_s.tolist()]
        volts_cv = _clip_int(state.battery_voltage_v * 100.0, 0, 65535)
        current_ca = [_clip_int(a * 100.0, 0, 65535) for a in state.motor_current_a.tolist()]
        return (_ZEROS4, [volts_cv] * 4, current_ca, _ZEROS4, rpm, _ZEROS4)

    def esc_telemetry(self, state: VehicleState) -> bytes:
        """ESC_TELEMETRY_1_TO_4: rpm, voltage (cV), current (cA) of the four motors."""
        return self._frame(
            mavlink2.MAVLink_esc_telemetry_1_to_4_message, self.esc_telemetry_fields(state)
        )

    def param_value(self, name: str, value: float, count: int, index: int) -> bytes:
        """PARAM_VALUE (REAL32) for one SIM_* parameter."""
        msg = mavlink2.MAVLink_param_value_message(
            name.encode("ascii"), float(value), mavlink2.MAV_PARAM_TYPE_REAL32, count, index
        )
        return self.pack(msg)


# --- incoming -------------------------------------------------------------------------------
@dataclass(frozen=True, slots=True)
class ActuatorCommand:
    """HIL_ACTUATOR_CONTROLS decoded: four motor commands 0..1 (ArduCopter motor order)."""

    time_us: int
    motor_cmd_norm: tuple[float, float, float, float]
    lockstep: bool
    armed: bool


@dataclass(frozen=True, slots=True)
class ParamRequestList:
    """The autopilot asks for all SIM_* parameters."""


@dataclass(frozen=True, slots=True)
class ParamRequestRead:
    """The autopilot asks for one parameter by name (index < 0) or by index."""

    name: str
    index: int


@dataclass(frozen=True, slots=True)
class ParamSet:
    """The autopilot sets one parameter."""

    name: str
    value: float


HilEvent = ActuatorCommand | ParamRequestList | ParamRequestRead | ParamSet

# Drop reasons, counted and warned once each
BAD_CRC = "bad_crc"
GARBAGE = "garbage"
UNKNOWN_MESSAGE = "unknown_message"
UNEXPECTED_MESSAGE = "unexpected_message"
NONFINITE_ACTUATOR = "nonfinite_actuator"
OUT_OF_RANGE_ACTUATOR = "out_of_range_actuator"

#: Messages an autopilot legitimately sends on the HIL link that need no answer.
_IGNORED_TYPES = frozenset({"HEARTBEAT", "SYSTEM_TIME", "TIMESYNC", "HIL_CONTROLS"})


@dataclass(slots=True)
class InputCounters:
    """What the decoder received and what it dropped (by reason)."""

    frames: int = 0
    actuator: int = 0
    ignored: int = 0
    dropped: dict[str, int] = field(default_factory=dict)
    drops: int = 0  # every drop of every kind (the sum of `dropped`, kept for the hot path)

    def drop(self, reason: str) -> bool:
        """Count one drop; True the first time this reason is seen (warn once)."""
        n = self.dropped.get(reason, 0)
        self.dropped[reason] = n + 1
        self.drops += 1
        return n == 0

    def total_dropped(self) -> int:
        """Every drop of every kind."""
        return self.drops


def _name(raw: str | bytes) -> str:
    if isinstance(raw, bytes):
        raw = raw.decode("ascii", errors="replace")
    return raw.split("\x00", 1)[0].strip()


class HilDecoder:
    """Parses the autopilot's byte stream into `HilEvent`s; never raises on bad input.

    `warn(reason, detail)` is called the first time each drop reason occurs.
    """

    def __init__(self, warn=None) -> None:
        self._mav = mavlink2.MAVLink(None)
        self._mav.robust_parsing = True
        self.counters = InputCounters()
        self._warn = warn

    def reset_stream(self) -> None:
        """Forget partial frames (new connection); counters persist."""
        self._mav = mavlink2.MAVLink(None)
        self._mav.robust_parsing = True

    @property
    def pending_bytes(self) -> int:
        """Bytes held by the parser that do not yet make a whole frame (0 between frames).

        A corrupt frame start with a large length byte holds the frames after it here, as its
        payload, until that many bytes arrived; no drop is counted until then.
        """
        return self._mav.buf_len()

    def _drop(self, reason: str, detail: str) -> None:
        if self.counters.drop(reason) and self._warn is not None:
            self._warn(reason, detail)

    def clean_actuator(self, data: bytes | bytearray | memoryview) -> tuple | None:
        """The lockstep answer's fast path: `data` decoded if it is exactly one clean frame.

        Returns (time_us, motor_cmd_norm, flags, mode) and counts the frame, when `data` is one
        whole unsigned HIL_ACTUATOR_CONTROLS with a good CRC (`sim.hil_codec.
        clean_actuator_frame`), its four motor commands are in 0..1 and the parser holds no
        partial frame; None otherwise, with nothing consumed or counted: give `data` to `feed`,
        which decides (and counts drops and warns) the general way. Same values as `feed`.
        """
        frame = clean_actuator_frame(data)
        if frame is None or self._mav.buf_len() > 0:
            return None
        time_us, flags, c0, c1, c2, c3, mode = frame
        if not (0.0 <= c0 <= 1.0 and 0.0 <= c1 <= 1.0 and 0.0 <= c2 <= 1.0 and 0.0 <= c3 <= 1.0):
            return None  # NaN or out of range: `feed` zeroes or clamps it and counts the drop
        counters = self.counters
        counters.frames += 1
        counters.actuator += 1
        return time_us, (c0, c1, c2, c3), flags, mode

    def feed(self, data: bytes) -> list[HilEvent]:
        """Parse `data` (any chunking); return the events it completes.

        Clean HIL_ACTUATOR_CONTROLS frames are decoded by `sim.hil_codec` (the per-step hot
        path); every other frame, and everything from the first byte that is not a clean
        frame on (partial, garbage, bad CRC, MAVLink 1, signed), goes to pymavlink as before.
        """
        events: list[HilEvent] = []
        if self._mav.buf_len() > 0:
            self._feed_pymavlink(data, events)  # pymavlink holds a partial frame: it goes on
            return events
        frames, rest = split_frames(data)
        for msg_id, start, end in frames:
            if msg_id == HIL_ACTUATOR_CONTROLS_ID:
                self.counters.frames += 1
                time_us, controls, mode, flags = decode_actuator_payload(data[start + 10 : end - 2])
                events.append(self._command(time_us, controls, mode, flags))
            else:
                self._feed_pymavlink(data[start:end], events)
        if rest < len(data):
            self._feed_pymavlink(data[rest:], events)
        return events

    def _feed_pymavlink(self, data: bytes, events: list[HilEvent]) -> None:
        try:
            msgs = self._mav.parse_buffer(data) or []
        except Exception as exc:  # pymavlink raises on some malformed input even when robust
            self._drop(GARBAGE, f"parser error {exc!r}")
            self.reset_stream()
            return
        for msg in msgs:
            event = self._decode(msg)
            if event is not None:
                events.append(event)

    def _decode(self, msg: mavlink2.MAVLink_message) -> HilEvent | None:
        kind = msg.get_type()
        if kind == "BAD_DATA":
            reason = str(getattr(msg, "reason", ""))
            self._drop(BAD_CRC if "CRC" in reason else GARBAGE, reason)
            return None
        if kind.startswith("UNKNOWN_"):
            self._drop(UNKNOWN_MESSAGE, kind)
            return None
        self.counters.frames += 1
        if kind == "HIL_ACTUATOR_CONTROLS":
            return self._actuator(msg)
        if kind == "PARAM_REQUEST_LIST":
            return ParamRequestList()
        if kind == "PARAM_REQUEST_READ":
            return ParamRequestRead(_name(msg.param_id), int(msg.param_index))
        if kind == "PARAM_SET":
            return ParamSet(_name(msg.param_id), float(msg.param_value))
        if kind in _IGNORED_TYPES:
            self.counters.ignored += 1
            return None
        self._drop(UNEXPECTED_MESSAGE, kind)
        return None

    def _actuator(self, msg: mavlink2.MAVLink_hil_actuator_controls_message) -> ActuatorCommand:
        return self._command(int(msg.time_usec), msg.controls, int(msg.mode), int(msg.flags))

    def _command(self, time_us: int, controls, mode: int, flags: int) -> ActuatorCommand:
        self.counters.actuator += 1
        motors = []
        for raw in controls[:MOTOR_COUNT]:
            value = float(raw)
            if not math.isfinite(value):
                self._drop(NONFINITE_ACTUATOR, f"controls value {value!r} treated as 0")
                value = 0.0
            elif value < 0.0 or value > 1.0:
                self._drop(OUT_OF_RANGE_ACTUATOR, f"controls value {value!r} clamped to 0..1")
                value = min(1.0, max(0.0, value))
            motors.append(value)
        return ActuatorCommand(
            time_us=time_us,
            motor_cmd_norm=(motors[0], motors[1], motors[2], motors[3]),
            lockstep=bool(flags & LOCKSTEP_FLAG),
            armed=bool(mode & mavlink2.MAV_MODE_FLAG_SAFETY_ARMED),
        )
