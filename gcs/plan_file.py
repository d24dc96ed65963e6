"""QGroundControl `.plan` files (JSON): mission items, geofence and rally points.

Follows QGC's documented plan format (dev guide, "Plan File Format"): top level `fileType`
"Plan", `version` 1, `groundStation`, `mission` (version 2: `items`, `plannedHomePosition`
[lat, lon, alt AMSL], `firmwareType`, `vehicleType`, `cruiseSpeed`, `hoverSpeed`,
`globalPlanAltitudeMode`), `geoFence` (version 2: `polygons` [{inclusion, polygon [[lat, lon]…],
version 1}], `circles` [{inclusion, circle {center [lat, lon], radius m}, version 1}], optional
`breachReturn` [lat, lon, alt]) and `rallyPoints` (version 2: `points` [[lat, lon, alt]…]).

A `SimpleItem` is one MAVLink item: `command`, `frame`, `params` (7 values, `null` = NaN),
`autoContinue`. A `ComplexItem` (survey, corridor scan, structure scan) is expanded from the
simple items QGC stores in it (`TransectStyleComplexItem.Items`); one without stored items
cannot be flown without QGC's generator and is refused with a clear error.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from gcs.mission_plan import (
    CMD_CIRCLE_EXCLUSION,
    CMD_CIRCLE_INCLUSION,
    CMD_FENCE_RETURN,
    CMD_POLY_EXCLUSION,
    CMD_POLY_INCLUSION,
    CMD_RALLY,
    PlanError,
    PlanItem,
    PlanSet,
    check_fence,
)

_M = mavlink2
FENCE_FRAME = _M.MAV_FRAME_GLOBAL
RALLY_FRAME = _M.MAV_FRAME_GLOBAL_RELATIVE_ALT
# QGC's AltitudeMode for an item's frame (Relative 1, Absolute 2, TerrainFrame 4)
_ALT_MODE = {0: 2, 5: 2, 3: 1, 6: 1, 10: 4, 11: 4}


def _num(value: Any, where: str) -> float:
    if value is None:
        return math.nan
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise PlanError(f"{where}: expected a number, got {value!r}")
    try:
        out = float(value)
    except OverflowError:
        out = math.inf
    if not math.isfinite(out):  # JSON's non-standard Infinity/NaN or a huge integer
        raise PlanError(f"{where}: expected a finite number, got {value!r:.40}")
    return out


def _json_num(value: float) -> float | int | None:
    if math.isnan(value):
        return None
    return int(value) if float(value).is_integer() and abs(value) < 2**53 else value


def _latlon(value: Any, where: str, n: int = 2) -> list[float]:
    if not isinstance(value, list) or len(value) < n:
        raise PlanError(f"{where}: expected [lat, lon{', alt' if n == 3 else ''}], got {value!r}")
    out = [_num(v, where) for v in value[:n]]
    if not (-90 <= out[0] <= 90 and -180 <= out[1] <= 180):
        raise PlanError(f"{where}: latitude/longitude out of range: {out[:2]}")
    return out


def _simple_item(obj: Any, where: str) -> PlanItem:
    if not isinstance(obj, dict):
        raise PlanError(f"{where}: expected an object")
    for key in ("command", "params"):
        if key not in obj:
            raise PlanError(f"{where}: missing {key!r}")
    params = obj["params"]
    if not isinstance(params, list) or len(params) != 7:
        raise PlanError(f"{where}: 'params' must be a list of 7 values")
    command = obj["command"]
    frame = obj.get("frame", _M.MAV_FRAME_GLOBAL_RELATIVE_ALT)
    if not isinstance(command, int) or not isinstance(frame, int):
        raise PlanError(f"{where}: 'command' and 'frame' must be integers")
    p = [_num(v, f"{where} params[{i}]") for i, v in enumerate(params)]
    return PlanItem(command, frame, *p, autocontinue=bool(obj.get("autoContinue", True)))


def _mission_items(items: Any) -> list[PlanItem]:
    if not isinstance(items, list):
        raise PlanError("mission.items must be a list")
    out: list[PlanItem] = []
    for i, obj in enumerate(items):
        where = f"mission.items[{i}]"
        kind = obj.get("type") if isinstance(obj, dict) else None
        if kind == "SimpleItem":
            out.append(_simple_item(obj, where))
        elif kind == "ComplexItem":
            name = obj.get("complexItemType", "?")
            stored = (obj.get("TransectStyleComplexItem") or {}).get("Items")
            if not isinstance(stored, list) or not stored:
                raise PlanError(
                    f"{where}: complex item {name!r} holds no generated items; "
                    "open the plan in QGroundControl and save it again"
                )
            out.extend(_simple_item(s, f"{where} ({name}) item {j}") for j, s in enumerate(stored))
        else:
            raise PlanError(f"{where}: unknown item type {kind!r}")
    return out


def _fence_items(fence: Any) -> list[PlanItem]:
    if fence is None:
        return []
    if not isinstance(fence, dict):
        raise PlanError("geoFence must be an object")
    for key in ("polygons", "circles"):
        if not isinstance(fence.get(key) or [], list):
            raise PlanError(f"geoFence.{key} must be a list")
    out: list[PlanItem] = []
    for i, poly in enumerate(fence.get("polygons") or []):
        where = f"geoFence.polygons[{i}]"
        if not isinstance(poly, dict) or not isinstance(poly.get("polygon"), list):
            raise PlanError(f"{where}: expected {{inclusion, polygon}}")
        vertices = [_latlon(v, f"{where} vertex {j}") for j, v in enumerate(poly["polygon"])]
        if len(vertices) < 3:
            raise PlanError(f"{where}: a polygon needs at least 3 vertices")
        cmd = CMD_POLY_INCLUSION if poly.get("inclusion", True) else CMD_POLY_EXCLUSION
        n = float(len(vertices))
        out.extend(PlanItem(cmd, FENCE_FRAME, n, 0, 0, 0, lat, lon, 0.0) for lat, lon in vertices)
    for i, circ in enumerate(fence.get("circles") or []):
        where = f"geoFence.circles[{i}]"
        c = circ.get("circle") if isinstance(circ, dict) else None
        if not isinstance(c, dict):
            raise PlanError(f"{where}: expected {{inclusion, circle {{center, radius}}}}")
        lat, lon = _latlon(c.get("center"), f"{where}.center")
        radius = _num(c.get("radius"), f"{where}.radius")
        if not radius > 0:
            raise PlanError(f"{where}: radius must be > 0 m, got {radius}")
        cmd = CMD_CIRCLE_INCLUSION if circ.get("inclusion", True) else CMD_CIRCLE_EXCLUSION
        out.append(PlanItem(cmd, FENCE_FRAME, radius, 0, 0, 0, lat, lon, 0.0))
    ret = fence.get("breachReturn")
    if ret:
        lat, lon, alt = _latlon(ret, "geoFence.breachReturn", 3)
        out.append(PlanItem(CMD_FENCE_RETURN, RALLY_FRAME, 0, 0, 0, 0, lat, lon, alt))
    return out


def _rally_items(rally: Any) -> list[PlanItem]:
    if rally is None:
        return []
    if not isinstance(rally, dict) or not isinstance(rally.get("points", []), list):
        raise PlanError("rallyPoints must be an object with a 'points' list")
    out = []
    for i, point in enumerate(rally.get("points") or []):
        lat, lon, alt = _latlon(point, f"rallyPoints.points[{i}]", 3)
        out.append(PlanItem(CMD_RALLY, RALLY_FRAME, 0, 0, 0, 0, lat, lon, alt))
    return out


def parse_plan(text: str, *, source: str = "<plan>") -> PlanSet:
    """A `.plan` document -> PlanSet; PlanError naming `source` and the bad field."""
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as exc:
        raise PlanError(f"{source}: not JSON: {exc}") from None
    try:
        if not isinstance(doc, dict) or doc.get("fileType") != "Plan":
            raise PlanError('not a QGroundControl plan (fileType must be "Plan")')
        if doc.get("version", 1) != 1:
            raise PlanError(f"unsupported plan version {doc.get('version')!r} (expected 1)")
        mission = doc.get("mission") or {}
        if not isinstance(mission, dict):
            raise PlanError("mission must be an object")
        home = mission.get("plannedHomePosition")
        plan = PlanSet(
            mission=_mission_items(mission.get("items", [])),
            home=tuple(_latlon(home, "mission.plannedHomePosition", 3)) if home else None,  # type: ignore[arg-type]
            fence=_fence_items(doc.get("geoFence")),
            rally=_rally_items(doc.get("rallyPoints")),
        )
        check_fence(plan.fence)
    except PlanError as exc:
        raise PlanError(f"{source}: {exc}") from None
    return plan


def read_plan(path: str | Path) -> PlanSet:
    """Read a `.plan` file; PlanError for a missing, unreadable or malformed file."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise PlanError(f"{p}: no such file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise PlanError(f"{p}: cannot read: {exc}") from None
    return parse_plan(text, source=str(p))


