"""Mission, fence and rally plans: items, validation and storage (ArduPilot AP_Mission rules).

Pure data, no MAVLink: the link layer converts MISSION_ITEM(_INT) to `MissionItem` (latitude
and longitude in degrees, altitude in metres in the item's frame) and back. Numbers that appear
on the wire (commands, frames, results) mirror MAVLink's enums so they pass through unchanged.

Like ArduPilot, the MISSION plan's seq 0 is home: it is not stored here (`Plan.items` holds seq
1..N and the link answers seq 0 with the current home). FENCE and RALLY plans start at seq 0.
An upload is validated item by item (`check_item`) and as a whole when complete (`check_plan`:
fence polygons have consistent vertex counts, DO_JUMP targets exist); a rejected plan leaves the
stored one untouched.
"""

from __future__ import annotations

import math
import zlib
from collections.abc import Sequence
from dataclasses import dataclass
from enum import IntEnum


class MissionType(IntEnum):
    """MAV_MISSION_TYPE."""

    MISSION = 0
    FENCE = 1
    RALLY = 2


class Cmd(IntEnum):
    """MAV_CMD numbers of the items this vehicle stores (subset of MAVLink's enum)."""

    NAV_WAYPOINT = 16
    NAV_LOITER_UNLIM = 17
    NAV_LOITER_TURNS = 18
    NAV_LOITER_TIME = 19
    NAV_RETURN_TO_LAUNCH = 20
    NAV_LAND = 21
    NAV_TAKEOFF = 22
    NAV_SPLINE_WAYPOINT = 82
    NAV_DELAY = 93
    CONDITION_DELAY = 112
    CONDITION_DISTANCE = 114
    CONDITION_YAW = 115
    DO_SET_MODE = 176
    DO_JUMP = 177
    DO_CHANGE_SPEED = 178
    DO_SET_HOME = 179
    DO_SET_RELAY = 181
    DO_SET_SERVO = 183
    DO_LAND_START = 189
    DO_SET_ROI_LOCATION = 195
    DO_SET_ROI_NONE = 197
    DO_SET_ROI = 201
    DO_DIGICAM_CONTROL = 203
    DO_MOUNT_CONTROL = 205
    DO_SET_CAM_TRIGG_DIST = 206
    DO_GRIPPER = 211
    DO_SET_RESUME_REPEAT_DIST = 215
    DO_AUX_FUNCTION = 218
    DO_GIMBAL_MANAGER_PITCHYAW = 1000
    IMAGE_START_CAPTURE = 2000
    IMAGE_STOP_CAPTURE = 2001
    VIDEO_START_CAPTURE = 2500
    VIDEO_STOP_CAPTURE = 2501
    NAV_FENCE_RETURN_POINT = 5000
    NAV_FENCE_POLYGON_VERTEX_INCLUSION = 5001
    NAV_FENCE_POLYGON_VERTEX_EXCLUSION = 5002
    NAV_FENCE_CIRCLE_INCLUSION = 5003
    NAV_FENCE_CIRCLE_EXCLUSION = 5004
    NAV_RALLY_POINT = 5100


class Frame(IntEnum):
    """MAV_FRAME numbers used by mission items."""

    GLOBAL = 0
    LOCAL_NED = 1
    MISSION = 2
    GLOBAL_RELATIVE_ALT = 3
    LOCAL_ENU = 4
    GLOBAL_INT = 5
    GLOBAL_RELATIVE_ALT_INT = 6
    LOCAL_OFFSET_NED = 7
    BODY_NED = 8
    BODY_OFFSET_NED = 9
    GLOBAL_TERRAIN_ALT = 10
    GLOBAL_TERRAIN_ALT_INT = 11


class MissionResult(IntEnum):
    """MAV_MISSION_RESULT: the `type` of MISSION_ACK."""

    ACCEPTED = 0
    ERROR = 1
    UNSUPPORTED_FRAME = 2
    UNSUPPORTED = 3
    NO_SPACE = 4
    INVALID = 5
    INVALID_PARAM1 = 6
    INVALID_PARAM2 = 7
    INVALID_PARAM3 = 8
    INVALID_PARAM4 = 9
    INVALID_PARAM5_X = 10
    INVALID_PARAM6_Y = 11
    INVALID_PARAM7 = 12
    INVALID_SEQUENCE = 13
    DENIED = 14
    OPERATION_CANCELLED = 15


#: Items per plan (ArduPilot SITL holds ~700 mission items; FENCE_TOTAL / RALLY_TOTAL limits).
CAPACITY: dict[MissionType, int] = {
    MissionType.MISSION: 700,
    MissionType.FENCE: 100,
    MissionType.RALLY: 20,
}

