"""Stored plans (mission, fence, rally) survive a rebuilt core, as in ArduPilot's storage."""

import json
import math
from dataclasses import astuple

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from fcu.core import Autopilot, ParameterStore
from fcu.core.mission import MissionItem, MissionType
from fcu.link.plan_storage import PlanStorage, plans_file_for, restore_plans
from tests.unit.fcu.test_mission_protocol import LAT, LON, Bench, upload

_M = mavlink2


def _fence(n: int = 4) -> tuple[MissionItem, ...]:
    corners = [(0, 0), (0, 1), (1, 1), (1, 0)][:n]
    return tuple(
        MissionItem(5001, frame=0, p1=float(n), x=LAT + a * 1e-3, y=LON + b * 1e-3)
        for a, b in corners
    )


def _mission() -> tuple[MissionItem, ...]:
    rel = 3  # MAV_FRAME_GLOBAL_RELATIVE_ALT, a plain int as an upload gives it
    return (
        MissionItem(22, rel, z=10.0),  # NAV_TAKEOFF
        MissionItem(16, rel, p4=math.nan, x=LAT + 1e-4, y=LON, z=12.5),  # yaw NaN: "unchanged"
        MissionItem(16, rel, x=LAT + 2e-4, y=LON + 1e-4, z=0.1 + 0.2, autocontinue=False),
        MissionItem(21, rel),  # NAV_LAND
    )


def _exact(items) -> list[tuple]:
    """Items as comparable tuples: NaN == NaN here, and each float compared bit for bit."""
    return [tuple(repr(float(v)) if isinstance(v, float) else int(v) for v in astuple(i))
            for i in items]  # fmt: skip


def test_the_plans_file_sits_beside_the_parameter_file(tmp_path):
    assert plans_file_for(tmp_path / "params.parm") == tmp_path / "params.parm.plans"
    assert plans_file_for(None) is None


def test_saved_plans_load_back_bit_for_bit_into_a_fresh_core(tmp_path):
    ap = Autopilot(ParameterStore())
    assert ap.replace_plan(MissionType.MISSION, _mission()).name == "ACCEPTED"
    assert ap.replace_plan(MissionType.FENCE, _fence()).name == "ACCEPTED"
    assert ap.replace_plan(
        MissionType.RALLY, (MissionItem(5100, 3, x=LAT, y=LON, z=30.0),)
    ).name == ("ACCEPTED")
    storage = PlanStorage(tmp_path / "p.parm.plans")
    storage.save(ap.plan)
    assert not [p for p in tmp_path.iterdir() if ".tmp" in p.name]  # the write was atomic

    fresh = Autopilot(ParameterStore())
    assert restore_plans(fresh, PlanStorage(storage.path)) == []
    for t in MissionType:
        assert _exact(fresh.plan(t).items) == _exact(ap.plan(t).items)
        assert fresh.plan(t).plan_id == ap.plan(t).plan_id
    assert math.isnan(fresh.plan(MissionType.MISSION).items[1].p4)


def test_no_file_means_no_plans_and_no_errors(tmp_path):
    ap = Autopilot(ParameterStore())
    assert restore_plans(ap, PlanStorage(tmp_path / "none.plans")) == []
    assert restore_plans(ap, PlanStorage(None)) == []
    assert all(not ap.plan(t).items for t in MissionType)


@pytest.mark.parametrize(
    ("text", "reason"),
    [
        ("{not json", "unreadable"),
        ('{"format": "something-else", "version": 1, "plans": {}}', "not a quadsitl-plans"),
        ('{"format": "quadsitl-plans", "version": 99, "plans": {}}', "version 99"),
        ('{"format": "quadsitl-plans", "version": 1}', "no 'plans'"),
        ("\xff\xfe", "unreadable"),
    ],
)
def test_a_broken_file_loads_nothing_and_says_why(tmp_path, text, reason):
    path = tmp_path / "p.plans"
    path.write_bytes(text.encode("latin-1"))
    ap = Autopilot(ParameterStore())
    errors = restore_plans(ap, PlanStorage(path))
    assert len(errors) == 1 and reason in errors[0] and str(path) in errors[0]
    assert all(not ap.plan(t).items for t in MissionType)


