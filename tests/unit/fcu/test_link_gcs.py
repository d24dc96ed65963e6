"""The assembled fcu's GCS side over a real loopback UDP link: identity, streams, commands.

`build_fcu` wires the real core and every protocol; the test plays the sim (standing-still
sensor frames fed to `FcuRuntime.run_cycle`) and a ground station (a UDP socket speaking
pymavlink, MAVLink 1 or 2). No sim process, no wall-clock assertions.
"""

from __future__ import annotations

import itertools
import math
import socket
import time

import pytest
from pymavlink.dialects.v10 import ardupilotmega as mavlink1
from pymavlink.dialects.v20 import all as mavlink_all
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from fcu.app import FcuConfig, build_fcu
from fcu.core.sensors import (
    BaroSample,
    BatterySample,
    GpsSample,
    ImuSample,
    MagSample,
    SensorFrame,
)
from fcu.core.status import MotorOutputs
from fcu.link.modes_protocol import available_modes
from fcu.link.motor_test import MotorTest
from fcu.link.protocol_version import MAVLink_protocol_version_message
from fcu.link.streams import default_interval_us
from fcu.link.telemetry import TelemetrySource

_M = mavlink2
G = 9.80665
LAT0, LON0, ALT0 = -35.363261, 149.165230, 584.0
FRAME_US = 2_500
SLOW_US = 20_000  # 50 Hz frames for the long waits (the core's largest step)


def frame_at(t_us: int, *, gps: bool = True, voltage_v: float = 16.0) -> SensorFrame:
    """A vehicle standing still: every sensor every frame (GPS optional)."""
    pressure = 101_325.0 * (1.0 - ALT0 / 44_330.77) ** (1.0 / 0.190263)
    return SensorFrame(
        t_us,
        ImuSample(t_us, (0.0, 0.0, -G), (0.0, 0.0, 0.0)),
        BaroSample(t_us, pressure, 15.0),
        MagSample(t_us, (0.25, 0.0, 0.4)),
        GpsSample(t_us, 3, LAT0, LON0, ALT0, (0.0, 0.0, 0.0), 0.8, 1.2, 14) if gps else None,
        BatterySample(t_us, voltage_v, 1.0, 90.0),
    )


def free_port(kind: int) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Fcu:
    """The real fcu (built by build_fcu) with a pymavlink ground station on a UDP socket."""

    def __init__(self, tmp_path, sysid: int = 255) -> None:
        self.gcs_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.gcs_sock.bind(("127.0.0.1", 0))
        self.gcs_sock.setblocking(False)
        self.params_path = tmp_path / "params.parm"
        cfg = FcuConfig(
            sim=("127.0.0.1", free_port(socket.SOCK_STREAM)),
            outs=[self.gcs_sock.getsockname()],
            tcp_port=None,
            params_path=self.params_path,
        )
        self.runtime, _ = build_fcu(cfg)
        self.link = self.runtime.gcs.links[0]
        self.fcu_addr = self.link.local_address
        self.tx = mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=190)
        self.rx = mavlink_all.MAVLink(None)
        self.rx.robust_parsing = True
        self.t_us = 1_000
        self.received: list = []

    @property
    def ap(self):
        return self.runtime.autopilot

    def cycles(self, n: int, frame_us: int = FRAME_US, **frame_kw) -> None:
        for k in range(n):
            self.t_us += frame_us
            self.runtime.run_cycle(frame_at(self.t_us, **frame_kw))
            if k % 40 == 39:
                self.drain()  # before the socket's receive buffer overflows and drops frames
        self.drain()

    def run_s(self, seconds: float, frame_us: int = FRAME_US, **frame_kw) -> None:
        self.cycles(int(round(seconds * 1e6 / frame_us)), frame_us, **frame_kw)

    def send_raw(self, raw: bytes, sock: socket.socket | None = None) -> None:
        (sock or self.gcs_sock).sendto(raw, self.fcu_addr)
        before = self.link.counters.rx_bytes
        deadline = time.monotonic() + 2.0  # a hang guard, not a timing assertion
        while self.link.counters.rx_bytes == before and time.monotonic() < deadline:
            self.runtime.service_links()
        self.drain()

    def send(self, msg, sock: socket.socket | None = None) -> None:
        self.send_raw(msg.pack(self.tx), sock)

    def command(self, command: int, *params: float) -> int:
        p = [float(v) for v in params] + [0.0] * (7 - len(params))
        self.send(_M.MAVLink_command_long_message(1, 1, command, 0, *p))
        acks = [m for m in self.received if m.get_type() == "COMMAND_ACK" and m.command == command]
        assert acks, f"no COMMAND_ACK for {command}"
        return int(acks[-1].result)

    def drain(self, sock: socket.socket | None = None, into: list | None = None) -> None:
        sock = sock or self.gcs_sock
        parser = self.rx if sock is self.gcs_sock else mavlink_all.MAVLink(None)
        while True:
            try:
                data = sock.recv(65536)
            except BlockingIOError:
                return
            for m in parser.parse_buffer(data) or []:
                (self.received if into is None else into).append(m)

    def of_type(self, kind: str) -> list:
        return [m for m in self.received if m.get_type() == kind]

    def clear(self) -> None:
        self.drain()
        self.received.clear()

    def texts(self) -> list[str]:
        return [m.text for m in self.of_type("STATUSTEXT")]

    def close(self) -> None:
        for link in self.runtime.gcs.links:
            link.close()
        self.gcs_sock.close()


