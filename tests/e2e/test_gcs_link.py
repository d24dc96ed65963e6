"""The GCS link of the real stack, driven by pymavlink: links, identity, streams, commands.

One stack for the module (tests run in file order; each leaves the vehicle disarmed on the
ground except the last, which terminates a flight). Rates are measured in sim time.
"""

from __future__ import annotations

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from tests.e2e.stack import Stack, Vehicle

_M = mavutil.mavlink
ACCEPTED = _M.MAV_RESULT_ACCEPTED
pytestmark = pytest.mark.e2e


@pytest.fixture(scope="module")
def stack(tmp_path_factory):
    s = Stack(tmp_path_factory.mktemp("gcslink")).start()
    yield s
    s.stop()


@pytest.fixture
def v(stack):
    vehicle = stack.connect()
    yield vehicle
    vehicle.close()


def udp_client(port: int, source_system: int) -> Vehicle:
    conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=source_system)
    vehicle = Vehicle(conn)
    vehicle.wait_heartbeat()
    return vehicle


def rate_hz(v: Vehicle, kind: str, sim_s: float) -> float:
    """Messages of `kind` per second of sim time (their own time_boot_ms stamps)."""
    stamps = []
    start = v.sim_time_s
    while v.sim_time_s - start < sim_s:
        msg = v.recv(2.0)
        if msg is not None and msg.get_type() == kind:
            stamps.append(v.sim_time_s)
    return (len(stamps) - 1) / (stamps[-1] - stamps[0])


def test_three_gcs_at_once_each_gets_its_own_answers(stack, v):
    gcs = udp_client(stack.gcs_udp_port, 250)
    api = udp_client(stack.api_udp_port, 251)
    try:
        v.wait_armable()
        api.conn.mav.command_long_send(1, 1, _M.MAV_CMD_REQUEST_MESSAGE, 0, 148, 0, 0, 0, 0, 0, 0)
        ver = api.wait_message("AUTOPILOT_VERSION", 5.0)
        caps = ver.capabilities
        for bit in ("MAVLINK2", "MISSION_INT", "COMMAND_INT", "PARAM_ENCODE_C_CAST",
                    "SET_ATTITUDE_TARGET", "MISSION_FENCE", "FLIGHT_TERMINATION"):  # fmt: skip
            assert caps & getattr(_M, f"MAV_PROTOCOL_CAPABILITY_{bit}"), bit
        assert ver.flight_sw_version >> 16 == 0x0405 and ver.uid != 0
        ack = api.wait_message("COMMAND_ACK", 5.0, condition=lambda m: m.command == 512)
        assert ack.result == ACCEPTED and ack.target_system == 251
        # the banner is re-sent for the asking GCS (just before the ACK)
        assert any(t.startswith("ArduCopter V4.5.") for t in api.texts), api.texts
        # The same request from the GCS port: answered there, and neither other link sees ACKs
        pv = _M.MAV_CMD_REQUEST_PROTOCOL_VERSION
        gcs.conn.mav.command_long_send(1, 1, pv, 0, 1, 0, 0, 0, 0, 0, 0)
        ack = gcs.wait_message("COMMAND_ACK", 5.0, condition=lambda m: m.command == 519)
        assert ack.result == ACCEPTED and ack.target_system == 250
        v.run_for(1.0)
        assert not [k for k in v.last if k == "COMMAND_ACK"], "TCP client saw another's ACK"
        assert gcs.last["HEARTBEAT"] and api.last["HEARTBEAT"]
    finally:
        gcs.close()
        api.close()