GLOBAL_FRAMES = frozenset(
    {Frame.GLOBAL, Frame.GLOBAL_RELATIVE_ALT, Frame.GLOBAL_INT, Frame.GLOBAL_RELATIVE_ALT_INT}
)
RELATIVE_FRAMES = frozenset({Frame.GLOBAL_RELATIVE_ALT, Frame.GLOBAL_RELATIVE_ALT_INT})
TERRAIN_FRAMES = frozenset({Frame.GLOBAL_TERRAIN_ALT, Frame.GLOBAL_TERRAIN_ALT_INT})

#: Navigation commands: each is a leg; the do/condition commands after it run once it completes.
NAV_COMMANDS = frozenset(
    {
        Cmd.NAV_WAYPOINT, Cmd.NAV_LOITER_UNLIM, Cmd.NAV_LOITER_TURNS, Cmd.NAV_LOITER_TIME,
        Cmd.NAV_RETURN_TO_LAUNCH, Cmd.NAV_LAND, Cmd.NAV_TAKEOFF, Cmd.NAV_SPLINE_WAYPOINT,
        Cmd.NAV_DELAY,
    }
)  # fmt: skip
#: Nav commands whose x/y/z are a location.
POSITIONAL = frozenset(
    {
        Cmd.NAV_WAYPOINT, Cmd.NAV_LOITER_UNLIM, Cmd.NAV_LOITER_TURNS, Cmd.NAV_LOITER_TIME,
        Cmd.NAV_LAND, Cmd.NAV_TAKEOFF, Cmd.NAV_SPLINE_WAYPOINT,
    }
)  # fmt: skip
FENCE_COMMANDS = frozenset(
    {
        Cmd.NAV_FENCE_RETURN_POINT, Cmd.NAV_FENCE_POLYGON_VERTEX_INCLUSION,
        Cmd.NAV_FENCE_POLYGON_VERTEX_EXCLUSION, Cmd.NAV_FENCE_CIRCLE_INCLUSION,
        Cmd.NAV_FENCE_CIRCLE_EXCLUSION,
    }
)  # fmt: skip
POLYGON_COMMANDS = frozenset(
    {Cmd.NAV_FENCE_POLYGON_VERTEX_INCLUSION, Cmd.NAV_FENCE_POLYGON_VERTEX_EXCLUSION}
)
CIRCLE_COMMANDS = frozenset({Cmd.NAV_FENCE_CIRCLE_INCLUSION, Cmd.NAV_FENCE_CIRCLE_EXCLUSION})
MISSION_COMMANDS = frozenset(c for c in Cmd if c < 5000)
_KNOWN = frozenset(int(c) for c in Cmd)


@dataclass(frozen=True, slots=True)
class MissionItem:
    """One plan item, independent of its seq.

    x/y: latitude/longitude in degrees for global frames (metres for local ones), z: altitude in
    metres in `frame` (AMSL for GLOBAL, above home for *_RELATIVE_ALT). p1..p4 as MAVLink
    defines them for `command`.
    """

    command: int
    frame: int = Frame.GLOBAL_RELATIVE_ALT
    p1: float = 0.0
    p2: float = 0.0
    p3: float = 0.0
    p4: float = 0.0
    x: float = 0.0
    y: float = 0.0
    z: float = 0.0
    autocontinue: bool = True

    @property
    def is_nav(self) -> bool:
        return self.command in NAV_COMMANDS


@dataclass(frozen=True, slots=True)
class Plan:
    """A stored plan of one type; `items` for MISSION are seq 1..N (seq 0 is home)."""

    mission_type: MissionType
    items: tuple[MissionItem, ...] = ()

    @property
    def wire_count(self) -> int:
        """MISSION_COUNT.count: MISSION includes the home item at seq 0 (always >= 1)."""
        return len(self.items) + (1 if self.mission_type is MissionType.MISSION else 0)

    @property
    def plan_id(self) -> int:
        """A 32-bit id of the content (MISSION_CURRENT / MISSION_ACK opaque_id style)."""
        data = repr((int(self.mission_type), self.items)).encode()
        return zlib.crc32(data)


def _finite(*values: float) -> bool:
    return all(isinstance(v, int | float) and math.isfinite(v) for v in values)


