"""The vehicle's stored plans (mission, fence, rally) on disk: they survive a reboot and a restart.

ArduPilot keeps its mission, geofence and rally points in its storage (EEPROM; SITL's
`eeprom.bin`), so a plan uploaded once is still there after MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN or
a power cycle, and a ground station downloads it again on connect. quadsitl keeps them in one
JSON file beside the parameter file (`<params>.plans`, as the signing key is `<params>.signing`),
written atomically after every accepted upload or clear (`MissionProtocol`), and loaded when the
core is built (`fcu.app.assemble`: at boot and at each reboot). Every loaded plan is validated
again exactly as an upload is (`Autopilot.replace_plan`), so a hand-edited or stale file can
never put a plan into the core that an upload could not; whatever is refused is reported and
left out, and the rest loads. Deleting the file wipes the plans (ArduPilot SITL's `-w`).

File layout (version 1): `{"format": "quadsitl-plans", "version": 1, "plans": {"mission": [item,
...], "fence": [...], "rally": [...]}}`, each item the fields of `MissionItem` by name (mission
items are seq 1..N: home, seq 0, is not stored; it is the vehicle's home). Floats are written
with `repr`, so they read back bit for bit.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, fields
from pathlib import Path
from typing import Any

from fcu.core.mission import MissionItem, MissionResult, MissionType
from fcu.core.params import write_atomically

FORMAT = "quadsitl-plans"
VERSION = 1
_KEYS = {MissionType.MISSION: "mission", MissionType.FENCE: "fence", MissionType.RALLY: "rally"}
_ITEM_FIELDS = tuple(f.name for f in fields(MissionItem))
_FLOAT_FIELDS = frozenset({"p1", "p2", "p3", "p4", "x", "y", "z"})


def plans_file_for(params_path: str | Path | None) -> Path | None:
    """Where a vehicle's plans live: beside its parameter file (`<params>.plans`); None without."""
    if params_path is None:
        return None
    p = Path(params_path)
    return p.with_name(p.name + ".plans")


def _json_float(value: float) -> float | str:
    """JSON has no NaN or infinity (MAVLink uses NaN for "unchanged" in some params)."""
    return value if math.isfinite(value) else repr(value)


def _item_json(item: MissionItem) -> dict[str, Any]:
    out = asdict(item)
    for name in _FLOAT_FIELDS:
        out[name] = _json_float(out[name])
    return out


def _item_from_json(obj: Any, where: str) -> MissionItem:
    if not isinstance(obj, dict):
        raise ValueError(f"{where}: an item must be an object, not {type(obj).__name__}")
    unknown = set(obj) - set(_ITEM_FIELDS)
    if unknown:
        raise ValueError(f"{where}: unknown field(s) {sorted(unknown)}")
    values: dict[str, Any] = {}
    for name, value in obj.items():
        if name in _FLOAT_FIELDS:
            if isinstance(value, str) and value in ("nan", "inf", "-inf"):
                value = float(value)
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise ValueError(f"{where}: {name} must be a number")
            values[name] = float(value)
        elif name == "autocontinue":
            if not isinstance(value, bool):
                raise ValueError(f"{where}: autocontinue must be true or false")
            values[name] = value
        else:  # command, frame
            if isinstance(value, bool) or not isinstance(value, int):
                raise ValueError(f"{where}: {name} must be an integer")
            values[name] = value
    if "command" not in values:
        raise ValueError(f"{where}: no command")
    return MissionItem(**values)


class PlanStorage:
    """Reads and writes one vehicle's plans file. A missing file means no stored plans."""

    def __init__(self, path: Path | None) -> None:
        self.path = path
        self.load_errors: list[str] = []
        self.saves = 0

    def load(self) -> dict[MissionType, tuple[MissionItem, ...]]:
        """The plans in the file, by type ({} if none). Unreadable parts go to `load_errors`."""
        self.load_errors = []
        if self.path is None or not self.path.exists():
            return {}
        try:
            data = json.loads(self.path.read_text(encoding="utf-8"))
        except (OSError, ValueError, UnicodeDecodeError) as exc:
            self.load_errors.append(f"plans file {self.path} unreadable, no plans loaded: {exc}")
            return {}
        if not isinstance(data, dict) or data.get("format") != FORMAT:
            self.load_errors.append(f"plans file {self.path}: not a {FORMAT} file, ignored")
            return {}
        if data.get("version") != VERSION:
            self.load_errors.append(
                f"plans file {self.path}: version {data.get('version')!r} not understood "
                f"(this fcu reads version {VERSION}), ignored"
            )
            return {}
        plans = data.get("plans")
        if not isinstance(plans, dict):
            self.load_errors.append(f"plans file {self.path}: no 'plans' object, ignored")
            return {}
        out: dict[MissionType, tuple[MissionItem, ...]] = {}
        for mission_type, key in _KEYS.items():
            raw = plans.get(key, [])
            if not isinstance(raw, list):
                self.load_errors.append(f"plans file {self.path}: {key} is not a list, skipped")
                continue
            try:
                out[mission_type] = tuple(
                    _item_from_json(obj, f"{key} item {i + 1}") for i, obj in enumerate(raw)
                )
            except (TypeError, ValueError) as exc:
                self.load_errors.append(f"plans file {self.path}: {exc}; {key} not loaded")
        return out

    def save(self, plan_of) -> None:
        """Write every plan (`plan_of(MissionType) -> Plan`) atomically. OSError on failure."""
        if self.path is None:
            return
        doc = {
            "format": FORMAT,
            "version": VERSION,
            "plans": {key: [_item_json(i) for i in plan_of(t).items] for t, key in _KEYS.items()},
        }
        write_atomically(self.path, json.dumps(doc, indent=1) + "\n")
        self.saves += 1


def restore_plans(autopilot, storage: PlanStorage) -> list[str]:
    """Put the stored plans into a freshly built core, each validated as an upload is.

    Returns every reason something was not loaded (also the file's own `load_errors`).
    """
    errors = []
    for mission_type, items in storage.load().items():
        if not items:
            continue
        result = autopilot.replace_plan(mission_type, items)
        if result is not MissionResult.ACCEPTED:
            errors.append(
                f"plans file {storage.path}: stored {_KEYS[mission_type]} refused "
                f"({MissionResult(result).name}), not loaded"
            )
    return storage.load_errors + errors