def test_param_list_is_complete_and_a_set_is_echoed_to_every_link(stack, v):
    other = udp_client(stack.gcs_udp_port, 250)
    try:
        v.conn.mav.param_request_list_send(1, 1)
        seen: dict[int, object] = {}
        count = None
        while count is None or len(seen) < count:
            m = v.wait_message("PARAM_VALUE", 10.0)
            count = m.param_count if count is None else count
            assert m.param_count == count, "param_count changed during the download"
            seen[m.param_index] = m
        assert sorted(seen) == list(range(count)) and count > 100
        names = {m.param_id: m for m in seen.values()}
        assert names["FS_GCS_ENABLE"].param_type == _M.MAV_PARAM_TYPE_INT8
        assert names["ATC_RAT_RLL_P"].param_type == _M.MAV_PARAM_TYPE_REAL32
        assert "SIM_WIND_SPD" in names
        v.conn.mav.param_set_send(1, 1, b"FS_GCS_TIMEOUT", 6.5, _M.MAV_PARAM_TYPE_REAL32)
        mine = v.wait_message("PARAM_VALUE", 5.0, lambda m: m.param_id == "FS_GCS_TIMEOUT")
        theirs = other.wait_message("PARAM_VALUE", 5.0, lambda m: m.param_id == "FS_GCS_TIMEOUT")
        assert mine.param_value == theirs.param_value == pytest.approx(6.5)
        v.conn.mav.param_request_read_send(1, 1, b"", names["BATT_CAPACITY"].param_index)
        by_index = v.wait_message("PARAM_VALUE", 5.0, lambda m: m.param_id == "BATT_CAPACITY")
        assert by_index.param_index == names["BATT_CAPACITY"].param_index
    finally:
        other.close()


def test_stream_rates_follow_set_message_interval_and_request_data_stream(v):
    att = mavlink2.MAVLINK_MSG_ID_ATTITUDE
    assert v.command(_M.MAV_CMD_SET_MESSAGE_INTERVAL, att, 50_000) == ACCEPTED  # 20 Hz
    assert v.command(_M.MAV_CMD_GET_MESSAGE_INTERVAL, att) == ACCEPTED
    assert v.last["MESSAGE_INTERVAL"].interval_us == 50_000
    assert rate_hz(v, "ATTITUDE", 3.0) == pytest.approx(20.0, rel=0.05)
    v.conn.mav.request_data_stream_send(1, 1, _M.MAV_DATA_STREAM_EXTRA2, 8, 1)  # VFR_HUD
    v.run_for(0.5)
    assert rate_hz(v, "VFR_HUD", 3.0) == pytest.approx(8.0, rel=0.05)
    assert v.command(_M.MAV_CMD_SET_MESSAGE_INTERVAL, att, -1) == ACCEPTED  # off
    v.run_for(0.5)
    v.last.pop("ATTITUDE", None)
    v.run_for(1.0)
    assert "ATTITUDE" not in v.last
    assert v.command(_M.MAV_CMD_REQUEST_MESSAGE, att) == ACCEPTED  # one on request
    assert v.command(_M.MAV_CMD_REQUEST_MESSAGE, 424242) == _M.MAV_RESULT_DENIED
    assert v.command(_M.MAV_CMD_SET_MESSAGE_INTERVAL, att, 0) == ACCEPTED  # back to default
    v.conn.mav.timesync_send(0, 777)
    ts = v.wait_message("TIMESYNC", 2.0, lambda m: m.ts1 == 777)
    assert abs(ts.tc1 / 1e9 - v.sim_time_s) < 0.5


def test_duplicates_bad_frames_and_infinities_are_answered_without_acting(stack, v):
    v.wait_armable()
    assert v.set_mode("GUIDED") == ACCEPTED
    v.texts.clear()
    arm = mavlink2.MAVLink_command_long_message(1, 1, _M.MAV_CMD_COMPONENT_ARM_DISARM, 0,
                                                1, 0, 0, 0, 0, 0, 0)  # fmt: skip
    raw = arm.pack(v.conn.mav)
    v.conn.write(raw)
    v.conn.write(raw)  # the link duplicated the packet
    acks = [v.wait_message("COMMAND_ACK", 5.0, lambda m: m.command == 400) for _ in range(2)]
    assert [a.result for a in acks] == [ACCEPTED, ACCEPTED]
    v.run_for(0.5)
    assert "Arm: Already armed" not in v.texts, "the duplicate was acted on"
    assert v.armed()
    assert v.disarm() == ACCEPTED
    good = mavlink2.MAVLink_command_long_message(1, 1, _M.MAV_CMD_DO_SET_MODE, 0, 1, 9,
                                                 0, 0, 0, 0, 0).pack(v.conn.mav)  # fmt: skip
    v.conn.write(good[:-2] + bytes([good[-2] ^ 0x55, good[-1]]))  # bad CRC: LAND never set
    v.conn.write(b"\xfd\x09garbage-not-mavlink" * 4)
    inf = float("inf")
    assert v.command(_M.MAV_CMD_DO_SET_MODE, 1, 9, inf) == _M.MAV_RESULT_DENIED
    assert v.command(_M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, -inf) == _M.MAV_RESULT_DENIED
    bad = v.wait_message("NAMED_VALUE_INT", 3.0, lambda m: m.name == "rx_bad")
    assert bad.value >= 2
    cmd_bad = v.wait_message("NAMED_VALUE_INT", 3.0, lambda m: m.name == "cmd_bad")
    assert cmd_bad.value >= 2
    hb = v.wait_message("HEARTBEAT", 2.0, lambda m: m.get_srcComponent() == 1)
    assert hb.custom_mode == 4 and not v.armed()


