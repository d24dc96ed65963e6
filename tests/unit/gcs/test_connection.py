"""VehicleLink against an in-test vehicle on 127.0.0.1 UDP: heartbeat, command ACKs, timeouts."""

from __future__ import annotations

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

import gcs.connection as connection
from gcs.connection import GcsError, UsageError, VehicleLink
from tests.unit.gcs.mavlink_responder import VEHICLE_SYSID, Responder

_M = mavlink2


@pytest.fixture(autouse=True)
def fast_retries(monkeypatch):
    monkeypatch.setattr(connection, "COMMAND_RETRY_S", 0.3)


def test_wait_heartbeat_learns_the_vehicle_system_and_component():
    with Responder() as vehicle, vehicle.link() as link:
        assert link.target_system == VEHICLE_SYSID
        assert link.target_component == 1
        assert link.state.heartbeat.autopilot == _M.MAV_AUTOPILOT_ARDUPILOTMEGA
        assert link.state.armed is False


def test_command_returns_the_ack_result_after_one_send_when_answered():
    with Responder(command_result=_M.MAV_RESULT_DENIED) as vehicle, vehicle.link() as link:
        result = link.command(_M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert result == _M.MAV_RESULT_DENIED
    assert vehicle.commands == [(_M.MAV_CMD_COMPONENT_ARM_DISARM, 0)]


def test_command_retransmits_with_confirmation_counting_up_when_acks_are_dropped():
    with Responder(drop_acks=2) as vehicle, vehicle.link() as link:
        result = link.command(_M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert result == _M.MAV_RESULT_ACCEPTED
    assert vehicle.commands == [(_M.MAV_CMD_COMPONENT_ARM_DISARM, c) for c in (0, 1, 2)]


def test_require_raises_naming_the_refusal():
    with (
        Responder(command_result=_M.MAV_RESULT_TEMPORARILY_REJECTED) as vehicle,
        vehicle.link() as link,
        pytest.raises(GcsError, match="NAV_TAKEOFF refused: TEMPORARILY_REJECTED"),
    ):
        link.require(_M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 10)


def test_command_with_no_ack_gives_gcs_error_after_every_attempt():
    with (
        Responder(answer_commands=False) as vehicle,
        vehicle.link(timeout_s=5.0) as link,
        pytest.raises(GcsError, match="no COMMAND_ACK for COMPONENT_ARM_DISARM"),
    ):
        link.command(_M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    confirmations = [c for _, c in vehicle.commands]
    assert confirmations == list(range(connection.COMMAND_ATTEMPTS))


def test_wait_heartbeat_times_out_with_gcs_error_when_nothing_answers():
    with Responder() as vehicle:
        vehicle.__exit__()  # the port is now closed: nothing will ever answer
        link = VehicleLink.open(f"udpout:127.0.0.1:{vehicle.port}", timeout_s=0.6)
        with link, pytest.raises(GcsError, match=r"no heartbeat from a vehicle .* 0.6 s"):
            link.wait_heartbeat()


def test_wait_for_times_out_with_gcs_error_naming_what():
    with (
        Responder() as vehicle,
        vehicle.link() as link,
        pytest.raises(GcsError, match=r"timed out after 0\.3 s waiting for the moon"),
    ):
        link.wait_for("STATUSTEXT", timeout_s=0.3, what="the moon")


@pytest.mark.parametrize(
    ("url", "sysid", "match"),
    [("", None, "needs a pymavlink URL"), ("nonsense", None, "needs a pymavlink URL"),
     ("udpout:127.0.0.1:9", 0, "--sysid must be 1..255"),
     ("udpout:127.0.0.1:9", 256, "--sysid must be 1..255")],
)  # fmt: skip
def test_open_rejects_bad_input_with_usage_error(url, sysid, match):
    with pytest.raises(UsageError, match=match):
        VehicleLink.open(url, sysid=sysid)


def test_long_statustext_chunks_are_joined_into_one_text():
    state = connection.VehicleState()
    mav = _M.MAVLink(None)
    part1, part2 = "A" * 50, "tail"
    state.add_text(mav.statustext_encode(4, part1.encode(), 9, 0))
    assert state.text_complete is False
    state.add_text(mav.statustext_encode(4, part2.encode(), 9, 1))
    assert state.texts == [(4, part1 + part2)]
    assert state.text_complete is True


def test_link_speaks_mavlink2_from_its_first_packet(monkeypatch):
    """MAVLink 1 would drop mission_type (fence/rally landing in the mission) until the first
    MAVLink 2 packet is heard, and the late switch would reset the randomised sequence."""
    monkeypatch.delenv("MAVLINK20", raising=False)
    with VehicleLink.open("udpout:127.0.0.1:9", timeout_s=1.0) as link:
        assert link.conn.WIRE_PROTOCOL_VERSION == "2.0"
        assert type(link.conn.mav).__module__ == "pymavlink.dialects.v20.ardupilotmega"
        packet = link.conn.mav.mission_count_encode(1, 1, 3, _M.MAV_MISSION_TYPE_FENCE).pack(
            link.conn.mav
        )
    assert packet[0] == 0xFD  # MAVLink 2 magic
