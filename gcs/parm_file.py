"""ArduPilot `.parm` parameter files: read and write, as Mission Planner and MAVProxy do.

One parameter a line, `NAME,VALUE` (Mission Planner) or `NAME VALUE` / `NAME<TAB>VALUE`
(MAVProxy), `#` starts a comment (whole line or after the value). Names are ArduPilot's: up to
16 characters of A-Z, 0-9 and `_`. Written files use `NAME,VALUE` sorted by name, integers without
a decimal point, floats with the shortest text that reads back to the same float32 (the wire
type), so a save/load round trip changes nothing.
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterable, Mapping
from pathlib import Path

import numpy as np

NAME_RE = re.compile(r"^[A-Za-z0-9_]{1,16}$")


class ParmFileError(ValueError):
    """The file cannot be read or a line is malformed (message names file and line)."""


def read_parm(path: str | Path) -> list[tuple[str, float]]:
    """Entries of a `.parm` file in file order (a repeated name: the last one counts)."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ParmFileError(f"{p}: no such file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ParmFileError(f"{p}: cannot read: {exc}") from None
    return parse_parm(text, source=str(p))


def parse_parm(text: str, *, source: str = "<text>") -> list[tuple[str, float]]:
    """Parse `.parm` text; ParmFileError `source:line: reason` on the first bad line."""
    entries: list[tuple[str, float]] = []
    for lineno, raw in enumerate(text.splitlines(), start=1):
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        parts = re.split(r"[,\s]+", line)
        if len(parts) != 2:
            raise ParmFileError(f"{source}:{lineno}: expected NAME,VALUE or NAME VALUE: {raw!r}")
        name, value_text = parts
        if not NAME_RE.match(name):
            raise ParmFileError(f"{source}:{lineno}: bad parameter name {name!r}")
        try:
            value = float(value_text)
        except ValueError:
            raise ParmFileError(f"{source}:{lineno}: bad value {value_text!r} for {name}") from None
        if not math.isfinite(value):
            raise ParmFileError(f"{source}:{lineno}: {name} value must be finite, got {value_text}")
        entries.append((name.upper(), value))
    return entries


def shortest_float32_text(value: float) -> str:
    """Shortest decimal that parses back to the same float32 (e.g. 0.15 not 0.15000000596)."""
    f32 = np.float32(value)
    return np.format_float_positional(f32, unique=True, trim="-") if math.isfinite(f32) else "nan"


def render_parm(
    values: Mapping[str, float], *, integers: Iterable[str] = (), header: str = ""
) -> str:
    """`.parm` text: optional `# header` lines, then NAME,VALUE sorted by name."""
    ints = set(integers)
    lines = [f"# {h}" for h in header.splitlines() if h] if header else []
    for name in sorted(values):
        v = values[name]
        text = str(int(v)) if name in ints else shortest_float32_text(v)
        lines.append(f"{name},{text}")
    return "\n".join(lines) + "\n"


def write_parm(
    path: str | Path,
    values: Mapping[str, float],
    *,
    integers: Iterable[str] = (),
    header: str = "",
    force: bool = False,
) -> Path:
    """Write `values` to `path`; refuses to overwrite an existing file unless `force`."""
    p = Path(path)
    if p.exists() and not force:
        raise ParmFileError(f"{p} exists; use --force to overwrite it")
    if not p.parent.is_dir():
        raise ParmFileError(f"{p.parent}: no such folder")
    tmp = p.with_name(f".{p.name}.tmp")
    try:
        tmp.write_text(render_parm(values, integers=integers, header=header), encoding="utf-8")
        tmp.replace(p)
    except OSError as exc:
        raise ParmFileError(f"{p}: cannot write: {exc}") from None
    return p