@pytest.fixture
def fcu(tmp_path):
    f = Fcu(tmp_path)
    f.run_s(3.0)  # attitude and position estimates converge on the standing frames
    yield f
    f.close()


# -- links ------------------------------------------------------------------------------------
def test_mavlink1_command_is_answered_in_mavlink2_to_the_asking_peer_only(fcu):
    other = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    other.bind(("127.0.0.1", 0))
    other.setblocking(False)
    try:
        fcu.send(_M.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3), sock=other)  # 2nd GCS joins
        fcu.clear()
        v1 = mavlink1.MAVLink(None, srcSystem=200, srcComponent=190)
        raw = mavlink1.MAVLink_command_long_message(
            1, 1, _M.MAV_CMD_REQUEST_PROTOCOL_VERSION, 0, 1, 0, 0, 0, 0, 0, 0
        ).pack(v1)
        assert raw[0] == 0xFE  # a MAVLink 1 frame
        fcu.gcs_sock.sendto(raw, fcu.fcu_addr)
        deadline = time.monotonic() + 2.0
        while fcu.runtime.protocols["commands"].handled == 0 and time.monotonic() < deadline:
            fcu.runtime.service_links()
        got_other: list = []
        fcu.drain()
        fcu.drain(sock=other, into=got_other)
        acks = fcu.of_type("COMMAND_ACK")
        assert len(acks) == 1 and acks[0].target_system == 200
        assert acks[0].get_msgbuf()[0] == 0xFD  # answered in MAVLink 2
        pv = [m for m in fcu.received if m.get_type() == "UNKNOWN_300"]
        frame = bytes(pv[0].data)  # pymavlink keeps the whole frame of an unknown message
        decoded = MAVLink_protocol_version_message.decode_payload(frame[10 : 10 + frame[1]])
        assert (decoded.version, decoded.min_version, decoded.max_version) == (200, 100, 200)
        assert not [m for m in got_other if m.get_type() in ("COMMAND_ACK", "UNKNOWN_300")]
        # ...but both peers get the broadcast telemetry
        fcu.cycles(400)
        fcu.drain(sock=other, into=got_other)
        assert [m for m in got_other if m.get_type() == "HEARTBEAT"]
    finally:
        other.close()


