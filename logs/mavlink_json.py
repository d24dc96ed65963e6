"""MAVLink frame -> JSON-ready dict, and the JSON schema of each message type.

Decoding goes through pymavlink (ardupilotmega dialect, which includes common); the JSON schema
of a type is built from pymavlink's own field tables, so it matches what the decoder produces.
The recorder's worker decodes every frame of a flight (tens of thousands per wall second at
`--speed max`), so MAVLink 2 frames take a lean path: one `struct` unpack with the message's
own pymavlink unpacker, field order and array lengths from pymavlink's tables, CRC by fastcrc;
it yields exactly what the pymavlink path yields (tested over every message type), and any
frame it does not take (MAVLink 1, unknown id, bad length or CRC) goes to pymavlink.
Secrets are never decoded into a log: SETUP_SIGNING's `secret_key` (the MAVLink 2 signing key)
comes out as null, whatever the frame holds (`REDACTED_FIELDS`).
"""

from __future__ import annotations

import math
import struct
from typing import Any

import orjson
from fastcrc.crc16 import mcrf4xx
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
        self._layouts: dict[int, _Layout | None] = {}

    def decode(self, raw: bytes) -> tuple[str, dict[str, Any]]:
        """Return (MSG_NAME, {"header": {...}, field: value, ...}) for one frame."""
        fast = self._decode_lean(raw)
        if fast is not None:
            return fast
        return self.decode_pymavlink(raw)

    def _decode_lean(self, raw: bytes) -> tuple[str, dict[str, Any]] | None:
        """The MAVLink 2 fast path; None for anything it leaves to pymavlink."""
        n = len(raw)
        if n < 12 or raw[0] != _MAGIC_V2 or raw[2] & ~_IFLAG_SIGNED:
            return None
        mlen = raw[1]
        if n != _HEADER_V2 + mlen + 2 + (_SIGNATURE_LEN if raw[2] else 0):
            return None
        msgid = raw[7] | raw[8] << 8 | raw[9] << 16
        layout = self._layouts.get(msgid, _UNBUILT)
        if layout is _UNBUILT:
            layout = self._layouts[msgid] = _Layout.build(msgid)
        if layout is None:
            return None
        end = _HEADER_V2 + mlen
        crc = raw[end] | raw[end + 1] << 8
        if mcrf4xx(layout.crc_extra, mcrf4xx(raw[1:end])) != crc:
            return None
        payload = raw[_HEADER_V2:end]
        if mlen < layout.size:
            payload += bytes(layout.size - mlen)  # MAVLink 2 trims trailing zero bytes
        elif mlen > layout.size:
            payload = payload[: layout.size]
        return layout.name, layout.fields_of(layout.unpack(payload), raw)

    def decode_pymavlink(self, raw: bytes) -> tuple[str, dict[str, Any]]:
        """The reference path: pymavlink's own decode of the frame (any version, any id)."""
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


_MAGIC_V2 = mavlink.PROTOCOL_MARKER_V2
_IFLAG_SIGNED = mavlink.MAVLINK_IFLAG_SIGNED
_HEADER_V2 = 10
_SIGNATURE_LEN = mavlink.MAVLINK_SIGNATURE_BLOCK_LEN
_SCALAR, _REAL, _TEXT, _INTS, _REALS, _REDACTED = range(6)
_UNBUILT = object()