def _item_json(item: PlanItem, seq: int) -> dict[str, Any]:
    alt_mode = _ALT_MODE.get(item.frame)
    obj: dict[str, Any] = {
        "autoContinue": item.autocontinue,
        "command": item.command,
        "doJumpId": seq,
        "frame": item.frame,
        "params": [_json_num(v) for v in item.params()],
        "type": "SimpleItem",
    }
    if alt_mode is not None:
        obj.update(
            {"AMSLAltAboveTerrain": None, "Altitude": _json_num(item.z), "AltitudeMode": alt_mode}
        )
    return obj


def _fence_json(items: list[PlanItem]) -> dict[str, Any]:
    polygons, circles, ret = [], [], None
    i = 0
    while i < len(items):
        item = items[i]
        if item.command in (CMD_POLY_INCLUSION, CMD_POLY_EXCLUSION):
            n = int(item.param1)
            polygons.append(
                {
                    "inclusion": item.command == CMD_POLY_INCLUSION,
                    "polygon": [[v.x, v.y] for v in items[i : i + n]],
                    "version": 1,
                }
            )
            i += n
            continue
        if item.command in (CMD_CIRCLE_INCLUSION, CMD_CIRCLE_EXCLUSION):
            circles.append(
                {
                    "circle": {"center": [item.x, item.y], "radius": _json_num(item.param1)},
                    "inclusion": item.command == CMD_CIRCLE_INCLUSION,
                    "version": 1,
                }
            )
        elif item.command == CMD_FENCE_RETURN:
            ret = [_json_num(v) for v in (item.x, item.y, item.z)]
        i += 1
    out: dict[str, Any] = {"circles": circles, "polygons": polygons, "version": 2}
    if ret is not None:
        out["breachReturn"] = ret
    return out