def test_a_bad_plan_is_left_out_and_the_others_load(tmp_path):
    ap = Autopilot(ParameterStore())
    ap.replace_plan(MissionType.MISSION, _mission())
    ap.replace_plan(MissionType.FENCE, _fence())
    storage = PlanStorage(tmp_path / "p.plans")
    storage.save(ap.plan)
    doc = json.loads(storage.path.read_text())
    doc["plans"]["rally"] = [{"command": "five thousand one hundred"}]  # wrong type
    doc["plans"]["fence"] = doc["plans"]["fence"][:3]  # a 4-vertex polygon with 3 vertices
    storage.path.write_text(json.dumps(doc))

    fresh = Autopilot(ParameterStore())
    errors = restore_plans(fresh, PlanStorage(storage.path))
    assert len(errors) == 2
    assert any("rally item 1: command must be an integer" in e for e in errors)
    assert any("stored fence refused" in e for e in errors)  # validated as an upload is
    assert _exact(fresh.plan(MissionType.MISSION).items) == _exact(
        ap.plan(MissionType.MISSION).items
    )
    assert not fresh.plan(MissionType.FENCE).items and not fresh.plan(MissionType.RALLY).items


def test_an_upload_through_the_protocol_is_stored_and_a_clear_empties_the_file(tmp_path):
    b = Bench()
    b.proto.storage = PlanStorage(tmp_path / "p.plans")
    acks = upload(b, 4)
    assert [a.type for a in acks] == [_M.MAV_MISSION_ACCEPTED]
    fresh = Autopilot(ParameterStore())
    assert restore_plans(fresh, PlanStorage(b.proto.storage.path)) == []
    assert fresh.plan(MissionType.MISSION).items == b.ap.plan(MissionType.MISSION).items
    assert fresh.plan(MissionType.MISSION).plan_id == b.ap.plan(MissionType.MISSION).plan_id
    assert len(fresh.plan(MissionType.MISSION).items) == 3

    b.rx(_M.MAVLink_mission_clear_all_message(1, 1, MissionType.MISSION))
    assert [a.type for a in b.take("MISSION_ACK")] == [_M.MAV_MISSION_ACCEPTED]
    doc = json.loads(b.proto.storage.path.read_text())
    assert doc["plans"]["mission"] == [] and b.proto.storage.saves == 2


def test_a_refused_upload_does_not_touch_the_stored_plans(tmp_path):
    b = Bench()
    b.proto.storage = PlanStorage(tmp_path / "p.plans")
    upload(b, 3)
    before = b.proto.storage.path.read_bytes()
    acks = upload(b, 3, cmd=9999)  # an unknown command: the upload fails
    assert acks and acks[-1].type != _M.MAV_MISSION_ACCEPTED
    assert b.proto.storage.path.read_bytes() == before and b.proto.storage.saves == 1


def test_a_failed_save_keeps_the_upload_and_warns_the_gcs(tmp_path):
    blocker = tmp_path / "a-file"
    blocker.write_text("not a folder")
    _check_failed_save(blocker / "p.plans")  # its folder cannot be made: OSError on save


def _check_failed_save(path):
    b = Bench()
    texts = []
    b.proto.storage = PlanStorage(path)
    b.proto._send_text = lambda severity, text: texts.append((severity, text))
    acks = upload(b, 3)
    assert [a.type for a in acks] == [_M.MAV_MISSION_ACCEPTED]  # the plan flies anyway
    assert len(b.ap.plan(MissionType.MISSION).items) == 2
    assert b.proto.save_errors == 1 and str(path) in b.proto.last_save_error
    assert texts == [(_M.MAV_SEVERITY_WARNING, "Plans not saved: storage failed")]