class _Layout:
    """How one message id's unpacked struct tuple maps to its fields (pymavlink's tables:
    `orders` gives each declared field's wire position, `lengths` its item count).

    `fields_of(values, raw)` builds the decoded dict in one generated expression per message
    type (no loop over the fields, no branch per field kind): the worker decodes every frame
    of a flight, so this is its hottest Python (bench_logs: lean vs pymavlink)."""

    __slots__ = ("crc_extra", "fields", "fields_of", "name", "size", "unpack", "unpack_format")

    def __init__(self, cls: type, *, dict_function: bool = True) -> None:
        self.name = cls.msgname
        self.unpack = cls.unpacker.unpack
        self.unpack_format = cls.unpacker.format
        self.size = cls.unpacker.size
        self.crc_extra = bytes((cls.crc_extra,))
        fields = []
        for i, (fname, ctype) in enumerate(zip(cls.fieldnames, cls.fieldtypes, strict=True)):
            wire = cls.orders[i]
            at = sum(cls.lengths[:wire])
            length = cls.lengths[wire]
            real = ctype in ("float", "double")
            if (self.name, fname) in REDACTED_FIELDS:
                kind = _REDACTED
            elif ctype == "char":
                kind = _TEXT
            elif length == 1:
                kind = _REAL if real else _SCALAR
            else:
                kind = _REALS if real else _INTS
            fields.append((fname, at, length, kind))
        self.fields = tuple(fields)
        # `FrameJson` needs only the table (one compile per type saved)
        self.fields_of = _fields_function(cls.id, self.fields) if dict_function else None

    @classmethod
    def build(cls, msgid: int, *, dict_function: bool = True) -> _Layout | None:
        msg_cls = mavlink.mavlink_map.get(msgid)
        return None if msg_cls is None else cls(msg_cls, dict_function=dict_function)


def _field_expression(at: int, length: int, kind: int) -> str:
    """Python source of one field's decoded value from the unpacked tuple `t`."""
    if kind == _SCALAR:
        return f"t[{at}]"
    if kind == _REAL:  # NaN/inf -> null (x - x is 0.0 only for finite x)
        return f"v if (v := t[{at}]) - v == 0.0 else None"
    if kind == _TEXT:  # as pymavlink's generated constructors: up to the first NUL, ASCII
        return f"t[{at}].split(b'\\x00', 1)[0].decode('ascii', 'replace')"
    if kind == _INTS:
        return f"list(t[{at}:{at + length}])"
    if kind == _REALS:
        return f"[x if x - x == 0.0 else None for x in t[{at}:{at + length}]]"
    return "None"  # redacted


def _fields_function(msgid: int, fields: tuple[tuple[str, int, int, int], ...]):
    """A function (unpacked tuple, raw frame) -> decoded dict for one message type, compiled
    from the field table (names are pymavlink's identifiers, so the source is well formed)."""
    items = [
        f"'header': {{'sysid': raw[5], 'compid': raw[6], 'seq': raw[4], 'msgid': {int(msgid)}}}"
    ]
    items += [f"{name!r}: {_field_expression(at, n, kind)}" for name, at, n, kind in fields]
    source = "def fields_of(t, raw):\n    return {" + ", ".join(items) + "}\n"
    namespace: dict[str, Any] = {}
    exec(compile(source, f"<mavlink_json {msgid}>", "exec"), namespace)
    return namespace["fields_of"]


class FrameJson:
    """One message type's lean path from a frame straight to the recorder's decoded JSON.

    `values(raw)` validates a MAVLink 2 frame of this type (magic, flags, length, CRC) and
    unpacks it with one `struct` call into ``(seq, sysid, compid, *fields)``, the fields in
    wire order as pymavlink's unpacker yields them (`VALUES_HEAD` header items first); it
    returns None for anything `FrameDecoder._decode_lean` leaves to pymavlink.
    `json(values, link, direction)` encodes them with orjson in one generated dict display:
    exactly ``orjson.dumps(fields)`` of `FrameDecoder.decode`'s dict with ``link`` and
    ``direction`` added to its header (orjson writes a non-finite float as null, which is what
    the decoder's None gives, and a tuple slice as the list it builds), so the bytes are the
    same (tests/unit/logs/test_mavlink_json.py, over every message type) for about half the
    CPU: the recorder's worker encodes every frame of a flight (bench_logs).
    `encode(raw, link, direction)` is ``json(values(raw), ...)`` in one call (None where
    `values` gives None).
    """

    __slots__ = ("encode", "json", "msgid", "name", "values")

    def __init__(self, layout: _Layout, msgid: int) -> None:
        self.msgid = msgid
        self.name = layout.name
        self.values, self.json, self.encode = _lean_functions(layout, msgid)

    @classmethod
    def build(cls, msgid: int) -> FrameJson | None:
        """The lean path of message id `msgid`; None when the dialect lacks it."""
        layout = _Layout.build(msgid, dict_function=False)
        return None if layout is None else cls(layout, msgid)


