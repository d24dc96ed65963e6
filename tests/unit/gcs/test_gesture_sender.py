"""Gesture sender against a real pymavlink UDP listener on 127.0.0.1 (ephemeral port)."""

import math

import pytest
from pymavlink import mavutil

from gcs.gesture.policy import Action, ControlMode, Setpoint
from gcs.gesture.sender import (
    COPTER_MODE_GUIDED,
    COPTER_MODE_LAND,
    VELOCITY_TYPE_MASK,
    MavlinkSender,
    SenderError,
    euler_to_quaternion_wxyz,
    thrust_from_climb,
)


@pytest.fixture
def link():
    listener = mavutil.mavlink_connection("udpin:127.0.0.1:0", source_system=1)
    port = listener.port.getsockname()[1]
    sender = MavlinkSender.connect(f"udpout:127.0.0.1:{port}", max_climb_m_s=2.0)
    yield listener, sender
    sender.close()
    listener.close()


def receive(listener, kind, n=1, timeout_s=2.0):
    got = []
    while len(got) < n:
        msg = listener.recv_match(type=kind, blocking=True, timeout=timeout_s)
        assert msg is not None, f"no {kind} within {timeout_s} s"
        got.append(msg)
    return got


def test_hover_attitude_setpoint_is_level_with_half_thrust(link):
    listener, sender = link
    sender.send(Setpoint(ControlMode.ATTITUDE), now_s=0.0)
    (msg,) = receive(listener, "SET_ATTITUDE_TARGET")
    assert msg.thrust == pytest.approx(0.5)
    assert msg.q[0] == pytest.approx(1.0, abs=1e-6)
    assert msg.type_mask & 0b11 == 0b11 and not msg.type_mask & 0b100  # yaw rate used


def test_attitude_setpoint_carries_angles_climb_and_yaw_rate(link):
    listener, sender = link
    sp = Setpoint(ControlMode.ATTITUDE, roll_rad=0.2, pitch_rad=-0.1, climb_m_s=1.0,
                  yaw_rate_rad_s=0.5)  # fmt: skip
    sender.send(sp, now_s=10.0)
    (msg,) = receive(listener, "SET_ATTITUDE_TARGET")
    w, x, y, z = msg.q
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(2 * (w * y - z * x))
    assert roll == pytest.approx(0.2, abs=1e-5) and pitch == pytest.approx(-0.1, abs=1e-5)
    assert msg.thrust == pytest.approx(0.75)  # 1 m/s of 2 m/s max climb
    assert msg.body_yaw_rate == pytest.approx(0.5)


def test_velocity_setpoint_is_body_frame_with_ned_down(link):
    listener, sender = link
    sp = Setpoint(ControlMode.VELOCITY, vel_fwd_m_s=1.5, vel_right_m_s=-0.5, climb_m_s=0.4,
                  yaw_rate_rad_s=-0.2)  # fmt: skip
    sender.send(sp, now_s=0.0)
    (msg,) = receive(listener, "SET_POSITION_TARGET_LOCAL_NED")
    assert msg.coordinate_frame == mavutil.mavlink.MAV_FRAME_BODY_OFFSET_NED
    assert msg.type_mask == VELOCITY_TYPE_MASK
    assert (msg.vx, msg.vy, msg.vz) == pytest.approx((1.5, -0.5, -0.4))
    assert msg.yaw_rate == pytest.approx(-0.2)


def test_tick_keeps_stream_at_least_10_hz_and_heartbeats_1_hz(link):
    listener, sender = link
    sender.send(Setpoint(ControlMode.ATTITUDE), now_s=0.0)
    t = 0.0
    while t < 2.0:  # nobody sends new setpoints for 2 s; tick runs every 20 ms
        t += 0.02
        sender.tick(t)
    assert sender.stats.setpoints >= 20  # 1 + one per 100 ms
    assert sender.stats.heartbeats == 2  # t = 0.02 and t >= 1.02
    got = receive(listener, ["SET_ATTITUDE_TARGET", "HEARTBEAT"], n=sender.stats.setpoints + 2)
    assert sum(m.get_type() == "HEARTBEAT" for m in got) == 2


def test_actions_become_mode_arm_and_takeoff_commands(link):
    listener, sender = link
    sender.guided()
    sender.act(Action.ARM)
    sender.act(Action.TAKEOFF)
    sender.act(Action.LAND)
    cmds = receive(listener, "COMMAND_LONG", n=6)
    summary = [(c.command, c.param1, c.param2) for c in cmds]
    mode = mavutil.mavlink.MAV_CMD_DO_SET_MODE
    assert summary[0] == (mode, 1.0, COPTER_MODE_GUIDED)
    assert summary[2][0] == mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM and summary[2][1] == 1.0
    assert cmds[4].command == mavutil.mavlink.MAV_CMD_NAV_TAKEOFF and cmds[4].param7 == 2.5
    assert summary[5] == (mode, 1.0, COPTER_MODE_LAND)


def test_thrust_mapping_is_clamped_climb_rate():
    assert thrust_from_climb(0.0, 1.0) == 0.5
    assert thrust_from_climb(-5.0, 1.0) == 0.0
    assert thrust_from_climb(0.5, 1.0) == 0.75
    q = euler_to_quaternion_wxyz(0.0, 0.0, math.pi / 2)
    assert q == pytest.approx([math.cos(math.pi / 4), 0, 0, math.sin(math.pi / 4)])


def test_unreachable_vehicle_is_a_clear_error():
    with pytest.raises(SenderError, match="cannot open MAVLink connection"):
        MavlinkSender.connect("tcp:127.0.0.1:1")
