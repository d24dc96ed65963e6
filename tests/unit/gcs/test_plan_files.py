"""QGC `.plan` and QGC WPL 110 `.waypoints`: reading the documented formats, round trips, errors."""

from __future__ import annotations

import json
import math

import pytest

from gcs.mission_plan import (
    CMD_CIRCLE_EXCLUSION,
    CMD_POLY_INCLUSION,
    CMD_RALLY,
    PlanError,
    PlanItem,
    PlanSet,
)
from gcs.plan_file import parse_plan, read_plan, render_plan
from gcs.waypoints_file import parse_waypoints, read_waypoints, render_waypoints

# The example of QGC's dev guide ("Plan File Format"), with a fence and rally points added in
# the documented layout (geoFence version 2 polygons/circles, rallyPoints version 2).
QGC_PLAN = {
    "fileType": "Plan",
    "geoFence": {
        "circles": [
            {"circle": {"center": [47.3975, 8.5455], "radius": 25.5}, "inclusion": False,
             "version": 1}
        ],
        "polygons": [
            {"inclusion": True, "polygon": [[47.399, 8.544], [47.399, 8.547], [47.396, 8.547],
                                            [47.396, 8.544]], "version": 1}
        ],
        "version": 2,
    },
    "groundStation": "QGroundControl",
    "mission": {
        "cruiseSpeed": 15,
        "firmwareType": 12,
        "globalPlanAltitudeMode": 1,
        "hoverSpeed": 5,
        "items": [
            {"AMSLAltAboveTerrain": None, "Altitude": 50, "AltitudeMode": 0, "autoContinue": True,
             "command": 22, "doJumpId": 1, "frame": 3,
             "params": [15, 0, 0, None, 47.3985099, 8.5451002, 50], "type": "SimpleItem"},
            {"autoContinue": True, "command": 16, "doJumpId": 2, "frame": 3,
             "params": [0, 0, 0, None, 47.3990, 8.5460, 40], "type": "SimpleItem"},
            {"autoContinue": True, "command": 20, "doJumpId": 3, "frame": 2,
             "params": [0, 0, 0, 0, 0, 0, 0], "type": "SimpleItem"},
        ],
        "plannedHomePosition": [47.3977419, 8.545594, 487.989],
        "vehicleType": 2,
        "version": 2,
    },
    "rallyPoints": {"points": [[47.3980, 8.5450, 30.0], [47.3970, 8.5460, 35.0]], "version": 2},
    "version": 1,
}  # fmt: skip

# MAVLink's documented example ("Mission Plain-Text File Format"), tab separated.
WPL_TEXT = (
    "QGC WPL 110\n"
    "0\t1\t0\t16\t0.149999999999999994\t0\t0\t0\t8.54800000000000004\t47.3759999999999977\t550\t1\n"
    "1\t0\t0\t16\t0.149999999999999994\t0\t0\t0\t8.54800000000000004\t47.3759999999999977\t550\t1\n"
    "2\t0\t0\t16\t0.149999999999999994\t0\t0\t0\t8.54800000000000004\t47.3759999999999977\t550\t1\n"
)


def test_qgc_plan_reads_mission_home_fence_and_rally_as_mavlink_items():
    plan = parse_plan(json.dumps(QGC_PLAN))
    assert plan.home == (47.3977419, 8.545594, 487.989)
    assert [i.command for i in plan.mission] == [22, 16, 20]
    takeoff = plan.mission[0]
    assert takeoff.frame == 3 and takeoff.param1 == 15 and math.isnan(takeoff.param4)
    assert (takeoff.x, takeoff.y, takeoff.z) == (47.3985099, 8.5451002, 50)
    # polygon: one vertex item each, param1 = vertex count; circle: param1 = radius
    assert [i.command for i in plan.fence] == [CMD_POLY_INCLUSION] * 4 + [CMD_CIRCLE_EXCLUSION]
    assert all(i.param1 == 4 for i in plan.fence[:4])
    assert plan.fence[4].param1 == 25.5 and (plan.fence[4].x, plan.fence[4].y) == (47.3975, 8.5455)
    assert [(r.command, r.z) for r in plan.rally] == [(CMD_RALLY, 30.0), (CMD_RALLY, 35.0)]


def test_plan_round_trip_keeps_every_item_and_writes_qgc_layout(tmp_path):
    plan = parse_plan(json.dumps(QGC_PLAN))
    text = render_plan(plan)
    doc = json.loads(text)
    assert doc["fileType"] == "Plan" and doc["version"] == 1
    assert doc["mission"]["version"] == 2 and doc["geoFence"]["version"] == 2
    assert doc["mission"]["items"][0]["params"][3] is None  # NaN is null, as QGC writes it
    assert (
        doc["geoFence"]["polygons"][0]["polygon"] == QGC_PLAN["geoFence"]["polygons"][0]["polygon"]
    )
    assert doc["geoFence"]["circles"][0]["inclusion"] is False
    assert doc["rallyPoints"]["points"] == QGC_PLAN["rallyPoints"]["points"]
    path = tmp_path / "again.plan"
    path.write_text(text)
    again = read_plan(path)
    assert again.home == plan.home
    for a, b in zip(
        plan.mission + plan.fence + plan.rally,
        again.mission + again.fence + again.rally,
        strict=True,
    ):
        assert a.same_as(b)


