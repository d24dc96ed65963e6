"""Typed parameter store: get/set with range checks, change callbacks, atomic persistence.

Values live in ArduPilot wire units (see `param_defs`). Integers are stored as ints, floats as
floats rounded through float32 (what PARAM_VALUE carries), so a value read back over MAVLink
equals the stored one. Files are ArduPilot `.parm` text (`NAME,VALUE` per line, `#` comments) or
JSON (`{"NAME": value}`), chosen by suffix; saves are atomic (tmp + fsync + os.replace). A
corrupt or unreadable file never crashes the fcu: defaults stay, and the reason is kept in
`load_errors` for the GCS to show.
"""

from __future__ import annotations

import contextlib
import glob
import json
import math
import os
import struct
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path

from fcu.core.param_defs import PARAM_BY_NAME, PARAM_DEFS, PARAM_INDEX, ParamDef, ParamType

ChangeCallback = Callable[[str, float], None]

_INT_LIMITS = {
    ParamType.INT8: (-128, 127),
    ParamType.INT16: (-32768, 32767),
    ParamType.INT32: (-(2**31), 2**31 - 1),
}


class ParamError(ValueError):
    """A parameter set or load was refused; the message says why."""


class ParamSaveError(ParamError):
    """The values are applied in memory but could not be written (full disk, read-only)."""


def _as_float32(value: float) -> float:
    return struct.unpack("<f", struct.pack("<f", value))[0]