def check_item(mission_type: MissionType, item: MissionItem) -> MissionResult:
    """One item on its own: known command for the plan type, usable frame, sane numbers."""
    if not isinstance(item, MissionItem):
        return MissionResult.ERROR
    cmd = item.command
    if cmd not in _KNOWN:
        return MissionResult.UNSUPPORTED
    if mission_type is MissionType.MISSION and cmd not in MISSION_COMMANDS:
        return MissionResult.UNSUPPORTED
    if mission_type is MissionType.FENCE and cmd not in FENCE_COMMANDS:
        return MissionResult.UNSUPPORTED
    if mission_type is MissionType.RALLY and cmd != Cmd.NAV_RALLY_POINT:
        return MissionResult.UNSUPPORTED
    positional = (
        cmd in POSITIONAL
        or mission_type is not MissionType.MISSION
        or cmd in (Cmd.DO_SET_HOME, Cmd.DO_SET_ROI_LOCATION)
    )
    if positional and not (cmd == Cmd.DO_SET_HOME and item.p1 == 1.0):
        # MAV_FRAME_MISSION is what QGC sends for items whose location is unused
        unused_location = item.frame == Frame.MISSION and cmd == Cmd.NAV_RETURN_TO_LAUNCH
        if (
            item.frame in TERRAIN_FRAMES or item.frame not in GLOBAL_FRAMES
        ) and not unused_location:
            return MissionResult.UNSUPPORTED_FRAME
        if not _finite(item.x) or not -90.0 <= item.x <= 90.0:
            return MissionResult.INVALID_PARAM5_X
        if not _finite(item.y) or not -180.0 <= item.y <= 180.0:
            return MissionResult.INVALID_PARAM6_Y
        if not _finite(item.z) or abs(item.z) > 100_000.0:
            return MissionResult.INVALID_PARAM7
    timed = (Cmd.NAV_WAYPOINT, Cmd.NAV_LOITER_TIME, Cmd.NAV_DELAY, Cmd.CONDITION_DELAY)
    lowest = -1.0 if cmd == Cmd.NAV_DELAY else 0.0
    if cmd in timed and (not _finite(item.p1) or item.p1 < lowest):
        return MissionResult.INVALID_PARAM1
    if cmd == Cmd.DO_JUMP:
        if not _finite(item.p1, item.p2) or item.p1 < 0 or not float(item.p1).is_integer():
            return MissionResult.INVALID_PARAM1
        if item.p2 < -1 or not float(item.p2).is_integer():
            return MissionResult.INVALID_PARAM2
    if cmd == Cmd.DO_CHANGE_SPEED:
        if not _finite(item.p1) or item.p1 not in (0.0, 1.0, 2.0, 3.0):
            return MissionResult.INVALID_PARAM1
        if not _finite(item.p2) or item.p2 > 100.0:
            return MissionResult.INVALID_PARAM2
    if cmd == Cmd.CONDITION_YAW:
        if not _finite(item.p1, item.p2, item.p3, item.p4):
            return MissionResult.INVALID_PARAM1
        if item.p4 not in (0.0, 1.0):
            return MissionResult.INVALID_PARAM4
    if cmd in POLYGON_COMMANDS and (not _finite(item.p1) or item.p1 < 3 or item.p1 > 100):
        return MissionResult.INVALID_PARAM1
    if cmd in CIRCLE_COMMANDS and (not _finite(item.p1) or item.p1 <= 0.0):
        return MissionResult.INVALID_PARAM1
    return MissionResult.ACCEPTED


def check_plan(mission_type: MissionType, items: Sequence[MissionItem]) -> MissionResult:
    """A complete upload: capacity, every item, and the rules that span items."""
    if len(items) > CAPACITY[mission_type]:
        return MissionResult.NO_SPACE
    for item in items:
        result = check_item(mission_type, item)
        if result is not MissionResult.ACCEPTED:
            return result
    if mission_type is MissionType.MISSION:
        n_wire = len(items) + 1
        for item in items:
            if item.command == Cmd.DO_JUMP and not 1 <= int(item.p1) < n_wire:
                return MissionResult.INVALID_PARAM1
    elif mission_type is MissionType.FENCE:
        i = 0
        returns = 0
        while i < len(items):
            item = items[i]
            if item.command in POLYGON_COMMANDS:
                count = int(item.p1)
                run = items[i : i + count]
                if len(run) != count or any(
                    r.command != item.command or int(r.p1) != count for r in run
                ):
                    return MissionResult.INVALID_PARAM1
                i += count
                continue
            if item.command == Cmd.NAV_FENCE_RETURN_POINT:
                returns += 1
                if returns > 1:
                    return MissionResult.INVALID
            i += 1
    return MissionResult.ACCEPTED


class PlanStore:
    """The three stored plans; replaced whole, never edited in place (uploads are atomic)."""

    def __init__(self) -> None:
        self._plans = {t: Plan(t) for t in MissionType}
        self.revision = {t: 0 for t in MissionType}
        self.serial = 0  # replacements of any plan: one int to compare per cycle

    def get(self, mission_type: MissionType) -> Plan:
        return self._plans[MissionType(mission_type)]

    def replace(self, mission_type: MissionType, items: Sequence[MissionItem]) -> MissionResult:
        """Validate and store `items` (MISSION: seq 1..N, without home)."""
        try:
            mission_type = MissionType(mission_type)
        except ValueError:
            return MissionResult.UNSUPPORTED
        items = tuple(items)
        result = check_plan(mission_type, items)
        if result is MissionResult.ACCEPTED:
            self._plans[mission_type] = Plan(mission_type, items)
            self.revision[mission_type] += 1
            self.serial += 1
        return result

    def clear(self, mission_type: MissionType) -> None:
        self.replace(mission_type, ())