def test_ground_commands_motor_test_calibration_identity_and_reboot(stack, v):
    esc = mavlink2.MAVLINK_MSG_ID_ESC_TELEMETRY_1_TO_4
    assert v.command(_M.MAV_CMD_SET_MESSAGE_INTERVAL, esc, 100_000) == ACCEPTED
    assert v.command(_M.MAV_CMD_DO_MOTOR_TEST, 3, 0, 20, 2.0, 0, 2) == ACCEPTED
    v.run_for(1.0)
    rpm = v.wait_message("ESC_TELEMETRY_1_TO_4", 2.0).rpm
    assert rpm[2] > 1000 and max(rpm[0], rpm[1], rpm[3]) < 50, rpm
    spinning = rpm[2]
    v.run_for(2.0)
    rpm = v.wait_message("ESC_TELEMETRY_1_TO_4", 2.0).rpm
    assert rpm[2] < 0.1 * spinning, "the motor test did not end"  # (coasting down)
    assert v.command(_M.MAV_CMD_PREFLIGHT_CALIBRATION, 1, 0, 1) == ACCEPTED
    assert v.command(_M.MAV_CMD_PREFLIGHT_CALIBRATION, 0, 1) == _M.MAV_RESULT_UNSUPPORTED
    assert v.command(_M.MAV_CMD_REQUEST_MESSAGE, 435, 0) == ACCEPTED
    v.conn.mav.param_set_send(1, 1, b"BATT_CAPACITY", 4200.0, _M.MAV_PARAM_TYPE_INT32)
    v.wait_message("PARAM_VALUE", 5.0, lambda m: m.param_id == "BATT_CAPACITY")
    v.texts.clear()
    assert v.command(_M.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, 1) == ACCEPTED
    v.wait_message("STATUSTEXT", 5.0, lambda m: m.text.startswith("ArduCopter V4.5"))
    v.conn.mav.param_request_read_send(1, 1, b"BATT_CAPACITY", -1)
    m = v.wait_message("PARAM_VALUE", 5.0, lambda m: m.param_id == "BATT_CAPACITY")
    assert m.param_value == 4200.0, "saved parameter lost over the reboot"
    v.wait_armable()


def test_flight_termination_stops_the_motors_in_the_air(v):
    v.wait_armable()
    assert v.set_mode("GUIDED") == ACCEPTED
    assert v.arm() == ACCEPTED
    assert v.takeoff(4.0) == ACCEPTED
    v.wait_rel_alt_m(3.6, 4.4, timeout_sim_s=20.0)
    assert v.command(_M.MAV_CMD_DO_FLIGHTTERMINATION, 1) == ACCEPTED
    hb = v.wait_message("HEARTBEAT", 1.5, lambda m: m.get_srcComponent() == 1)
    assert not hb.base_mode & _M.MAV_MODE_FLAG_SAFETY_ARMED
    servo = v.wait_message("SERVO_OUTPUT_RAW", 1.0)
    assert max(servo.servo1_raw, servo.servo2_raw, servo.servo3_raw, servo.servo4_raw) <= 1000
    v.wait_rel_alt_m(-0.5, 0.5, timeout_sim_s=10.0)  # it fell
