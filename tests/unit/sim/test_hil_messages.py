"""HIL wire format: what the sim packs parses back through pymavlink; bad input is counted."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from sim.geo import DEFAULT_HOME, LocalTangentFrame
from sim.hil_messages import (
    BAD_CRC,
    GARBAGE,
    NONFINITE_ACTUATOR,
    OUT_OF_RANGE_ACTUATOR,
    UNEXPECTED_MESSAGE,
    UNKNOWN_MESSAGE,
    ActuatorCommand,
    HilDecoder,
    HilEncoder,
    ParamRequestList,
    ParamRequestRead,
    ParamSet,
)
from sim.sensors import GPS_FIX_TYPE_NO_FIX, GpsReading, SensorConfig, SensorSuite
from tests.unit.sim.test_sensors import make_state


def parse(data: bytes) -> list:
    rx = mavlink2.MAVLink(None)
    return rx.parse_buffer(data) or []


AUTOPILOT = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)


def actuator(time_us: int, controls, flags: int = 1, mode: int = 0) -> bytes:
    padded = list(controls) + [0.0] * (16 - len(controls))
    return mavlink2.MAVLink_hil_actuator_controls_message(time_us, padded, mode, flags).pack(
        AUTOPILOT
    )


def test_hil_sensor_carries_readings_and_updated_bits():
    s = SensorSuite(SensorConfig(), np.random.default_rng(0), DEFAULT_HOME)
    state = make_state(pos=(0.0, 0.0, -10.0), omega=(0.1, 0.2, 0.3))
    enc = HilEncoder()
    first = s.sample(state, 2500)
    (msg,) = parse(enc.hil_sensor(first))
    assert msg.get_type() == "HIL_SENSOR"
    assert (msg.get_srcSystem(), msg.get_srcComponent()) == (1, 51)
    assert msg.time_usec == 2500 and msg.id == 0
    assert msg.fields_updated == 0b1_1011_1111_1111  # accel, gyro, mag, abs p, p alt, temp
    assert (msg.xacc, msg.yacc, msg.zacc) == pytest.approx(first.imu.accel_frd_m_s2, abs=1e-5)
    assert (msg.xgyro, msg.ygyro, msg.zgyro) == pytest.approx(first.imu.gyro_frd_rad_s, abs=1e-6)
    assert (msg.xmag, msg.ymag, msg.zmag) == pytest.approx(first.mag.field_frd_gauss, abs=1e-6)
    assert msg.abs_pressure == pytest.approx(first.baro.pressure_pa / 100.0, rel=1e-6)  # hPa
    assert msg.pressure_alt == pytest.approx(first.baro.pressure_alt_m, abs=1e-3)
    (second,) = parse(enc.hil_sensor(s.sample(state, 5000)))
    assert second.fields_updated == 0b11_1111  # IMU only: mag 100 Hz, baro 50 Hz not due


def test_hil_gps_units_and_fix_loss():
    enc = HilEncoder()
    gps = GpsReading(3, -35.5, 149.25, 600.125, (1.0, -2.0, 0.5), 0.9, 1.4, 14, 0)
    (msg,) = parse(enc.hil_gps(gps, 123_000))
    assert (msg.lat, msg.lon, msg.alt) == (-355_000_000, 1_492_500_000, 600_125)
    assert (msg.vn, msg.ve, msg.vd, msg.vel) == (100, -200, 50, 224)
    assert (msg.eph, msg.epv, msg.satellites_visible, msg.fix_type) == (90, 140, 14, 3)
    assert msg.cog == round((math.degrees(math.atan2(-2.0, 1.0)) % 360) * 100)
    lost = GpsReading(GPS_FIX_TYPE_NO_FIX, 0.0, 0.0, 0.0, (0.0,) * 3, math.inf, math.inf, 0, 0)
    (msg,) = parse(enc.hil_gps(lost, 0))
    assert (msg.fix_type, msg.eph, msg.epv, msg.satellites_visible) == (1, 65535, 65535, 0)


def test_hil_state_quaternion_is_ground_truth_in_wire_units():
    enc = HilEncoder()
    q = (math.cos(0.3), 0.0, 0.0, math.sin(0.3))
    state = make_state(pos=(10.0, 0.0, -50.0), vel=(3.0, -4.0, 1.5), q=q, omega=(0.1, -0.2, 0.3))
    (msg,) = parse(enc.hil_state_quaternion(state, 10_000, LocalTangentFrame(DEFAULT_HOME)))
    assert list(msg.attitude_quaternion) == pytest.approx(q, abs=1e-7)
    assert (msg.rollspeed, msg.pitchspeed, msg.yawspeed) == pytest.approx((0.1, -0.2, 0.3))
    assert msg.alt == round((DEFAULT_HOME.alt_amsl_m + 50.0) * 1000)
    assert msg.lat > round(DEFAULT_HOME.lat_deg * 1e7)  # 10 m north
    assert (msg.vx, msg.vy, msg.vz) == (300, -400, 150)
    assert msg.true_airspeed == round(math.sqrt(9 + 16 + 2.25) * 100)
    assert (msg.xacc, msg.yacc, msg.zacc) == (0, 0, -1000)  # milli-g specific force at rest


def test_battery_and_esc_telemetry():
    enc = HilEncoder()
    state = make_state(motor_omega=(100.0, 200.0, 300.0, 400.0))
    (bat,) = parse(enc.battery_status(state, consumed_mah=250.4, consumed_j=5000.0))
    assert bat.voltages[0] == 16800 and all(v == 65535 for v in bat.voltages[1:])
    assert (bat.current_consumed, bat.energy_consumed, bat.battery_remaining) == (250, 50, 100)
    (esc,) = parse(enc.esc_telemetry(state))
    assert list(esc.rpm) == [round(w * 60 / (2 * math.pi)) for w in (100, 200, 300, 400)]
    assert list(esc.voltage) == [1680] * 4


def test_battery_voltage_above_one_uint16_is_split_over_cells():
    state = make_state()
    object.__setattr__(state, "battery_voltage_v", 70.0)
    (bat,) = parse(HilEncoder().battery_status(state, 0.0, 0.0))
    assert bat.voltages[0] == 65534 and bat.voltages[1] == 70000 - 65534


def test_decoder_turns_actuator_controls_into_commands():
    dec = HilDecoder()
    mode = mavlink2.MAV_MODE_FLAG_SAFETY_ARMED
    (cmd,) = dec.feed(actuator(7500, [0.1, 0.2, 0.3, 0.4], flags=1, mode=mode))
    assert cmd == ActuatorCommand(7500, pytest.approx((0.1, 0.2, 0.3, 0.4)), True, True)
    (cmd,) = dec.feed(actuator(0, [0.5] * 4, flags=0))
    assert not cmd.lockstep and not cmd.armed
    assert dec.counters.actuator == 2 and dec.counters.total_dropped() == 0


def test_decoder_parses_byte_by_byte_like_in_one_chunk():
    stream = actuator(1, [0.1] * 4) + actuator(2, [0.2] * 4)
    dec = HilDecoder()
    events = [e for b in stream for e in dec.feed(bytes([b]))]
    assert [e.time_us for e in events] == [1, 2]


def test_nonfinite_and_out_of_range_motor_commands_are_zeroed_clamped_and_counted():
    warned = []
    dec = HilDecoder(warn=lambda reason, detail: warned.append(reason))
    (cmd,) = dec.feed(actuator(1, [math.nan, math.inf, -0.5, 1.5]))
    assert cmd.motor_cmd_norm == (0.0, 0.0, 0.0, 1.0)
    dec.feed(actuator(2, [math.nan, 0.5, 0.5, 0.5]))
    assert dec.counters.dropped == {NONFINITE_ACTUATOR: 3, OUT_OF_RANGE_ACTUATOR: 2}
    assert warned == [NONFINITE_ACTUATOR, OUT_OF_RANGE_ACTUATOR]  # once per kind


def test_garbage_bad_crc_unknown_and_unexpected_messages_are_counted_not_raised():
    dec = HilDecoder()
    good = actuator(5, [0.3] * 4)
    bad_crc = bytearray(good)
    bad_crc[-1] ^= 0xFF
    unknown = bytearray(good)
    unknown[7:10] = b"\x99\x99\x00"  # msgid 39321: not in the dialect (CRC unknowable)
    unexpected = mavlink2.MAVLink_command_long_message(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0).pack(
        AUTOPILOT
    )
    heartbeat = mavlink2.MAVLink_heartbeat_message(2, 12, 0, 0, 0, 3).pack(AUTOPILOT)
    events = dec.feed(b"\x00garbage!" + bytes(bad_crc) + unexpected + heartbeat + good)
    assert [type(e) for e in events] == [ActuatorCommand]
    assert dec.counters.dropped[GARBAGE] >= 1
    assert dec.counters.dropped[BAD_CRC] == 1
    assert dec.counters.dropped[UNEXPECTED_MESSAGE] == 1
    assert dec.counters.ignored == 1  # the heartbeat
    dec.feed(bytes(unknown) + good)
    assert dec.counters.dropped[UNKNOWN_MESSAGE] == 1


def test_decoder_survives_random_bytes():
    rng = np.random.default_rng(5)
    dec = HilDecoder()
    for _ in range(200):
        dec.feed(rng.integers(0, 256, rng.integers(1, 300)).astype(np.uint8).tobytes())
    (cmd,) = [e for e in dec.feed(b"\x00" * 300 + actuator(9, [0.2] * 4)) if e.time_us == 9]
    assert cmd.motor_cmd_norm == pytest.approx((0.2,) * 4)
    assert dec.counters.total_dropped() > 0


def test_param_messages_decode():
    dec = HilDecoder()
    data = (
        mavlink2.MAVLink_param_request_list_message(1, 51).pack(AUTOPILOT)
        + mavlink2.MAVLink_param_request_read_message(1, 51, b"SIM_WIND_SPD", -1).pack(AUTOPILOT)
        + mavlink2.MAVLink_param_set_message(1, 51, b"SIM_DIST_FZ", -2.5, 9).pack(AUTOPILOT)
    )
    assert dec.feed(data) == [
        ParamRequestList(),
        ParamRequestRead("SIM_WIND_SPD", -1),
        ParamSet("SIM_DIST_FZ", -2.5),
    ]


def test_encoder_refuses_bad_ids():
    with pytest.raises(ValueError, match="sysid"):
        HilEncoder(0, 51)


def test_truth_array_carries_every_truth_field_in_the_documented_order():
    from sim.hil_messages import TRUTH_FIELDS
    from sim.physics.state import VehicleState

    state = VehicleState(
        time_s=1.25,
        pos_ned_m=np.array([1.0, 2.0, -3.0]),
        vel_ned_m_s=np.array([4.0, 5.0, 6.0]),
        q_wxyz=np.array([0.5, 0.5, -0.5, 0.5]),
        omega_frd_rad_s=np.array([0.7, 0.8, 0.9]),
        accel_ned_m_s2=np.array([1.1, 1.2, 1.3]),
        specific_force_frd_m_s2=np.array([99.0, 99.0, 99.0]),  # not in the array (IMU's job)
        motor_omega_rad_s=np.array([801.0, 802.0, 803.0, 804.0]),
        motor_current_a=np.array([2.1, 2.2, 2.3, 2.4]),
        rotor_thrust_n=np.array([3.1, 3.2, 3.3, 3.4]),
        force_frd_n=np.array([0.01, -0.02, -12.6]),
        moment_frd_nm=np.array([0.001, -0.002, 0.003]),
        battery_voltage_v=15.9,
        battery_current_a=9.5,
        battery_soc=0.875,
        wind_ned_m_s=np.array([-3.0, 0.5, 0.25]),
        on_ground=True,
    )
    (msg,) = parse(HilEncoder().truth_array(state, 1_250_000))
    assert msg.get_type() == "DEBUG_FLOAT_ARRAY" and msg.get_msgId() == 350
    assert msg.name == "TRUTH" and msg.array_id == 1 and msg.time_usec == 1_250_000
    expected = [
        1.0, 2.0, -3.0, 4.0, 5.0, 6.0, 0.5, 0.5, -0.5, 0.5, 0.7, 0.8, 0.9, 1.1, 1.2, 1.3,
        801.0, 802.0, 803.0, 804.0, 2.1, 2.2, 2.3, 2.4, 3.1, 3.2, 3.3, 3.4,
        0.01, -0.02, -12.6, 0.001, -0.002, 0.003, 15.9, 9.5, 0.875, -3.0, 0.5, 0.25, 1.0,
    ]  # fmt: skip
    assert len(msg.data) == 58 and len(TRUTH_FIELDS) == len(expected) == 41
    assert list(msg.data[:41]) == pytest.approx(np.float32(expected).tolist(), rel=0, abs=0)
    assert list(msg.data[41:]) == [0.0] * 17
    assert TRUTH_FIELDS[:4] == ("pos_ned_m[0]", "pos_ned_m[1]", "pos_ned_m[2]", "vel_ned_m_s[0]")
    assert TRUTH_FIELDS[28:34] == tuple(
        [f"force_frd_n[{i}]" for i in range(3)] + [f"moment_frd_nm[{i}]" for i in range(3)]
    )
    assert TRUTH_FIELDS[-5:] == (
        "battery_soc", "wind_ned_m_s[0]", "wind_ned_m_s[1]", "wind_ned_m_s[2]", "on_ground"
    )  # fmt: skip
    assert dict(zip(TRUTH_FIELDS, msg.data, strict=False))["battery_voltage_v"] == pytest.approx(
        15.9, rel=1e-6
    )
