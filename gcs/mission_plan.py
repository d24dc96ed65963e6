"""Ground-side mission plans: mission, fence and rally items as files and the wire carry them.

`PlanItem` is one MAVLink plan item without its seq: MAV_CMD, MAV_FRAME, param1..4, and x/y/z
(latitude/longitude in degrees and altitude in metres in `frame` for global frames; metres for
local frames; raw param5/6/7 for MAV_FRAME_MISSION). NaN is a legal parameter ("unused").
`PlanSet` is what one file holds: the mission (seq 1..N — seq 0 is home on ArduPilot), the
planned home, fence items and rally items. Both file formats (`plan_file`, `waypoints_file`)
read to and write from it; `mission_client` sends and receives it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

_M = mavlink2
MISSION, FENCE, RALLY = (
    _M.MAV_MISSION_TYPE_MISSION,
    _M.MAV_MISSION_TYPE_FENCE,
    _M.MAV_MISSION_TYPE_RALLY,
)
TYPE_NAMES = {MISSION: "mission", FENCE: "fence", RALLY: "rally"}

#: frames whose x/y are latitude/longitude (sent as degE7 in MISSION_ITEM_INT)
GLOBAL_FRAMES = frozenset({0, 3, 5, 6, 10, 11})
#: frames whose x/y are metres (sent as metres * 1e4 in MISSION_ITEM_INT)
LOCAL_FRAMES = frozenset({1, 4, 7, 8, 9, 12, 13, 14, 20, 21, 22, 23})
FRAME_MISSION = _M.MAV_FRAME_MISSION  # x/y are raw param5/6

CMD_WAYPOINT = _M.MAV_CMD_NAV_WAYPOINT
CMD_POLY_INCLUSION = _M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION
CMD_POLY_EXCLUSION = _M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION
CMD_CIRCLE_INCLUSION = _M.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION
CMD_CIRCLE_EXCLUSION = _M.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION
CMD_FENCE_RETURN = _M.MAV_CMD_NAV_FENCE_RETURN_POINT
CMD_RALLY = _M.MAV_CMD_NAV_RALLY_POINT


class PlanError(ValueError):
    """A plan file or plan is malformed (the message says where and what)."""


@dataclass(frozen=True, slots=True)
class PlanItem:
    """One plan item (no seq). Units: see module doc."""

    command: int
    frame: int = _M.MAV_FRAME_GLOBAL_RELATIVE_ALT
    param1: float = 0.0
    param2: float = 0.0
    param3: float = 0.0
    param4: float = 0.0
    x: float = 0.0
    y: float = 0.0
    z: float = 0.0
    autocontinue: bool = True

    def params(self) -> tuple[float, float, float, float, float, float, float]:
        return (self.param1, self.param2, self.param3, self.param4, self.x, self.y, self.z)

    def same_as(self, other: PlanItem, *, tol_deg: float = 1.5e-7, tol: float = 1e-4) -> bool:
        """Equal up to the wire's resolution (degE7 for lat/lon, float32 for the rest)."""
        if (self.command, self.frame, self.autocontinue) != (
            other.command,
            other.frame,
            other.autocontinue,
        ):
            return False
        pairs = list(zip(self.params(), other.params(), strict=True))
        for i, (a, b) in enumerate(pairs):
            if math.isnan(a) and math.isnan(b):
                continue
            limit = tol_deg if i in (4, 5) and self.frame in GLOBAL_FRAMES else tol * max(1, abs(a))
            if not abs(a - b) <= limit:
                return False
        return True


Home = tuple[float, float, float]  # latitude deg, longitude deg, altitude m AMSL


@dataclass
class PlanSet:
    """The content of one plan file: mission (seq 1..N), planned home, fence, rally."""

    mission: list[PlanItem] = field(default_factory=list)
    home: Home | None = None
    fence: list[PlanItem] = field(default_factory=list)
    rally: list[PlanItem] = field(default_factory=list)

    def items_of(self, mission_type: int) -> list[PlanItem]:
        return {MISSION: self.mission, FENCE: self.fence, RALLY: self.rally}[mission_type]

    def home_item(self) -> PlanItem:
        """Seq 0 of an ArduPilot mission upload: home (the vehicle overwrites it anyway)."""
        lat, lon, alt = self.home if self.home is not None else (0.0, 0.0, 0.0)
        return PlanItem(CMD_WAYPOINT, _M.MAV_FRAME_GLOBAL, 0, 0, 0, 0, lat, lon, alt)


def check_fence(items: list[PlanItem]) -> None:
    """Polygon vertices come in runs of param1 (the vertex count) of one kind; PlanError if not."""
    i = 0
    while i < len(items):
        item = items[i]
        if item.command in (CMD_POLY_INCLUSION, CMD_POLY_EXCLUSION):
            n = item.param1
            if not (math.isfinite(n) and n >= 3 and float(n).is_integer()):
                raise PlanError(f"fence item {i}: polygon vertex count {n} (needs >= 3)")
            run = items[i : i + int(n)]
            if len(run) < n or any(v.command != item.command or v.param1 != n for v in run):
                raise PlanError(f"fence item {i}: polygon of {int(n)} vertices is incomplete")
            i += int(n)
        else:
            i += 1


# -- wire conversion (MISSION_ITEM_INT) ---------------------------------------------------------
def wire_xy(item: PlanItem) -> tuple[int, int]:
    """x/y as MISSION_ITEM_INT carries them for the item's frame."""
    if item.frame in GLOBAL_FRAMES:
        return _i32(item.x * 1e7), _i32(item.y * 1e7)
    if item.frame in LOCAL_FRAMES:
        return _i32(item.x * 1e4), _i32(item.y * 1e4)
    return _i32(item.x), _i32(item.y)


def _i32(value: float) -> int:
    if not math.isfinite(value):
        return 0  # MISSION_ITEM_INT cannot carry NaN in x/y: "unused" is 0 on the wire
    return max(-(2**31), min(2**31 - 1, int(round(value))))


def item_from_wire(msg: object) -> PlanItem:
    """MISSION_ITEM_INT (or legacy MISSION_ITEM) -> PlanItem."""
    frame = int(msg.frame)  # type: ignore[attr-defined]
    x, y = float(msg.x), float(msg.y)  # type: ignore[attr-defined]
    if msg.get_type() == "MISSION_ITEM_INT":  # type: ignore[attr-defined]
        if frame in GLOBAL_FRAMES:
            x, y = x * 1e-7, y * 1e-7
        elif frame in LOCAL_FRAMES:
            x, y = x * 1e-4, y * 1e-4
    return PlanItem(
        int(msg.command),  # type: ignore[attr-defined]
        frame,
        float(msg.param1),  # type: ignore[attr-defined]
        float(msg.param2),  # type: ignore[attr-defined]
        float(msg.param3),  # type: ignore[attr-defined]
        float(msg.param4),  # type: ignore[attr-defined]
        x,
        y,
        float(msg.z),  # type: ignore[attr-defined]
        bool(msg.autocontinue),  # type: ignore[attr-defined]
    )


def command_label(command: int) -> str:
    """MAV_CMD name without the prefix, for listings."""
    entry = _M.enums["MAV_CMD"].get(int(command))
    return entry.name.removeprefix("MAV_CMD_") if entry is not None else str(command)
