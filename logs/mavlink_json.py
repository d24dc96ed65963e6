"""MAVLink frame -> JSON-ready dict, and the JSON schema of each message type.

Decoding goes through pymavlink (ardupilotmega dialect, which includes common); the JSON schema
of a type is built from pymavlink's own field tables, so it matches what the decoder produces.
Secrets are never decoded into a log: SETUP_SIGNING's `secret_key` (the MAVLink 2 signing key)
comes out as null, whatever the frame holds (`REDACTED_FIELDS`).
"""

from __future__ import annotations

import math
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

_INTEGER_TYPES = {
    "int8_t",
    "uint8_t",
    "int16_t",
    "uint16_t",
    "int32_t",
    "uint32_t",
    "int64_t",
    "uint64_t",
    "uint8_t_mavlink_version",
}

#: (message, field) never written to a log in clear: decoded as null, schema says why.
REDACTED_FIELDS = frozenset({("SETUP_SIGNING", "secret_key")})


class FrameDecodeError(ValueError):
    """A byte string is not one valid MAVLink frame (bad length, CRC or unknown id)."""


class FrameDecoder:
    """Decodes single, complete MAVLink 1/2 frames (exact wire bytes) with pymavlink.

    One instance per thread: pymavlink's MAVLink object keeps parse state.
    """

    def __init__(self) -> None:
        self._mav = mavlink.MAVLink(None)
        self._mav.robust_parsing = False

    def decode(self, raw: bytes) -> tuple[str, dict[str, Any]]:
        """Return (MSG_NAME, {"header": {...}, field: value, ...}) for one frame."""
        if len(raw) < 8 or raw[0] not in (mavlink.PROTOCOL_MARKER_V1, mavlink.PROTOCOL_MARKER_V2):
            raise FrameDecodeError(
                f"not a MAVLink frame ({len(raw)} bytes, first byte {raw[:1].hex() or 'none'})"
            )
        try:
            msg = self._mav.decode(bytearray(raw))
        except Exception as exc:  # pymavlink raises MAVError and struct errors
            raise FrameDecodeError(str(exc)) from exc
        if msg is None or msg.get_type() == "BAD_DATA":
            raise FrameDecodeError("pymavlink could not decode the frame")
        fields: dict[str, Any] = {
            "header": {
                "sysid": msg.get_srcSystem(),
                "compid": msg.get_srcComponent(),
                "seq": msg.get_seq(),
                "msgid": msg.get_msgId(),
            }
        }
        kind = msg.get_type()
        for name in msg._fieldnames:
            if (kind, name) in REDACTED_FIELDS:
                fields[name] = None
                continue
            value = getattr(msg, name)
            if isinstance(value, bytes | bytearray):
                value = value.decode("utf-8", "replace")
            elif isinstance(value, float) and not math.isfinite(value):
                value = None  # JSON has no NaN/inf
            elif isinstance(value, list):
                value = [
                    None if isinstance(v, float) and not math.isfinite(v) else v for v in value
                ]
            fields[name] = value
        return kind, fields


def _field_schema(ctype: str, length: int) -> dict[str, Any]:
    if ctype == "char":
        return {"type": "string"}
    item: dict[str, Any] = (
        {"type": "integer"} if ctype in _INTEGER_TYPES else {"type": ["number", "null"]}
    )
    item["description"] = ctype
    if length:
        return {"type": "array", "items": item, "minItems": length, "maxItems": length}
    return item


def has_message_schema(name: str) -> bool:
    """True when the dialect defines `name` (the decoder yields UNKNOWN_<id> otherwise)."""
    return name in _CLASSES_BY_NAME


def message_schema(name: str) -> dict[str, Any]:
    """JSON schema for the decoded form of MAVLink message `name` (e.g. "HEARTBEAT")."""
    cls = _CLASSES_BY_NAME.get(name)
    if cls is None:
        raise KeyError(f"unknown MAVLink message {name!r}")
    lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths, strict=True))
    props: dict[str, Any] = {
        "header": {
            "type": "object",
            "properties": {k: {"type": "integer"} for k in ("sysid", "compid", "seq", "msgid")},
        }
    }
    for fname, ctype in zip(cls.fieldnames, cls.fieldtypes, strict=True):
        if (name, fname) in REDACTED_FIELDS:
            props[fname] = {"type": "null", "description": "redacted: never logged"}
            continue
        props[fname] = _field_schema(ctype, lengths.get(fname, 0))
    return {
        "title": f"mavlink.{name}",
        "description": f"MAVLink {name} (id {cls.id}), decoded by pymavlink",
        "type": "object",
        "properties": props,
    }


_CLASSES_BY_NAME = {cls.msgname: cls for cls in mavlink.mavlink_map.values()}
