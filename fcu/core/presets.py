"""Parameter presets shipped in `fcu/presets/*.parm` (ArduPilot .parm format) and their loader."""

from __future__ import annotations

from pathlib import Path

from fcu.core.params import ParamError, ParameterStore, read_param_file

PRESET_DIR = Path(__file__).resolve().parent.parent / "presets"


def list_presets() -> list[str]:
    """Names of the shipped presets (file stems)."""
    return sorted(p.stem for p in PRESET_DIR.glob("*.parm"))


def preset_path(name: str) -> Path:
    """Path of a shipped preset; unknown name -> ParamError listing the known ones."""
    path = PRESET_DIR / f"{name}.parm"
    if not path.is_file():
        raise ParamError(f"unknown preset {name!r}; known: {', '.join(list_presets())}")
    return path


def apply_preset(store: ParameterStore, name_or_path: str | Path) -> list[str]:
    """Apply a preset (shipped name or a .parm path) to `store`; returns refused entries."""
    path = Path(name_or_path)
    if not path.suffix:
        path = preset_path(str(name_or_path))
    return store.set_many(read_param_file(path))
