"""MissionClient against an in-test vehicle on 127.0.0.1 UDP: round trips, refusals, timeouts."""

from __future__ import annotations

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

import gcs.mission_client as mission_client
from gcs.connection import GcsError
from gcs.mission_client import MissionClient
from gcs.mission_plan import CMD_RALLY, CMD_WAYPOINT, FENCE, MISSION, RALLY, PlanItem, PlanSet
from tests.unit.gcs.mavlink_responder import Responder

_M = mavlink2


@pytest.fixture(autouse=True)
def fast_resends(monkeypatch):
    monkeypatch.setattr(mission_client, "RESEND_S", 0.3)


def ten_items() -> list[PlanItem]:
    """Ten distinct items: global waypoints with params, a local-frame one, a MISSION-frame one."""
    items = [
        PlanItem(CMD_WAYPOINT, _M.MAV_FRAME_GLOBAL_RELATIVE_ALT, 0.5 * i, 2.0, 0.0, 90.0 + i,
                 47.3977419 + i * 1e-4, 8.5455938 - i * 2e-4, 10.0 + i)
        for i in range(8)
    ]  # fmt: skip
    items.append(PlanItem(CMD_WAYPOINT, _M.MAV_FRAME_LOCAL_NED, 0, 0, 0, 0, 12.3456, -7.5, -20.0))
    items.append(PlanItem(_M.MAV_CMD_DO_CHANGE_SPEED, _M.MAV_FRAME_MISSION, 1, 4.5, -1, 0, 0, 0, 0))
    return items


def test_upload_then_download_round_trips_ten_items_to_wire_resolution():
    items = ten_items()
    seen: list[tuple[int, int]] = []
    with Responder() as vehicle, vehicle.link() as link:
        client = MissionClient(link)
        client.upload(items, MISSION, progress=lambda got, n: seen.append((got, n)))
        assert [m.seq for m in vehicle.stored[MISSION]] == list(range(10))
        back = client.download(MISSION)
    assert len(back) == 10
    assert all(a.same_as(b) for a, b in zip(items, back, strict=True)), (items, back)
    assert back[8].x == pytest.approx(12.3456, abs=1e-4) and back[8].frame == _M.MAV_FRAME_LOCAL_NED
    assert back[0].y == pytest.approx(8.5455938, abs=1.5e-7)
    assert seen == [(i, 10) for i in range(1, 11)]


def test_plan_round_trip_puts_home_at_seq_zero_and_keeps_fence_and_rally_apart():
    plan = PlanSet(
        mission=ten_items()[:3],
        home=(47.0, 8.0, 400.0),
        rally=[PlanItem(CMD_RALLY, _M.MAV_FRAME_GLOBAL_RELATIVE_ALT, x=47.001, y=8.002, z=30.0)],
    )
    with Responder() as vehicle, vehicle.link() as link:
        client = MissionClient(link)
        client.upload_plan(plan)
        assert len(vehicle.stored[MISSION]) == 4 and FENCE not in vehicle.stored
        back = client.download_plan()
    assert back.home == pytest.approx((47.0, 8.0, 400.0), abs=1e-6)
    assert all(a.same_as(b) for a, b in zip(plan.mission, back.mission, strict=True))
    assert back.fence == []
    assert len(back.rally) == 1 and back.rally[0].same_as(plan.rally[0])


def test_upload_larger_than_the_vehicle_stores_raises_no_space():
    with (
        Responder(capacity=5) as vehicle,
        vehicle.link() as link,
        pytest.raises(GcsError, match="mission upload refused: NO_SPACE") as err,
    ):
        MissionClient(link).upload(ten_items(), MISSION)
    assert "at item" not in str(err.value)  # refused before any item was requested
    assert MISSION not in vehicle.stored


def test_upload_item_the_vehicle_rejects_raises_invalid_naming_the_item():
    with (
        Responder(invalid_at=3) as vehicle,
        vehicle.link() as link,
        pytest.raises(GcsError, match=r"fence upload refused at item 3: INVALID$"),
    ):
        MissionClient(link).upload(ten_items(), FENCE)
    assert FENCE not in vehicle.stored


def test_clear_empties_the_plan_on_the_vehicle():
    with Responder() as vehicle, vehicle.link() as link:
        client = MissionClient(link)
        client.upload(ten_items()[:2], RALLY)
        client.clear(RALLY)
        assert client.download(RALLY) == []
    assert vehicle.stored[RALLY] == []


def test_upload_to_a_silent_vehicle_times_out_with_gcs_error():
    with (
        Responder(answer_missions=False) as vehicle,
        vehicle.link(timeout_s=1.0) as link,
        pytest.raises(GcsError, match=r"mission upload timed out after 1 s \(0 of 10\)"),
    ):
        MissionClient(link).upload(ten_items(), MISSION)
    assert vehicle.received.count("MISSION_COUNT") >= 2  # the COUNT was resent while quiet


def test_download_and_clear_from_a_silent_vehicle_give_gcs_error():
    with Responder(answer_missions=False) as vehicle, vehicle.link() as link:
        client = MissionClient(link)
        with pytest.raises(GcsError, match="mission download: no MISSION_COUNT"):
            client.download(MISSION)
        with pytest.raises(GcsError, match="fence clear: no MISSION_ACK"):
            client.clear(FENCE)
    assert vehicle.received.count("MISSION_REQUEST_LIST") == mission_client.ATTEMPTS
    assert vehicle.received.count("MISSION_CLEAR_ALL") == mission_client.ATTEMPTS
