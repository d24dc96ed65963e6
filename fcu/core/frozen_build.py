"""Positional constructors for the core's frozen, slotted dataclasses (the per-cycle records).

Why: a frozen dataclass's generated `__init__` sets every field through
`object.__setattr__(self, name, value)`, a global lookup and a call per field; the records the
400 Hz path and the 50 Hz internals snapshot build (PidStatus, MotorOutputs, sensor samples, ...)
pay that many times per cycle. `positional_builder(cls)` returns a function taking the fields
in declaration order that fills the slots through their descriptors instead: the same frozen
object (equal, hashable, immutable afterwards), without `__init__`, `__post_init__` or
defaults, so callers pass every field and the values are stored as given (no checks).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import fields, is_dataclass
from typing import TypeVar

T = TypeVar("T")


def positional_builder(cls: type[T]) -> Callable[..., T]:
    """A function `build(field0, field1, ...) -> cls` filling the slots in declaration order."""
    if not (is_dataclass(cls) and isinstance(cls, type) and "__slots__" in cls.__dict__):
        raise TypeError(f"{cls!r} is not a slotted dataclass")
    names = [f.name for f in fields(cls)]
    namespace: dict[str, object] = {"_new": object.__new__, "_cls": cls}
    lines = [f"def build({', '.join(names)}):", "    o = _new(_cls)"]
    for i, name in enumerate(names):
        namespace[f"_set{i}"] = cls.__dict__[name].__set__
        lines.append(f"    _set{i}(o, {name})")
    lines.append("    return o")
    exec("\n".join(lines), namespace)  # the source is built from the field names only
    build = namespace["build"]
    build.__doc__ = f"`{cls.__name__}(...)` positionally, without the dataclass __init__."
    build.__qualname__ = build.__name__ = f"build_{cls.__name__}"
    return build  # type: ignore[return-value]
