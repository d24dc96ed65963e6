"""Offboard setpoints, sticks and mission commands decoded against a real Autopilot.

Flights are in tests/integration and tests/e2e; here the decoding: which messages are rejected
(bad mask, frame, NaN, huge values, non-unit quaternion), which are ignored outside GUIDED, and
how sticks map to PilotInput.
"""

import math

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from fcu.core import Autopilot, CopterMode, ParameterStore
from fcu.link.commands import CommandProtocol
from fcu.link.gcs import GcsEndpoint
from fcu.link.manual_control import ManualControlProtocol, deadzone
from fcu.link.mission_commands import MissionCommands
from fcu.link.offboard import OffboardProtocol
from fcu.link.transports import Received, new_codec

from .test_mission_protocol import PEER, MemoryLink

_M = mavlink2
POS_ONLY = 0b0000_1101_1111_1000
VEL_ONLY = 0b0000_1101_1100_0111


class Bench:
    def __init__(self, frames) -> None:
        self.link = MemoryLink()
        self.gcs = GcsEndpoint([self.link], 1)
        self.ap = Autopilot(ParameterStore())
        for i in range(400 * 3):
            self.ap.step(frames(i))
        self.off = OffboardProtocol(self.gcs, self.ap)
        self.manual = ManualControlProtocol(self.gcs, self.ap)
        self.commands = CommandProtocol(self.gcs)
        MissionCommands(self.gcs, self.commands, self.ap)
        self.codecs = {}

    def rx(self, msg, sysid=255):
        codec = self.codecs.setdefault(sysid, new_codec(sysid, 190))
        raw = msg.pack(codec)
        parsed = new_codec(1, 1).parse_buffer(raw)[0]
        self.gcs._route(self.link, Received(parsed, bytes(raw), PEER))

    def local(self, mask, frame=_M.MAV_FRAME_LOCAL_NED, x=0.0, y=0.0, z=-5.0, vx=0.0, yaw=0.0):
        return _M.MAVLink_set_position_target_local_ned_message(
            0, 1, 1, frame, mask, x, y, z, vx, 0, 0, 0, 0, 0, yaw, 0
        )

    def ack(self, cmd, *p):
        params = [*p, 0, 0, 0, 0, 0, 0, 0][:7]
        self.rx(_M.MAVLink_command_long_message(1, 1, cmd, 0, *params))
        acks = [m for m in self.link.sent if m.get_type() == "COMMAND_ACK"]
        self.link.sent.clear()
        return acks[-1].result


@pytest.fixture
def bench(frames):
    return Bench(frames)


def test_invalid_masks_frames_and_values_are_rejected(bench):
    c = bench.off.counters
    bench.rx(bench.local(0b0000_1101_1111_1111))  # everything ignored
    bench.rx(bench.local(0b0000_1100_0011_1000))  # position + acceleration, no velocity
    bench.rx(bench.local(0b0000_1110_0011_1111 & ~0b1_1100_0000 | 0b10_0000_0000))  # force set
    bench.rx(bench.local(POS_ONLY, frame=_M.MAV_FRAME_GLOBAL_INT))  # not a local frame
    bench.rx(bench.local(POS_ONLY, x=math.nan))
    bench.rx(bench.local(POS_ONLY, x=1e9))
    bench.rx(bench.local(VEL_ONLY, vx=500.0))
    assert c.rejected == 7 and c.accepted == 0


def test_valid_setpoints_outside_guided_are_ignored_like_arducopter(bench):
    assert bench.ap.mode.number is CopterMode.STABILIZE
    bench.rx(bench.local(POS_ONLY))
    bench.rx(bench.local(VEL_ONLY, vx=2.0))
    assert bench.off.counters.ignored == 2 and bench.off.counters.rejected == 0


