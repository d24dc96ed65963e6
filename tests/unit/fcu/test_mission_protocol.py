"""MISSION_* protocol against a real Autopilot and GcsEndpoint over an in-memory link."""

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from fcu.core import Autopilot, ParameterStore
from fcu.core.mission import MissionType
from fcu.link.gcs import GcsEndpoint
from fcu.link.missions import RETRY_S, TIMEOUT_S, MissionProtocol
from fcu.link.transports import Received, new_codec
from tests.unit.fcu.memory_link import MemoryLink

_M = mavlink2
LAT, LON = -35.363261, 149.165230
PEER = ("127.0.0.1", 14550)


class Clock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


class Bench:
    def __init__(self) -> None:
        self.link = MemoryLink()
        self.gcs = GcsEndpoint([self.link], 1)
        self.ap = Autopilot(ParameterStore())
        self.clock = Clock()
        self.proto = MissionProtocol(self.gcs, self.ap, clock=self.clock)
        self.codecs = {}

    def rx(self, msg, sysid=255, compid=190) -> None:
        codec = self.codecs.setdefault((sysid, compid), new_codec(sysid, compid))
        raw = msg.pack(codec)
        parsed = new_codec(1, 1).parse_buffer(raw)[0]
        self.gcs._route(self.link, Received(parsed, bytes(raw), PEER))

    def take(self, kind=None):
        out = [m for m in self.link.sent if kind is None or m.get_type() == kind]
        self.link.sent.clear()
        return out


def item(seq, lat=LAT, lon=LON, alt=10.0, cmd=16, mission_type=0, frame=6):
    return _M.MAVLink_mission_item_int_message(
        1, 1, seq, frame, cmd, 0, 1, 0, 0, 0, 0, int(lat * 1e7), int(lon * 1e7), alt, mission_type
    )


@pytest.fixture
def bench():
    return Bench()


def upload(b: Bench, n: int, mission_type: int = 0, cmd: int = 16) -> list:
    b.rx(_M.MAVLink_mission_count_message(1, 1, n, mission_type))
    acks = []
    for _ in range(n + 1):
        sent = b.take()
        reqs = [m for m in sent if m.get_type() == "MISSION_REQUEST_INT"]
        acks += [m for m in sent if m.get_type() == "MISSION_ACK"]
        if not reqs:
            break
        seq = reqs[-1].seq
        b.rx(item(seq, lat=LAT + seq * 1e-5, mission_type=mission_type, cmd=cmd))
    return acks + b.take("MISSION_ACK")


def test_upload_requests_each_item_then_acks_and_download_returns_them_with_home_at_0(bench):
    acks = upload(bench, 4)
    assert [a.type for a in acks] == [_M.MAV_MISSION_ACCEPTED]
    assert len(bench.ap.plan(MissionType.MISSION).items) == 3  # seq 0 is home, not stored
    bench.rx(_M.MAVLink_mission_request_list_message(1, 1, 0))
    (count,) = bench.take("MISSION_COUNT")
    assert count.count == 4
    bench.rx(_M.MAVLink_mission_request_int_message(1, 1, 2, 0))
    (it,) = bench.take("MISSION_ITEM_INT")
    assert it.seq == 2 and it.x == int((LAT + 2e-5) * 1e7) and it.z == 10.0 and it.frame == 6
    bench.rx(_M.MAVLink_mission_request_message(1, 1, 3, 0))  # legacy float download
    (legacy,) = bench.take("MISSION_ITEM")
    assert legacy.x == pytest.approx(LAT + 3e-5, abs=1e-6)
    bench.rx(_M.MAVLink_mission_request_int_message(1, 1, 9, 0))
    (ack,) = bench.take("MISSION_ACK")
    assert ack.type == _M.MAV_MISSION_INVALID_SEQUENCE


def test_lost_item_is_requested_again_and_stalled_upload_is_cancelled(bench):
    bench.rx(_M.MAVLink_mission_count_message(1, 1, 3, 0))
    assert [m.seq for m in bench.take("MISSION_REQUEST_INT")] == [0]
    bench.clock.t += RETRY_S * 0.5
    bench.proto.tick()
    assert bench.take("MISSION_REQUEST_INT") == []  # not yet
    bench.clock.t += RETRY_S * 0.6
    bench.proto.tick()
    assert [m.seq for m in bench.take("MISSION_REQUEST_INT")] == [0]
    bench.clock.t += TIMEOUT_S + 0.1
    bench.proto.tick()
    (ack,) = bench.take("MISSION_ACK")
    assert ack.type == _M.MAV_MISSION_OPERATION_CANCELLED
    assert bench.proto.uploads == {}


def test_second_uploader_is_denied_while_the_first_continues(bench):
    bench.rx(_M.MAVLink_mission_count_message(1, 1, 2, 0))
    bench.take()
    bench.rx(_M.MAVLink_mission_count_message(1, 1, 5, 0), sysid=254)
    (ack,) = bench.take("MISSION_ACK")
    assert ack.type == _M.MAV_MISSION_DENIED and ack.target_system == 254
    bench.rx(item(0))
    bench.rx(item(1))
    (ack,) = bench.take("MISSION_ACK")
    assert ack.type == _M.MAV_MISSION_ACCEPTED and ack.target_system == 255


