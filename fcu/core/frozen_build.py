"""Positional constructors for the core's frozen, slotted dataclasses (the per-cycle records).

Why: a frozen dataclass's generated `__init__` sets every field through
`object.__setattr__(self, name, value)`, a global lookup and a call per field; the records the
400 Hz path and the 50 Hz internals snapshot build (PidStatus, MotorOutputs, NavState, sensor
samples, ...) pay that many times per cycle. `positional_builder(cls)` returns a function taking
the fields in declaration order that fills them into an instance of a plain twin class with the
same slots (ordinary attribute stores, which CPython specialises for slots) and then sets the
object's class to `cls` (allowed: the two layouts are identical). The result is the same frozen
object (equal, hashable, immutable afterwards, `type(o) is cls`), built without `__init__`,
`__post_init__` or defaults, so callers pass every field and the values are stored as given (no
checks). About 4x faster than setting the slots through their descriptors (the first version),
which stays the fallback should a class's layout refuse the twin.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import fields, is_dataclass
from typing import TypeVar

T = TypeVar("T")


def _twin_builder(cls: type, names: list[str]) -> Callable | None:
    """The twin-class builder, or None when `cls`'s layout does not allow the class switch."""
    if "__o" in names or any(name.startswith("__") for name in names):
        return None
    twin = type(f"_{cls.__name__}Twin", (), {"__slots__": tuple(names)})
    namespace: dict[str, object] = {"_new": object.__new__, "_cls": cls, "_twin": twin}
    lines = [f"def build({', '.join(names)}):", "    __o = _new(_twin)"]
    lines += [f"    __o.{name} = {name}" for name in names]
    lines += ["    __o.__class__ = _cls", "    return __o"]
    exec("\n".join(lines), namespace)  # the source is built from the field names only
    build = namespace["build"]
    try:
        probe = build(*([None] * len(names)))
    except TypeError:  # "__class__ assignment: ... object layout differs"
        return None
    return build if type(probe) is cls else None


def _descriptor_builder(cls: type, names: list[str]) -> Callable:
    namespace: dict[str, object] = {"_new": object.__new__, "_cls": cls}
    lines = [f"def build({', '.join(names)}):", "    o = _new(_cls)"]
    for i, name in enumerate(names):
        namespace[f"_set{i}"] = getattr(cls, name).__set__  # the slot, maybe a base's
        lines.append(f"    _set{i}(o, {name})")
    lines.append("    return o")
    exec("\n".join(lines), namespace)  # the source is built from the field names only
    return namespace["build"]  # type: ignore[return-value]


def positional_builder(cls: type[T]) -> Callable[..., T]:
    """A function `build(field0, field1, ...) -> cls` filling the slots in declaration order."""
    if not (is_dataclass(cls) and isinstance(cls, type) and "__slots__" in cls.__dict__):
        raise TypeError(f"{cls!r} is not a slotted dataclass")
    names = [f.name for f in fields(cls)]
    build = _twin_builder(cls, names) or _descriptor_builder(cls, names)
    build.__doc__ = f"`{cls.__name__}(...)` positionally, without the dataclass __init__."
    build.__qualname__ = build.__name__ = f"build_{cls.__name__}"
    return build  # type: ignore[return-value]