@pytest.mark.parametrize(
    ("mutate", "message"),
    [
        (lambda d: d.update(fileType="Mission"), "fileType"),
        (lambda d: d["mission"]["items"][0].pop("params"), "missing 'params'"),
        (lambda d: d["mission"]["items"][0].update(params=[1, 2, 3]), "7 values"),
        (lambda d: d["mission"]["items"].append({"type": "ComplexItem",
                                                 "complexItemType": "survey"}), "survey"),
        (lambda d: d["geoFence"]["polygons"][0].update(polygon=[[1, 2], [3, 4]]), "3 vertices"),
        (lambda d: d["geoFence"]["circles"][0]["circle"].update(radius=-1), "radius"),
        (lambda d: d["rallyPoints"]["points"].append([95.0, 8.0, 10.0]), "out of range"),
        (lambda d: d["mission"]["items"][1].update(command="16"), "integers"),
    ],
)  # fmt: skip
def test_malformed_plans_raise_one_line_plan_errors(mutate, message):
    doc = json.loads(json.dumps(QGC_PLAN))
    mutate(doc)
    with pytest.raises(PlanError, match=message) as err:
        parse_plan(json.dumps(doc), source="bad.plan")
    assert str(err.value).startswith("bad.plan: ") and "\n" not in str(err.value)


def test_not_json_and_missing_file_are_plan_errors(tmp_path):
    with pytest.raises(PlanError, match="not JSON"):
        parse_plan("{ nope")
    with pytest.raises(PlanError, match="no such file"):
        read_plan(tmp_path / "missing.plan")


def test_complex_item_expands_its_stored_simple_items():
    doc = json.loads(json.dumps(QGC_PLAN))
    stored = [dict(QGC_PLAN["mission"]["items"][1], doJumpId=9) for _ in range(3)]
    doc["mission"]["items"].insert(
        2, {"type": "ComplexItem", "complexItemType": "survey",
            "TransectStyleComplexItem": {"Items": stored}},
    )  # fmt: skip
    plan = parse_plan(json.dumps(doc))
    assert [i.command for i in plan.mission] == [22, 16, 16, 16, 16, 20]


def test_waypoints_reads_mavlinks_documented_example():
    plan = parse_waypoints(WPL_TEXT)
    assert plan.home == (8.548, 47.376, 550.0)
    assert len(plan.mission) == 2
    item = plan.mission[0]
    assert (item.command, item.frame, item.param1, item.z) == (16, 0, 0.15, 550.0)
    assert item.autocontinue


def test_waypoints_round_trip_with_spaces_and_nan(tmp_path):
    plan = PlanSet(
        mission=[
            PlanItem(22, 3, 0, 0, 0, math.nan, -35.3632621, 149.1652374, 10.0),
            PlanItem(16, 3, 2.5, 0, 0, 0, -35.36, 149.166, 12.5, autocontinue=False),
            PlanItem(20, 2),
        ],
        home=(-35.3632621, 149.1652374, 584.0),
    )
    text = render_waypoints(plan)
    assert text.startswith("QGC WPL 110\r\n0\t1\t0\t16\t")
    path = tmp_path / "m.waypoints"
    path.write_text(text.replace("\t", "  "))  # spaces are accepted too
    again = read_waypoints(path)
    assert again.home == plan.home
    assert all(a.same_as(b) for a, b in zip(plan.mission, again.mission, strict=True))
    assert math.isnan(again.mission[0].param4) and not again.mission[1].autocontinue


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("QGC WPL 120\n", "unsupported version"),
        ("hello\n", "not a waypoints file"),
        ("QGC WPL 110\n0\t1\t0\t16\t0\t0\t0\t0\t1\t2\t3\n", "12 fields"),
        ("QGC WPL 110\n0\t1\t0\t16\t0\t0\t0\t0\t1\t2\t3\t1\n2\t0\t3\t16\t0\t0\t0\t0\t1\t2\t3\t1\n",
         "out of sequence"),
        ("QGC WPL 110\n0\t1\t0\t16\t0\t0\t0\t0\tx\t2\t3\t1\n", "bad number"),
    ],
)  # fmt: skip
def test_malformed_waypoints_raise_plan_errors(text, message):
    with pytest.raises(PlanError, match=message):
        parse_waypoints(text)


def test_waypoints_cannot_hold_fence_or_rally():
    with pytest.raises(PlanError, match=r"use a \.plan"):
        render_waypoints(PlanSet(rally=[PlanItem(CMD_RALLY, 3, x=1, y=2, z=3)]))