#: Items of a `FrameJson.values` tuple before the message's own fields: seq, sysid, compid.
VALUES_HEAD = 3
_JSON_OPTS = orjson.OPT_SERIALIZE_NUMPY | orjson.OPT_NON_STR_KEYS  # as logs.sink.dumps
_ZEROS = tuple(bytes(n) for n in range(256))


def _lean_functions(layout: _Layout, msgid: int):
    """`FrameJson`'s (values, json, encode) of one message type, compiled from its field table
    like `_fields_function`.

    values: the checks of `FrameDecoder._decode_lean`, then one unpack of header bytes 4..6
    (seq, sysid, compid) and the payload (zero-padded when MAVLink 2 trimmed it, cut to the
    known size when it has extensions this dialect lacks). json: the decoded dict display,
    each field taken from that tuple (offset `VALUES_HEAD`), encoded by orjson. encode: the
    two in one call (the worker's path for every frame that feeds no truth)."""

    def expression(at: int, length: int, kind: int) -> str:
        at += VALUES_HEAD
        if kind in (_SCALAR, _REAL):  # a non-finite float: orjson writes null
            return f"t[{at}]"
        if kind == _TEXT:
            return f"t[{at}].split(b'\\x00', 1)[0].decode('ascii', 'replace')"
        if kind in (_INTS, _REALS):  # a tuple slice: a JSON array, as the decoder's list
            return f"t[{at}:{at + length}]"
        return "None"  # redacted

    header = (
        "'header': {'sysid': t[1], 'compid': t[2], 'seq': t[0], "
        f"'msgid': {int(msgid)}, 'link': link, 'direction': direction}}"
    )
    items = [header] + [
        f"{name!r}: {expression(at, n, kind)}" for name, at, n, kind in layout.fields
    ]
    display = "dumps({" + ", ".join(items) + "}, option=OPTS)"
    size = layout.size
    checks = f"""    n = len(raw)
    if n < 12 or raw[0] != {_MAGIC_V2}:
        return None
    flags = raw[2]
    mlen = raw[1]
    end = {_HEADER_V2} + mlen
    if n != end + ({_SIGNATURE_LEN + 2} if flags else 2) or flags & ~{_IFLAG_SIGNED}:
        return None
    if crc(EXTRA, crc(raw[1:end])) != raw[end] | raw[end + 1] << 8:
        return None
    if mlen >= {size}:
        t = unpack_from(raw)
    else:
        t = unpack(raw[:end] + zeros[{size} - mlen])
"""
    source = (
        f"def values(raw):\n{checks}    return t\n\n"
        f"def json(t, link, direction):\n    return {display}\n\n"
        f"def encode(raw, link, direction):\n{checks}    return {display}\n"
    )
    whole = struct.Struct("<4xBBB3x" + layout.unpack_format.lstrip("<"))
    namespace: dict[str, Any] = {
        "dumps": orjson.dumps,
        "OPTS": _JSON_OPTS,
        "EXTRA": layout.crc_extra,
        "crc": mcrf4xx,
        "unpack": whole.unpack,
        "unpack_from": whole.unpack_from,
        "zeros": _ZEROS,
    }
    exec(compile(source, f"<mavlink_json lean {msgid}>", "exec"), namespace)
    return namespace["values"], namespace["json"], namespace["encode"]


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


def has_message_id(msgid: bytes | int) -> bool:
    """True when the dialect defines message id `msgid` (an int, or a MAVLink 2 frame's three
    little-endian id bytes)."""
    if isinstance(msgid, bytes | bytearray):
        msgid = int.from_bytes(msgid, "little")
    return msgid in mavlink.mavlink_map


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