def test_out_of_order_item_is_invalid_sequence_and_a_repeat_is_ignored(bench):
    bench.rx(_M.MAVLink_mission_count_message(1, 1, 3, 0))
    bench.take()
    bench.rx(item(0))
    bench.take()
    bench.rx(item(0))  # retransmission: nothing
    assert bench.take() == []
    bench.rx(item(2))
    (ack,) = bench.take("MISSION_ACK")
    assert ack.type == _M.MAV_MISSION_INVALID_SEQUENCE
    bench.rx(item(1))
    bench.rx(item(2))
    assert [a.type for a in bench.take("MISSION_ACK")] == [_M.MAV_MISSION_ACCEPTED]
    bench.rx(item(2))  # our ACK was lost and the GCS re-sends the last item: ACK again
    assert [a.type for a in bench.take("MISSION_ACK")] == [_M.MAV_MISSION_ACCEPTED]


def test_count_zero_clears_and_too_many_is_no_space(bench):
    upload(bench, 3)
    bench.rx(_M.MAVLink_mission_count_message(1, 1, 0, 0))
    (ack,) = bench.take("MISSION_ACK")
    assert ack.type == _M.MAV_MISSION_ACCEPTED
    assert bench.ap.plan(MissionType.MISSION).items == ()
    bench.rx(_M.MAVLink_mission_count_message(1, 1, 5000, 0))
    (ack,) = bench.take("MISSION_ACK")
    assert ack.type == _M.MAV_MISSION_NO_SPACE


def test_invalid_item_aborts_the_upload_and_keeps_the_old_plan(bench):
    upload(bench, 3)
    before = bench.ap.plan(MissionType.MISSION)
    bench.rx(_M.MAVLink_mission_count_message(1, 1, 3, 0))
    bench.rx(item(0))
    bench.take()
    bench.rx(item(1, frame=_M.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT))
    (ack,) = bench.take("MISSION_ACK")
    assert ack.type == _M.MAV_MISSION_UNSUPPORTED_FRAME
    assert bench.ap.plan(MissionType.MISSION) == before


def test_empty_fence_and_rally_download_complete_with_count_zero(bench):
    for mt in (1, 2):
        bench.rx(_M.MAVLink_mission_request_list_message(1, 1, mt))
        (count,) = bench.take("MISSION_COUNT")
        assert count.count == 0 and count.mission_type == mt


def test_rally_upload_is_stored_separately_and_clear_all_empties_it(bench):
    acks = upload(bench, 2, mission_type=2, cmd=16)
    assert acks[-1].type == _M.MAV_MISSION_UNSUPPORTED  # a waypoint is no rally point
    acks = upload(bench, 2, mission_type=2, cmd=_M.MAV_CMD_NAV_RALLY_POINT)
    assert acks[-1].type == _M.MAV_MISSION_ACCEPTED
    assert len(bench.ap.plan(MissionType.RALLY).items) == 2  # no home item in rally plans
    assert bench.ap.plan(MissionType.MISSION).items == ()
    bench.rx(_M.MAVLink_mission_clear_all_message(1, 1, 2))
    (ack,) = bench.take("MISSION_ACK")
    assert ack.type == _M.MAV_MISSION_ACCEPTED
    assert bench.ap.plan(MissionType.RALLY).items == ()


def test_legacy_mission_item_upload_is_accepted(bench):
    bench.rx(_M.MAVLink_mission_count_message(1, 1, 2, 0))
    bench.take()
    bench.rx(_M.MAVLink_mission_item_message(1, 1, 0, 0, 16, 0, 1, 0, 0, 0, 0, LAT, LON, 0, 0))
    (req,) = bench.take("MISSION_REQUEST")  # answered in kind
    assert req.seq == 1
    bench.rx(_M.MAVLink_mission_item_message(1, 1, 1, 3, 16, 0, 1, 0, 0, 0, 0, LAT, LON, 5, 0))
    (ack,) = bench.take("MISSION_ACK")
    assert ack.type == _M.MAV_MISSION_ACCEPTED
    (stored,) = bench.ap.plan(MissionType.MISSION).items
    assert stored.x == pytest.approx(LAT, abs=1e-5) and stored.z == 5.0


def test_mission_current_and_reached_still_go_out_when_the_cycle_hook_skips_unchanged_cycles(bench):
    from fcu.core.sensors import SensorFrame, make_imu_sample

    assert [a.type for a in upload(bench, 3)] == [0]
    frame = SensorFrame(2500, make_imu_sample(2500, (0.0, 0.0, -9.8), (0.0, 0.0, 0.0)))
    bench.gcs.on_cycle(frame)
    bench.take()
    changes = bench.ap.changes
    for _ in range(5):  # nothing changed: no MISSION_CURRENT, the counter stays
        bench.gcs.on_cycle(frame)
    assert bench.take("MISSION_CURRENT") == [] and bench.ap.changes == changes
    assert bench.ap.set_mission_current(2) == 0
    assert bench.ap.changes > changes
    bench.gcs.on_cycle(frame)
    bench.gcs.on_cycle(frame)
    assert [m.seq for m in bench.take("MISSION_CURRENT")] == [2]
    bench.ap._reached.append(1)  # as the core queues a reached item after a step
    bench.ap.ctx.changes += 1
    bench.gcs.on_cycle(frame)
    assert [m.seq for m in bench.take("MISSION_ITEM_REACHED")] == [1]