def test_bad_crc_garbage_and_infinite_parameters_are_counted_refused_and_reported(fcu):
    good = _M.MAVLink_command_long_message(
        1, 1, _M.MAV_CMD_DO_SET_MODE, 0, 1, 4, 0, 0, 0, 0, 0
    ).pack(fcu.tx)
    bad_crc = good[:-2] + bytes([good[-2] ^ 0xFF, good[-1]])
    fcu.send_raw(bad_crc)
    fcu.send_raw(b"\x00garbage\xff" * 3)
    assert fcu.link.counters.rx_bad >= 2
    assert int(fcu.ap.mode.number) == 0, "a frame with a bad CRC must not act"
    for i in range(7):  # +inf in each parameter position of a command that would act
        p = [1.0, 4.0, 0.0, 0.0, 0.0, 0.0, 0.0]
        p[i] = math.inf if i % 2 else -math.inf
        assert fcu.command(_M.MAV_CMD_DO_SET_MODE, *p) == _M.MAV_RESULT_DENIED
    assert fcu.command(_M.MAV_CMD_COMPONENT_ARM_DISARM, math.nan) == _M.MAV_RESULT_DENIED
    assert int(fcu.ap.mode.number) == 0 and not fcu.ap.armed
    commands = fcu.runtime.protocols["commands"]
    assert commands.nonfinite_refused == 8
    fcu.clear()
    fcu.run_s(1.1)
    named = {m.name: m.value for m in fcu.of_type("NAMED_VALUE_INT")}
    assert named["rx_bad"] == fcu.link.counters.rx_bad
    assert named["cmd_bad"] == 8
    assert fcu.command(_M.MAV_CMD_DO_SET_MODE, 1, 4) == _M.MAV_RESULT_ACCEPTED  # still serves


def test_clean_link_sends_no_health_counters(fcu):
    fcu.clear()
    fcu.run_s(2.0)
    assert fcu.of_type("NAMED_VALUE_INT") == []