def test_attitude_target_needs_a_unit_quaternion_and_a_thrust(bench):
    q = [math.cos(0.1), math.sin(0.1), 0.0, 0.0]
    bad_q = [1.01, 0.0, 0.0, 0.0]
    bench.rx(_M.MAVLink_set_attitude_target_message(0, 1, 1, 0b0000_0111, bad_q, 0, 0, 0, 0.5))
    bench.rx(_M.MAVLink_set_attitude_target_message(0, 1, 1, 0b0100_0111, q, 0, 0, 0, 0.5))
    bench.rx(_M.MAVLink_set_attitude_target_message(0, 1, 1, 0b1000_0111, q, 0, 0, 0, 0.5))
    bench.rx(_M.MAVLink_set_attitude_target_message(0, 1, 1, 0b0000_0111, q, 0, 0, 0, 1.5))
    assert bench.off.counters.rejected == 4
    bench.rx(_M.MAVLink_set_attitude_target_message(0, 1, 1, 0b0000_0111, q, 0, 0, 0, 0.5))
    assert bench.off.counters.ignored == 1  # valid, but not GUIDED


def test_sticks_only_from_sysid_mygcs_and_mapped_with_deadzone(bench):
    bench.rx(_M.MAVLink_manual_control_message(1, 500, -250, 700, 20, 0), sysid=200)
    assert bench.manual.refused == 1 and bench.ap._pilot.throttle == 0.0
    bench.rx(_M.MAVLink_manual_control_message(1, 500, -250, 700, 20, 0))
    p = bench.ap._pilot
    assert p.pitch == pytest.approx(deadzone(-0.5))  # stick forward = nose down
    assert p.roll == pytest.approx(deadzone(-0.25))
    assert p.throttle == pytest.approx(0.7)
    assert p.yaw == 0.0  # 20/1000 is inside the dead zone
    # RC override: 1900 on pitch = stick back = nose up; UINT16_MAX leaves yaw; 0 releases roll
    bench.rx(_M.MAVLink_rc_channels_override_message(1, 1, 0, 1900, 1500, 65535, *[0] * 14))
    p = bench.ap._pilot
    assert p.roll == 0.0 and p.pitch == pytest.approx(deadzone(0.8)) and p.throttle == 0.5


def test_rc_failsafe_triggers_when_sticks_stop(bench, frames):
    bench.rx(_M.MAVLink_manual_control_message(1, 0, 0, 500, 0, 0))
    i0 = 400 * 3
    texts = []
    for i in range(i0, i0 + 400 * 4):
        bench.ap.step(frames(i))
        texts += [t for _, t in bench.ap.drain_statustext()]
    assert "Radio Failsafe" in texts
    assert bench.ap.rc_failsafe.active
    bench.rx(_M.MAVLink_manual_control_message(1, 0, 0, 500, 0, 0))
    assert not bench.ap.rc_failsafe.active
    assert "Radio Failsafe Cleared" in [t for _, t in bench.ap.drain_statustext()]


def test_mission_commands_validate_their_parameters(bench):
    assert bench.ack(_M.MAV_CMD_MISSION_START, 1, 0) == _M.MAV_RESULT_DENIED  # partial mission
    assert bench.ack(_M.MAV_CMD_MISSION_START, 0, 0) == _M.MAV_RESULT_FAILED  # no mission
    assert bench.ack(_M.MAV_CMD_DO_SET_MISSION_CURRENT, 2.5) == _M.MAV_RESULT_DENIED
    assert bench.ack(_M.MAV_CMD_DO_CHANGE_SPEED, 1, math.nan) == _M.MAV_RESULT_DENIED
    assert bench.ack(_M.MAV_CMD_CONDITION_YAW, 90, 30, 1, 3) == _M.MAV_RESULT_DENIED
    assert bench.ack(_M.MAV_CMD_DO_PAUSE_CONTINUE, 0.5) == _M.MAV_RESULT_DENIED
    assert bench.ack(_M.MAV_CMD_DO_REPOSITION, -1, 0, 0, 0, -35.36, 149.16, 10) == (
        _M.MAV_RESULT_DENIED  # not GUIDED and no CHANGE_MODE flag
    )
    assert bench.ack(_M.MAV_CMD_NAV_LOITER_UNLIM) == _M.MAV_RESULT_ACCEPTED
    assert bench.ap.mode.number is CopterMode.LOITER