def _coerce(d: ParamDef, value: object) -> float:
    """Validate and convert one value for `d`; raises ParamError with the reason."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ParamError(f"{d.name}: value must be a number, got {type(value).__name__}")
    v = float(value)
    if math.isnan(v):
        raise ParamError(f"{d.name}: NaN refused")
    if math.isinf(v):
        raise ParamError(f"{d.name}: infinite value refused")
    if d.type is ParamType.FLOAT:
        v = _as_float32(v)
        lo, hi = _as_float32(d.min), _as_float32(d.max)
    else:
        if abs(v - round(v)) > 1e-6:
            raise ParamError(f"{d.name}: {value} is not an integer")
        v = int(round(v))
        lo, hi = d.min, d.max
    if v < lo or v > hi:
        raise ParamError(f"{d.name}: {value} out of range [{d.min:g}, {d.max:g}] {d.unit}".rstrip())
    return v


class ParameterStore:
    """All parameters of one vehicle. Pure except `load`/`save` (the only file I/O in the core)."""

    def __init__(self, path: str | os.PathLike[str] | None = None) -> None:
        """Start from defaults; if `path` is given and exists, load it (errors -> defaults)."""
        self._values: dict[str, float] = {d.name: _coerce(d, d.default) for d in PARAM_DEFS}
        self._callbacks: list[ChangeCallback] = []
        self.path: Path | None = Path(path) if path is not None else None
        self.load_errors: list[str] = []
        if self.path is not None:
            _remove_stale_tmp(self.path)  # left by an fcu killed mid-save
            if self.path.exists():
                self.load(self.path)

    # --- access -----------------------------------------------------------------------------
    def __contains__(self, name: object) -> bool:
        return name in self._values

    def __len__(self) -> int:
        return len(PARAM_DEFS)

    def __iter__(self) -> Iterator[str]:
        return iter(PARAM_INDEX)

    def get(self, name: str) -> float:
        """Current value of `name` (wire units); unknown name -> ParamError."""
        try:
            return self._values[name]
        except KeyError:
            raise ParamError(f"unknown parameter {name!r}") from None

    def definition(self, name: str) -> ParamDef:
        """Declaration of `name`; unknown name -> ParamError."""
        try:
            return PARAM_BY_NAME[name]
        except KeyError:
            raise ParamError(f"unknown parameter {name!r}") from None

    @staticmethod
    def index_of(name: str) -> int:
        """Stable MAVLink param_index of `name`, or -1 if unknown."""
        return PARAM_INDEX.get(name, -1)

    @staticmethod
    def name_at(index: int) -> str:
        """Name at a param_index; out of range -> ParamError."""
        if not 0 <= index < len(PARAM_DEFS):
            raise ParamError(f"param_index {index} out of range [0, {len(PARAM_DEFS) - 1}]")
        return PARAM_DEFS[index].name

    def items(self) -> list[tuple[str, float]]:
        """(name, value) in index order."""
        return [(d.name, self._values[d.name]) for d in PARAM_DEFS]

    def set(self, name: str, value: float, *, save: bool = True) -> float:
        """Set `name`, notify subscribers, persist if the store has a path; returns stored value."""
        d = self.definition(name)
        v = _coerce(d, value)
        if v == self._values[name]:
            return v
        self._values[name] = v
        for cb in list(self._callbacks):
            cb(name, v)
        if save and self.path is not None:
            self.save(self.path)
        return v

    def set_many(self, values: Iterable[tuple[str, float]], *, save: bool = True) -> list[str]:
        """Set several; returns error texts for the ones refused (the rest are applied)."""
        errors: list[str] = []
        for name, value in values:
            try:
                self.set(name, value, save=False)
            except ParamError as exc:
                errors.append(str(exc))
        if save and self.path is not None:
            self.save(self.path)
        return errors

    def reset_to_defaults(self) -> None:
        """Every parameter back to its declared default."""
        self.set_many(((d.name, d.default) for d in PARAM_DEFS), save=True)

    def subscribe(self, callback: ChangeCallback) -> None:
        """Call `callback(name, value)` after every accepted change."""
        self._callbacks.append(callback)

    # --- persistence ------------------------------------------------------------------------
    def save(self, path: str | os.PathLike[str] | None = None) -> None:
        """Write all values atomically (tmp + fsync + os.replace). `.json` -> JSON, else .parm."""
        target = Path(path) if path is not None else self.path
        if target is None:
            raise ParamError("no path to save parameters to")
        if target.suffix.lower() == ".json":
            text = json.dumps(dict(self.items()), indent=1) + "\n"
        else:
            text = "".join(f"{n},{_format_value(v)}\n" for n, v in self.items())
        try:
            write_atomically(target, text)
        except OSError as exc:  # full disk, read-only folder: the old file stays as it was
            raise ParamSaveError(f"cannot save parameters to {target}: {exc}") from None
        _remove_stale_tmp(target)

    def load(self, path: str | os.PathLike[str]) -> list[str]:
        """Apply a saved file. Bad entries are skipped; an unreadable file keeps the defaults.

        Returns (and stores in `load_errors`) the reasons for everything not applied.
        """
        try:
            entries = read_param_file(path)
        except ParamError as exc:
            self.load_errors = [str(exc)]
            return self.load_errors
        self.load_errors = self.set_many(entries, save=False)
        return self.load_errors


def write_atomically(target: Path, text: str, *, mode: int = 0o644) -> None:
    """Replace `target` with `text` (UTF-8) so a crash leaves the old file or the new, never half.

    A temporary `.NAME.tmpPID` beside it (created with `mode`, set again in case a stale one had
    other bits), fsync, os.replace, fsync of the folder. OSError on failure; the temporary file
    is removed and the old file stays as it was.
    """
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = target.with_name(f".{target.name}.tmp{os.getpid()}")
    try:
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, mode)
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            os.fchmod(fh.fileno(), mode)
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, target)
    except OSError:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise
    fsync_dir(target.parent)


def fsync_dir(folder: Path) -> None:
    """Make a rename in `folder` itself durable (power loss); not every filesystem allows it."""
    with contextlib.suppress(OSError):
        fd = os.open(folder, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def _remove_stale_tmp(target: Path) -> None:
    """Delete `.NAME.tmpPID` left by a process killed mid-save (PID no longer running)."""
    prefix = f".{target.name}.tmp"
    for tmp in target.parent.glob(f"{glob.escape(prefix)}*"):
        pid_text = tmp.name[len(prefix) :]
        if not pid_text.isdigit() or int(pid_text) == os.getpid() or _pid_alive(int(pid_text)):
            continue
        with contextlib.suppress(OSError):
            tmp.unlink()


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:  # exists but not ours
        return True
    return True


def _format_value(v: float) -> str:
    return str(v) if isinstance(v, int) else repr(float(v))


def read_param_file(path: str | os.PathLike[str]) -> list[tuple[str, float]]:
    """Parse a `.parm` (NAME,VALUE / NAME VALUE, # comments) or `.json` file.

    Raises ParamError for unreadable, non-UTF-8 or malformed files, with the line number.
    """
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise ParamError(f"cannot read parameter file {p}: {exc}") from None
    if p.suffix.lower() == ".json":
        try:
            data = json.loads(text)
        except json.JSONDecodeError as exc:
            raise ParamError(f"corrupt parameter file {p}: {exc}") from None
        if not isinstance(data, dict):
            raise ParamError(f"corrupt parameter file {p}: top level must be an object")
        return [(str(k), v) for k, v in data.items()]
    entries: list[tuple[str, float]] = []
    for lineno, raw in enumerate(text.splitlines(), start=1):
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        parts = line.replace(",", " ").replace("\t", " ").split()
        if len(parts) != 2:
            raise ParamError(f"corrupt parameter file {p}:{lineno}: expected NAME,VALUE")
        try:
            value = float(parts[1])
        except ValueError:
            raise ParamError(
                f"corrupt parameter file {p}:{lineno}: bad value {parts[1]!r}"
            ) from None
        entries.append((parts[0], value))
    return entries