def render_plan(plan: PlanSet) -> str:
    """PlanSet -> `.plan` JSON text (QGC's layout, keys sorted as QGC writes them)."""
    check_fence(plan.fence)
    for item in plan.rally:
        if item.command != CMD_RALLY:
            raise PlanError(f"rally items must be NAV_RALLY_POINT, got command {item.command}")
    doc = {
        "fileType": "Plan",
        "geoFence": _fence_json(plan.fence),
        "groundStation": "QGroundControl",
        "mission": {
            "cruiseSpeed": 15,
            "firmwareType": _M.MAV_AUTOPILOT_ARDUPILOTMEGA,
            "globalPlanAltitudeMode": 1,
            "hoverSpeed": 5,
            "items": [_item_json(it, i + 1) for i, it in enumerate(plan.mission)],
            "plannedHomePosition": (
                [_json_num(v) for v in plan.home] if plan.home is not None else [0, 0, 0]
            ),
            "vehicleType": _M.MAV_TYPE_QUADROTOR,
            "version": 2,
        },
        "rallyPoints": {
            "points": [[_json_num(v) for v in (r.x, r.y, r.z)] for r in plan.rally],
            "version": 2,
        },
        "version": 1,
    }
    return json.dumps(doc, indent=4, allow_nan=False) + "\n"


def write_plan(path: str | Path, plan: PlanSet) -> Path:
    """Write a `.plan` file (replaces an existing one: callers decide about overwriting)."""
    p = Path(path)
    try:
        p.write_text(render_plan(plan), encoding="utf-8")
    except OSError as exc:
        raise PlanError(f"{p}: cannot write: {exc}") from None
    return p
