"""Plan validation and storage: per-item checks, whole-plan rules, atomic replacement."""

import math

from fcu.core.mission import (
    CAPACITY,
    Cmd,
    Frame,
    MissionItem,
    MissionResult,
    MissionType,
    PlanStore,
    check_item,
    check_plan,
)

LAT, LON = -35.363261, 149.165230


def wp(**kw):
    return MissionItem(Cmd.NAV_WAYPOINT, Frame.GLOBAL_RELATIVE_ALT, x=LAT, y=LON, z=10.0, **kw)


def test_waypoint_in_relative_frame_is_accepted_and_terrain_or_local_frames_are_not():
    assert check_item(MissionType.MISSION, wp()) is MissionResult.ACCEPTED
    for frame in (Frame.GLOBAL_TERRAIN_ALT, Frame.LOCAL_NED, Frame.MISSION):
        item = MissionItem(Cmd.NAV_WAYPOINT, frame, x=LAT, y=LON, z=10.0)
        assert check_item(MissionType.MISSION, item) is MissionResult.UNSUPPORTED_FRAME


def test_bad_numbers_name_the_parameter_that_is_wrong():
    m = MissionType.MISSION
    assert check_item(m, MissionItem(16, 3, x=91.0, y=LON)) is MissionResult.INVALID_PARAM5_X
    assert check_item(m, MissionItem(16, 3, x=LAT, y=math.nan)) is MissionResult.INVALID_PARAM6_Y
    assert check_item(m, MissionItem(16, 3, x=LAT, y=LON, z=math.inf)) is (
        MissionResult.INVALID_PARAM7
    )
    assert check_item(m, wp(p1=-1.0)) is MissionResult.INVALID_PARAM1  # negative hold time
    assert check_item(m, MissionItem(Cmd.DO_CHANGE_SPEED, 2, p1=7.0, p2=5.0)) is (
        MissionResult.INVALID_PARAM1
    )


def test_unknown_commands_and_commands_of_another_plan_type_are_unsupported():
    assert check_item(MissionType.MISSION, MissionItem(31337)) is MissionResult.UNSUPPORTED
    rally = MissionItem(Cmd.NAV_RALLY_POINT, 3, x=LAT, y=LON, z=20.0)
    assert check_item(MissionType.MISSION, rally) is MissionResult.UNSUPPORTED
    assert check_item(MissionType.RALLY, rally) is MissionResult.ACCEPTED
    assert check_item(MissionType.FENCE, wp()) is MissionResult.UNSUPPORTED


def test_plan_over_capacity_is_no_space():
    items = [wp()] * (CAPACITY[MissionType.MISSION] + 1)
    assert check_plan(MissionType.MISSION, items) is MissionResult.NO_SPACE
    assert check_plan(MissionType.MISSION, items[:-1]) is MissionResult.ACCEPTED


def test_do_jump_target_must_exist():
    jump = MissionItem(Cmd.DO_JUMP, Frame.MISSION, p1=5.0, p2=1.0)
    assert check_plan(MissionType.MISSION, [wp(), wp(), jump]) is MissionResult.INVALID_PARAM1
    ok = MissionItem(Cmd.DO_JUMP, Frame.MISSION, p1=1.0, p2=-1.0)
    assert check_plan(MissionType.MISSION, [wp(), wp(), ok]) is MissionResult.ACCEPTED


def vertex(n, lat, lon, cmd=Cmd.NAV_FENCE_POLYGON_VERTEX_INCLUSION):
    return MissionItem(cmd, Frame.GLOBAL, p1=float(n), x=lat, y=lon)


def test_fence_polygon_vertex_counts_must_match_their_run():
    square = [
        vertex(4, LAT + a, LON + b) for a, b in ((0, 0), (0.001, 0), (0.001, 0.001), (0, 0.001))
    ]
    assert check_plan(MissionType.FENCE, square) is MissionResult.ACCEPTED
    assert check_plan(MissionType.FENCE, square[:3]) is MissionResult.INVALID_PARAM1
    mixed = [*square[:2], vertex(3, LAT, LON), square[3]]
    assert check_plan(MissionType.FENCE, mixed) is MissionResult.INVALID_PARAM1
    assert check_item(MissionType.FENCE, vertex(2, LAT, LON)) is MissionResult.INVALID_PARAM1


def test_rejected_plan_keeps_the_stored_one():
    store = PlanStore()
    assert store.replace(MissionType.MISSION, [wp(), wp()]) is MissionResult.ACCEPTED
    before = store.get(MissionType.MISSION)
    bad = [wp(), MissionItem(16, 3, x=95.0, y=LON)]
    assert store.replace(MissionType.MISSION, bad) is MissionResult.INVALID_PARAM5_X
    assert store.get(MissionType.MISSION) == before
    assert before.wire_count == 3  # home + 2
    assert store.get(MissionType.FENCE).wire_count == 0
    store.clear(MissionType.MISSION)
    assert store.get(MissionType.MISSION).items == ()
