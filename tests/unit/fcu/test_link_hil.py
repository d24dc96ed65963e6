"""The fcu's HIL decoder: wire units converted once, the sim's truth array layout agreed."""

from __future__ import annotations

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from fcu.link.hil import TRUTH_GROUPS, HilDecoder, decode_truth_array
from fcu.link.transports import Received
from sim import hil_messages


def _rx(msg) -> Received:
    mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=51)
    raw = msg.pack(mav)
    parsed = mavlink2.MAVLink(None).parse_buffer(raw)[0]
    return Received(parsed, raw, ("127.0.0.1", 4560))


def test_truth_layout_is_the_one_the_sim_sends():
    assert TRUTH_GROUPS == hil_messages.TRUTH_GROUPS


def test_truth_array_decodes_to_named_fields():
    data = [float(i) for i in range(58)]
    values = decode_truth_array(data)
    assert values["pos_ned_m"] == (0.0, 1.0, 2.0)
    assert values["q_wxyz"] == (6.0, 7.0, 8.0, 9.0)
    assert values["moment_frd_nm"] == (31.0, 32.0, 33.0)
    assert values["battery_soc"] == 36.0
    assert values["on_ground"] is True


def test_hil_sensor_converts_wire_units_and_bundles_the_gps_that_came_before_it():
    dec = HilDecoder()
    gps = mavlink2.MAVLink_hil_gps_message(
        5000, 3, -353632610, 1491652300, 584000, 120, 200, 0, 150, -50, 10, 0, 12, 0, 0
    )
    assert dec.feed(_rx(gps)) is None
    sensor = mavlink2.MAVLink_hil_sensor_message(
        5000, 0.1, 0.2, -9.8, 0.01, 0.02, 0.03, 0.2, 0.0, 0.5, 1013.25, 0.0, 10.0, 25.0,
        0b111 | 0b111 << 3 | 0b111 << 6 | 1 << 9, 0,
    )  # fmt: skip
    frame = dec.feed(_rx(sensor))
    assert frame is not None and frame.time_us == 5000
    assert abs(frame.baro.pressure_pa - 101325.0) < 0.01
    assert frame.gps is not None
    assert abs(frame.gps.lat_deg + 35.363261) < 1e-7
    assert frame.gps.vel_ned_m_s == (1.5, -0.5, 0.1)
    assert abs(frame.gps.eph_m - 1.2) < 1e-9
    assert dec.feed(_rx(sensor)).gps is None  # consumed by the frame it arrived before


def test_non_finite_imu_is_rejected_not_passed_to_the_core():
    dec = HilDecoder()
    bad = mavlink2.MAVLink_hil_sensor_message(
        1, float("nan"), 0, 0, 0, 0, 0, 0, 0, 0, 1000, 0, 0, 20, 0b111111, 0
    )
    assert dec.feed(_rx(bad)) is None
    assert dec.counters.rejected == 1


def test_has_truth_array_tells_a_truth_array_came_without_unpacking_it_and_clears_with_it():
    dec = HilDecoder()
    assert dec.has_truth_array is False
    msg = mavlink2.MAVLink_debug_float_array_message(
        123_456, b"TRUTH", 0, [float(i) for i in range(58)]
    )
    raw = msg.pack(mavlink2.MAVLink(None, srcSystem=1, srcComponent=51))
    assert dec.feed_payload(msg.id, raw[10:-2]) is None
    assert dec.has_truth_array is True
    assert dec._truth_raw is not None  # not unpacked by the question
    t, data = dec.truth_array
    assert (t, data[:3], data[57]) == (123_456, [0.0, 1.0, 2.0], 57.0)
    dec.truth_array = None
    assert dec.has_truth_array is False
    other = mavlink2.MAVLink_debug_float_array_message(1, b"OTHER", 0, [1.0] * 58)
    raw = other.pack(mavlink2.MAVLink(None, srcSystem=1, srcComponent=51))
    dec.feed_payload(other.id, raw[10:-2])
    assert dec.has_truth_array is False and dec.counters.other == 1
    dec.feed(_rx(msg))  # the pymavlink path sets it as well
    assert dec.has_truth_array is True