# -- identity -----------------------------------------------------------------------------------
def test_mode_and_arming_change_show_in_an_extra_heartbeat_on_the_next_cycle(fcu):
    fcu.cycles(1)
    fcu.clear()
    assert fcu.command(_M.MAV_CMD_DO_SET_MODE, 1, 4) == _M.MAV_RESULT_ACCEPTED
    fcu.cycles(1)
    hbs = fcu.of_type("HEARTBEAT")
    assert len(hbs) == 1 and hbs[0].custom_mode == 4
    assert hbs[0].base_mode & _M.MAV_MODE_FLAG_GUIDED_ENABLED
    modes = fcu.of_type("CURRENT_MODE")
    assert len(modes) == 1 and modes[0].custom_mode == 4
    assert fcu.command(_M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == _M.MAV_RESULT_ACCEPTED
    fcu.clear()
    fcu.cycles(1)
    hbs = fcu.of_type("HEARTBEAT")
    assert len(hbs) == 1 and hbs[0].base_mode & _M.MAV_MODE_FLAG_SAFETY_ARMED
    assert hbs[0].system_status == _M.MAV_STATE_ACTIVE
    fcu.clear()
    fcu.run_s(2.0)
    assert len(fcu.of_type("HEARTBEAT")) in (2, 3)  # back to 1 Hz


def test_available_modes_by_index_and_all(fcu):
    modes = available_modes()
    fcu.clear()
    assert fcu.command(_M.MAV_CMD_REQUEST_MESSAGE, 435, 0) == _M.MAV_RESULT_ACCEPTED
    got = fcu.of_type("AVAILABLE_MODES")
    assert [m.mode_index for m in got] == list(range(1, len(modes) + 1))
    assert [m.custom_mode for m in got] == [int(m) for m in modes]
    assert all(m.number_modes == len(modes) for m in got)
    by_name = {m.mode_name: m for m in got}
    assert by_name["LOITER"].standard_mode == mavlink_all.MAV_STANDARD_MODE_POSITION_HOLD
    assert by_name["RTL"].standard_mode == mavlink_all.MAV_STANDARD_MODE_SAFE_RECOVERY
    assert by_name["GUIDED"].standard_mode == mavlink_all.MAV_STANDARD_MODE_NON_STANDARD
    fcu.clear()
    assert fcu.command(_M.MAV_CMD_REQUEST_MESSAGE, 435, 2) == _M.MAV_RESULT_ACCEPTED
    (one,) = fcu.of_type("AVAILABLE_MODES")
    assert one.mode_index == 2 and one.custom_mode == int(modes[1])
    assert fcu.command(_M.MAV_CMD_REQUEST_MESSAGE, 435, 99) == _M.MAV_RESULT_DENIED
    assert fcu.command(_M.MAV_CMD_REQUEST_MESSAGE, 436) == _M.MAV_RESULT_ACCEPTED
    assert fcu.of_type("CURRENT_MODE")[-1].custom_mode == 0


def test_banner_resent_on_autopilot_version_and_stream_requests_rate_limited(fcu):
    fcu.clear()
    assert fcu.command(_M.MAV_CMD_REQUEST_MESSAGE, 148) == _M.MAV_RESULT_ACCEPTED
    assert fcu.of_type("AUTOPILOT_VERSION")[0].uid != 0
    assert any(t.startswith("ArduCopter V4.5.") for t in fcu.texts())
    assert "Frame: QUAD/X" in fcu.texts()
    fcu.clear()
    assert fcu.command(_M.MAV_CMD_REQUEST_MESSAGE, 148) == _M.MAV_RESULT_ACCEPTED
    assert fcu.texts() == [], "AUTOPILOT_VERSION requests re-send it at most every 2 s"
    fcu.send(_M.MAVLink_request_data_stream_message(1, 1, 0, 4, 1))  # this GCS's first
    assert "Frame: QUAD/X" in fcu.texts()
    fcu.run_s(2.1)
    fcu.clear()
    fcu.send(_M.MAVLink_request_data_stream_message(1, 1, 0, 4, 1))  # MAVProxy's repeats
    assert fcu.texts() == []


def test_prearm_reasons_every_30_s_while_failing_and_disarmed(tmp_path):
    f = Fcu(tmp_path)
    try:
        f.ap.params.set("BATT_ARM_VOLT", 20.0)  # above the 16 V battery: pre-arm fails
        f.run_s(29.0, gps=False, frame_us=SLOW_US)
        assert not [t for t in f.texts() if t.startswith("PreArm:")], "first report at 30 s"
        f.run_s(2.0, gps=False, frame_us=SLOW_US)
        first = [t for t in f.texts() if t.startswith("PreArm:")]
        assert "PreArm: Battery 1 below minimum arming voltage" in first
        assert all(
            m.severity == _M.MAV_SEVERITY_CRITICAL
            for m in f.of_type("STATUSTEXT")
            if m.text.startswith("PreArm:")
        )
        f.clear()
        f.run_s(28.0, gps=False, frame_us=SLOW_US)
        assert not [t for t in f.texts() if t.startswith("PreArm:")]
        f.run_s(2.5, gps=False, frame_us=SLOW_US)
        assert "PreArm: Battery 1 below minimum arming voltage" in f.texts()
    finally:
        f.close()


# -- streams --------------------------------------------------------------------------------------
def test_timesync_answers_requests_with_sim_time_ns(fcu):
    fcu.clear()
    fcu.send(_M.MAVLink_timesync_message(0, 123456789))
    (ts,) = fcu.of_type("TIMESYNC")
    assert ts.ts1 == 123456789 and ts.tc1 == fcu.runtime.sim_time_us * 1000
    fcu.send(_M.MAVLink_timesync_message(5, 42))  # somebody's answer: ignored
    assert len(fcu.of_type("TIMESYNC")) == 1


def test_message_interval_default_and_unavailable(fcu):
    att = _M.MAVLINK_MSG_ID_ATTITUDE
    assert fcu.command(_M.MAV_CMD_SET_MESSAGE_INTERVAL, att, 0) == _M.MAV_RESULT_ACCEPTED
    fcu.clear()
    assert fcu.command(_M.MAV_CMD_GET_MESSAGE_INTERVAL, att) == _M.MAV_RESULT_ACCEPTED
    assert fcu.of_type("MESSAGE_INTERVAL")[-1].interval_us == default_interval_us("ATTITUDE")
    assert default_interval_us("ATTITUDE") == 100_000  # EXTRA1 at 10 Hz
    fcu.clear()
    fcu.command(_M.MAV_CMD_GET_MESSAGE_INTERVAL, _M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    assert fcu.of_type("MESSAGE_INTERVAL")[-1].interval_us == 0
    hz = 25.0
    fcu.command(_M.MAV_CMD_SET_MESSAGE_INTERVAL, att, 1e6 / hz)
    fcu.clear()
    fcu.run_s(4.0)
    assert len(fcu.of_type("ATTITUDE")) == pytest.approx(4.0 * hz, abs=1)


def test_home_position_broadcast_when_home_changes(fcu):
    fcu.cycles(2)
    fcu.clear()
    lat, lon = LAT0 + 1e-4, LON0 + 1e-4
    assert fcu.command(_M.MAV_CMD_DO_SET_HOME, 0, 0, 0, 0, lat, lon, ALT0) == 0
    fcu.cycles(1)
    (home,) = fcu.of_type("HOME_POSITION")
    # COMMAND_LONG carries float32: ~2e-6 deg of rounding
    assert abs(home.latitude - lat * 1e7) < 30 and abs(home.longitude - lon * 1e7) < 30
    fcu.cycles(3)
    assert len(fcu.of_type("HOME_POSITION")) == 1  # once per change
    assert fcu.command(_M.MAV_CMD_DO_SET_HOME, 0, 0, 0, 0, 0.0, 0.0, 0.0) == 2  # DENIED


def test_pid_tuning_per_mask_axis(fcu):
    mask = {"value": 5}
    telemetry = TelemetrySource(fcu.ap, sysid=1, pid_mask=lambda: mask["value"])
    msgs = telemetry.pid_tuning()
    assert [m.axis for m in msgs] == [_M.PID_TUNING_ROLL, _M.PID_TUNING_YAW]
    rate = fcu.ap.internals()["rate"]
    assert msgs[0].desired == pytest.approx(rate.roll.target, abs=1e-6)
    mask["value"] = 8
    (accz,) = telemetry.pid_tuning()
    assert accz.axis == _M.PID_TUNING_ACCZ
    mask["value"] = 0
    assert telemetry.pid_tuning() is None
    assert telemetry.wind().speed == 0.0


def test_gcs_pid_mask_set_over_the_link_sends_pid_tuning_for_those_axes_only(fcu):
    fcu.clear()
    fcu.run_s(1.0)
    assert fcu.of_type("PID_TUNING") == []  # default 0: ArduCopter sends none
    fcu.send(_M.MAVLink_param_set_message(1, 1, b"GCS_PID_MASK", 9, _M.MAV_PARAM_TYPE_INT16))
    (ack,) = [m for m in fcu.of_type("PARAM_VALUE") if m.param_id == "GCS_PID_MASK"]
    assert ack.param_value == 9.0
    hz = 10.0
    pid_id = _M.MAVLINK_MSG_ID_PID_TUNING
    assert fcu.command(_M.MAV_CMD_SET_MESSAGE_INTERVAL, pid_id, 1e6 / hz) == 0
    fcu.clear()
    fcu.run_s(2.0)
    axes = [m.axis for m in fcu.of_type("PID_TUNING")]
    assert set(axes) == {_M.PID_TUNING_ROLL, _M.PID_TUNING_ACCZ}  # bits 1 and 8
    assert axes.count(_M.PID_TUNING_ROLL) == pytest.approx(2.0 * hz, abs=1)
    assert axes.count(_M.PID_TUNING_ACCZ) == axes.count(_M.PID_TUNING_ROLL)


# -- commands -------------------------------------------------------------------------------
def test_flight_termination_disarms_at_once_and_motors_stop(fcu):
    assert fcu.command(_M.MAV_CMD_COMPONENT_ARM_DISARM, 1, 2989) == _M.MAV_RESULT_ACCEPTED
    fcu.cycles(40)
    assert fcu.ap.armed
    assert fcu.command(_M.MAV_CMD_DO_FLIGHTTERMINATION, 1) == _M.MAV_RESULT_ACCEPTED
    assert not fcu.ap.armed
    fcu.cycles(1)
    assert fcu.runtime.last_outputs.motor_cmd_norm == (0.0, 0.0, 0.0, 0.0)
    assert "Flight termination: motors off" in fcu.texts()
    assert fcu.command(_M.MAV_CMD_DO_FLIGHTTERMINATION, 0) == _M.MAV_RESULT_FAILED


def test_preflight_calibration_only_disarmed(fcu):
    cal = _M.MAV_CMD_PREFLIGHT_CALIBRATION
    assert fcu.command(cal, 1, 0, 1) == _M.MAV_RESULT_ACCEPTED
    assert {"Gyro calibration complete", "Barometer calibration complete"} <= set(fcu.texts())
    assert fcu.command(cal, 0, 1) == _M.MAV_RESULT_UNSUPPORTED  # compass: interactive
    assert fcu.command(cal, 0, 0, 0, 0, 1) == _M.MAV_RESULT_UNSUPPORTED  # full accel
    assert fcu.command(cal, 0, 0, 0, 0, 2) == _M.MAV_RESULT_ACCEPTED  # level
    assert fcu.command(cal, math.nan) == _M.MAV_RESULT_DENIED
    assert fcu.command(_M.MAV_CMD_COMPONENT_ARM_DISARM, 1, 2989) == _M.MAV_RESULT_ACCEPTED
    assert fcu.command(cal, 1) == _M.MAV_RESULT_DENIED


def test_reboot_acks_first_then_reloads_params_from_file_and_resets_the_core(fcu):
    fcu.ap.params.set("FS_GCS_TIMEOUT", 7.0)  # saved to the file
    fcu.ap.params.set("FS_GCS_TIMEOUT", 9.0, save=False)  # in memory only: lost on reboot
    assert fcu.command(_M.MAV_CMD_DO_SET_MODE, 1, 4) == 0
    old_core = fcu.ap
    fcu.send(_M.MAVLink_command_long_message(1, 1, 246, 0, 1, 0, 0, 0, 0, 0, 0))
    ack = fcu.of_type("COMMAND_ACK")[-1]
    assert ack.command == 246 and ack.result == _M.MAV_RESULT_ACCEPTED
    assert fcu.runtime.reboots == 1
    new_core = fcu.ap
    assert new_core is not old_core
    assert new_core.params.get("FS_GCS_TIMEOUT") == pytest.approx(7.0)
    assert int(new_core.mode.number) == 0 and not new_core.armed
    fcu.clear()
    fcu.run_s(3.0)
    assert any(t.startswith("ArduCopter V4.5.") for t in fcu.texts())  # boot banner again
    assert fcu.command(_M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == _M.MAV_RESULT_ACCEPTED
    assert fcu.command(246, 1) == _M.MAV_RESULT_FAILED  # refused while armed
    assert fcu.runtime.reboots == 1


def test_motor_test_spins_one_motor_for_its_time_then_stops(fcu):
    assert fcu.command(_M.MAV_CMD_DO_MOTOR_TEST, 2, 0, 30, 1.0, 0, 2) == 0  # board order
    fcu.cycles(1)
    out = fcu.runtime.last_outputs
    assert out.motor_cmd_norm == (0.0, 0.3, 0.0, 0.0) and out.armed
    assert not fcu.ap.armed
    assert fcu.command(_M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == _M.MAV_RESULT_TEMPORARILY_REJECTED
    fcu.clear()
    fcu.run_s(0.5)
    pwm = fcu.of_type("SERVO_OUTPUT_RAW")[-1]
    assert (pwm.servo1_raw, pwm.servo2_raw) == (1000, 1300)
    fcu.run_s(0.6)
    assert fcu.runtime.last_outputs == MotorOutputs((0.0, 0.0, 0.0, 0.0), False)


def test_motor_test_order_throttle_types_and_refusals():
    mt = MotorTest("X")
    kw = dict(armed=False, now_us=0, throttle_type=1, throttle=1500, timeout_s=1, order=1)
    assert mt.start(instance=2, count=0, **kw) == 0  # sequence 2 = rear-right = motor 4
    idle = MotorOutputs((0.0,) * 4, False)
    assert mt.apply(10, idle).motor_cmd_norm == (0.0, 0.0, 0.0, 0.5)
    assert mt.start(instance=1, count=4, **kw) == 0  # all four, clockwise from front right
    seen = [mt.apply(int(k * 1e6) + 10, idle).motor_cmd_norm.index(0.5) for k in range(4)]
    assert seen == [0, 3, 1, 2]
    assert mt.apply(4_000_010, idle) is idle and not mt.active
    assert mt.start(instance=1, count=0, **kw) == 0
    armed = MotorOutputs((0.2,) * 4, True)
    assert mt.apply(20, armed) is armed and not mt.active  # arming ends the test
    plus = MotorTest("+")
    assert plus.start(instance=1, count=0, **kw) == 0
    assert plus.apply(10, idle).motor_cmd_norm == (0.0, 0.0, 0.5, 0.0)  # front = motor 3
    bad = dict(kw, throttle=2500)
    assert mt.start(instance=1, count=0, **bad) == 2
    assert mt.start(instance=5, count=0, **kw) == 2
    assert mt.start(instance=1, count=0, **dict(kw, armed=True)) == 2
    assert mt.start(instance=1, count=0, **dict(kw, timeout_s=math.nan)) == 2
    assert mt.start(instance=1, count=0, **dict(kw, throttle_type=2)) == 3  # pilot: no RC


def test_scheduled_hooks_run_only_when_due_in_registration_order():
    from fcu.link.gcs import GcsEndpoint

    gcs = GcsEndpoint([], sysid=1)
    calls: list[tuple[str, int]] = []
    gcs.on_each_cycle(lambda f: calls.append(("every", f.time_us)))
    wake = gcs.on_due(lambda f: calls.append(("due", f.time_us)) or f.time_us + 10_000)
    gcs.on_due(lambda f: calls.append(("asleep", f.time_us)))  # returns None: sleeps
    gcs.on_each_cycle(lambda f: calls.append(("last", f.time_us)))
    for t in range(0, 30_000, FRAME_US):
        gcs.on_cycle(frame_at(t))
    due = [t for kind, t in calls if kind == "due"]
    assert due == [0, 10_000, 20_000]  # on its schedule only, never in between
    assert [t for kind, t in calls if kind == "asleep"] == [0]  # once, then not until woken
    assert [t for kind, t in calls if kind == "every"] == list(range(0, 30_000, FRAME_US))
    # on a cycle where a scheduled hook runs, all hooks run in registration order
    at_10ms = [kind for kind, t in calls if t == 10_000]
    assert at_10ms == ["every", "due", "last"]
    calls.clear()
    wake(0)  # something changed outside the hook: it runs on the next cycle
    gcs.on_cycle(frame_at(30_000))
    gcs.on_cycle(frame_at(32_500))
    assert [t for kind, t in calls if kind == "due"] == [30_000]


class _Core:
    """What `GcsEndpoint.on_change` watches on the control core: a change counter and home."""

    def __init__(self) -> None:
        self.changes = 0
        self.home: object = None


def test_change_hooks_run_on_the_cycle_the_core_changed_and_when_due_only():
    from fcu.link.gcs import GcsEndpoint

    gcs, core = GcsEndpoint([], sysid=1), _Core()
    calls: list[tuple[str, int]] = []
    gcs.on_each_cycle(lambda f: calls.append(("every", f.time_us)))
    gcs.on_change(lambda f: calls.append(("change", f.time_us)), core)  # None: when woken
    # due every 10 ms of its own, and woken on changes in between
    gcs.on_change(lambda f: calls.append(("timed", f.time_us)) or f.time_us + 10_000, core)
    for t in range(0, 30_000, FRAME_US):
        if t == 5_000:
            core.changes += 1  # a mode change, say (the core counts it in `step`)
        if t == 12_500:
            core.home = object()  # a new home: another object
        if t == 17_500:
            core.home = core.home  # the same object: nothing to look at
        gcs.on_cycle(frame_at(t))
    assert [t for kind, t in calls if kind == "change"] == [0, 5_000, 12_500]
    assert [t for kind, t in calls if kind == "timed"] == [0, 5_000, 12_500, 22_500]
    assert [t for kind, t in calls if kind == "every"] == list(range(0, 30_000, FRAME_US))
    assert gcs.time_us == 27_500
    with pytest.raises(ValueError):
        gcs.on_change(lambda f: None, _Core())  # one endpoint watches one core


def test_change_hooks_of_a_core_without_a_change_counter_run_every_cycle():
    from fcu.link.gcs import GcsEndpoint

    gcs, calls = GcsEndpoint([], sysid=1), []
    gcs.on_change(lambda f: calls.append(f.time_us), object())
    for t in range(0, 10_000, FRAME_US):
        gcs.on_cycle(frame_at(t))
    assert calls == list(range(0, 10_000, FRAME_US))


def test_streams_keep_their_rates_with_cycles_skipped_between_sends(fcu):
    streams = fcu.runtime.protocols["streams"]
    streams.streams_of(fcu.link).set_rate("ATTITUDE", 20.0)  # wakes the scheduled stream hook
    fcu.clear()
    fcu.run_s(1.0)
    times_ms = [m.time_boot_ms for m in fcu.of_type("ATTITUDE")]
    assert len(times_ms) == 20
    assert {b - a for a, b in itertools.pairwise(times_ms)} == {50}  # exactly every 50 ms
    streams.streams_of(fcu.link).set_rate("ATTITUDE", 0.0)
    fcu.clear()
    fcu.run_s(0.5)
    assert fcu.of_type("ATTITUDE") == [] and fcu.of_type("GLOBAL_POSITION_INT")  # others go on


def test_default_stream_rates_hold_and_frames_leave_batched_in_whole_frame_datagrams(fcu):
    """Over 10 s of sim time every streamed message comes at its group's default rate, exactly
    (the scheduler's phase is kept), HEARTBEAT at 1 Hz; what is due on one cycle leaves in one
    datagram per link (several whole frames, never a frame split, at most MAX_DATAGRAM_BYTES)."""
    from fcu.link.transports import MAX_DATAGRAM_BYTES

    fcu.clear()
    datagrams: list[bytes] = []
    for k in range(4000):  # 10 s of 400 Hz cycles
        fcu.t_us += FRAME_US
        fcu.runtime.run_cycle(frame_at(fcu.t_us))
        if k % 40 == 39 or k == 3999:
            while True:
                try:
                    datagrams.append(fcu.gcs_sock.recv(65536))
                except BlockingIOError:
                    break
    counts: dict[str, int] = {}
    frames_per_datagram = []
    for data in datagrams:
        parser = mavlink_all.MAVLink(None)  # fresh per datagram: no frame spans two of them
        msgs = parser.parse_buffer(data) or []
        assert sum(len(m.get_msgbuf()) for m in msgs) == len(data) <= MAX_DATAGRAM_BYTES
        frames_per_datagram.append(len(msgs))
        for m in msgs:
            counts[m.get_type()] = counts.get(m.get_type(), 0) + 1
    streamed = {name: n for name, n in counts.items() if name not in ("HEARTBEAT", "STATUSTEXT")}
    assert {"ATTITUDE", "GLOBAL_POSITION_INT", "SYS_STATUS", "VFR_HUD", "RAW_IMU"} <= set(streamed)
    for name, n in streamed.items():
        assert n == 10_000_000 // default_interval_us(name), name
    assert counts["HEARTBEAT"] == 10
    assert counts["ATTITUDE"] == 100 and counts["GLOBAL_POSITION_INT"] == 40
    assert max(frames_per_datagram) >= 10  # the 2 Hz groups and the 10 Hz one, together
    assert len(datagrams) < sum(counts.values()) / 4
