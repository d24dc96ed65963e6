"""QGC WPL 110 `.waypoints` files (the plain-text mission format of QGC and Mission Planner).

As documented by MAVLink ("File Formats"): first line `QGC WPL 110`, then one item a line, fields
separated by tabs:
`INDEX CURRENT_WP COORD_FRAME COMMAND PARAM1 PARAM2 PARAM3 PARAM4 X/LAT Y/LON Z/ALT AUTOCONTINUE`.
Line index 0 is the home position (Mission Planner and ArduPilot: seq 0 = home); the mission
items follow from index 1. The format carries no fence or rally points. Reading accepts spaces as
well as tabs and `nan` parameters; indices must count up from 0.
"""

from __future__ import annotations

import math
from pathlib import Path

from gcs.mission_plan import CMD_WAYPOINT, PlanError, PlanItem, PlanSet

HEADER = "QGC WPL 110"


def _f(text: str, where: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise PlanError(f"{where}: bad number {text!r}") from None


def _i(text: str, where: str) -> int:
    value = _f(text, where)
    if not value.is_integer():
        raise PlanError(f"{where}: expected an integer, got {text!r}")
    return int(value)


def parse_waypoints(text: str, *, source: str = "<waypoints>") -> PlanSet:
    """`.waypoints` text -> PlanSet (home from index 0, mission from index 1)."""
    lines = [ln for ln in text.splitlines() if ln.strip()]
    if not lines or not lines[0].strip().startswith("QGC WPL"):
        raise PlanError(f"{source}: not a waypoints file (first line must be '{HEADER}')")
    version = lines[0].split()[-1]
    if version != "110":
        raise PlanError(f"{source}: unsupported version QGC WPL {version} (expected 110)")
    plan = PlanSet()
    for n, line in enumerate(lines[1:], start=2):
        where = f"{source}:{n}"
        fields = line.split("\t") if "\t" in line else line.split()
        fields = [f.strip() for f in fields if f.strip() != ""]
        if len(fields) != 12:
            raise PlanError(f"{where}: expected 12 fields, got {len(fields)}")
        index = _i(fields[0], where)
        if index != n - 2:
            raise PlanError(f"{where}: index {index} out of sequence (expected {n - 2})")
        frame, command = _i(fields[2], where), _i(fields[3], where)
        p = [_f(v, where) for v in fields[4:11]]
        autocontinue = _i(fields[11], where) != 0
        if index == 0:
            if not all(math.isfinite(v) for v in p[4:7]):
                raise PlanError(f"{where}: home position must be finite")
            plan.home = (p[4], p[5], p[6])
            continue
        plan.mission.append(PlanItem(command, frame, *p, autocontinue=autocontinue))
    return plan


def read_waypoints(path: str | Path) -> PlanSet:
    """Read a `.waypoints` file; PlanError for a missing, unreadable or malformed file."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise PlanError(f"{p}: no such file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise PlanError(f"{p}: cannot read: {exc}") from None
    return parse_waypoints(text, source=str(p))


def _num(value: float, digits: int) -> str:
    return "nan" if math.isnan(value) else f"{value:.{digits}f}"


def render_waypoints(plan: PlanSet) -> str:
    """PlanSet -> `.waypoints` text (fence and rally are not representable: PlanError)."""
    if plan.fence or plan.rally:
        raise PlanError("a .waypoints file holds no fence or rally points; use a .plan file")
    lat, lon, alt = plan.home if plan.home is not None else (0.0, 0.0, 0.0)
    home = PlanItem(CMD_WAYPOINT, 0, 0, 0, 0, 0, lat, lon, alt)
    rows = [HEADER]
    for index, item in enumerate([home, *plan.mission]):
        fields = [
            str(index),
            "1" if index == 0 else "0",
            str(item.frame),
            str(item.command),
            *(_num(v, 8) for v in (item.param1, item.param2, item.param3, item.param4)),
            _num(item.x, 8),
            _num(item.y, 8),
            _num(item.z, 6),
            "1" if item.autocontinue else "0",
        ]
        rows.append("\t".join(fields))
    return "\r\n".join(rows) + "\r\n"


def write_waypoints(path: str | Path, plan: PlanSet) -> Path:
    """Write a `.waypoints` file."""
    p = Path(path)
    try:
        p.write_text(render_waypoints(plan), encoding="utf-8", newline="")
    except OSError as exc:
        raise PlanError(f"{p}: cannot write: {exc}") from None
    return p
