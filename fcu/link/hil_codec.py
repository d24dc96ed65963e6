"""Lean MAVLink 2 codec for the two HIL messages of every lockstep step (the fcu's side).

Why hand-written: per 400 Hz step the fcu decodes one HIL_SENSOR and encodes one
HIL_ACTUATOR_CONTROLS. Through pymavlink (parser state machine, message objects, header
objects) that cost ~70 µs per step of the ~100 µs budget a 25x real-time stack has
(`tests/bench/bench_hil.py` prints both codecs side by side). This module does exactly what
pymavlink does for those two messages — same bytes out, same field values in — with one
`struct` call, a precomputed header layout and fastcrc's X.25 (CRC-16/MCRF4XX) CRC, and
hands everything else to pymavlink unchanged: other message types, MAVLink 1 frames, signed
frames or unknown incompatibility flags, bad CRCs, garbage and partial frames.

Layout (MAVLink 2): 0xFD, len, incompat, compat, seq, sysid, compid, msgid (3 bytes LE),
payload (trailing zero bytes trimmed, at least one kept), CRC-16 LE over bytes 1..end of
payload plus the message's CRC_EXTRA byte.
"""

from __future__ import annotations

import struct

from fastcrc.crc16 import mcrf4xx
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

MAGIC_V2 = 0xFD
HEADER_LEN = 10
CRC_LEN = 2

_SENSOR = mavlink2.MAVLink_hil_sensor_message
_ACTUATOR = mavlink2.MAVLink_hil_actuator_controls_message
HIL_SENSOR_ID = _SENSOR.id
HIL_ACTUATOR_CONTROLS_ID = _ACTUATOR.id
_SENSOR_STRUCT = struct.Struct(_SENSOR.unpacker.format)  # wire order, as pymavlink's
_ACTUATOR_STRUCT = struct.Struct(_ACTUATOR.unpacker.format)  # <QQ16fB: time, flags, controls, mode
_HEADER = struct.Struct("<BBBBBBBHB")
_CRC = struct.Struct("<H")
_CRC_EXTRA = {msg_id: cls.crc_extra for msg_id, cls in mavlink2.mavlink_map.items()}
_CRC_EXTRA_BYTES = {msg_id: bytes((extra,)) for msg_id, extra in _CRC_EXTRA.items()}


def x25_crc(header_and_payload: bytes | bytearray | memoryview, crc_extra: int) -> int:
    """MAVLink's CRC over the frame from `len` to the end of the payload, then CRC_EXTRA."""
    return mcrf4xx(bytes([crc_extra]), mcrf4xx(header_and_payload))


def _trimmed(payload: bytes) -> bytes:
    """MAVLink 2 payload truncation: trailing zero bytes go, at least one byte stays."""
    end = len(payload)
    while end > 1 and payload[end - 1] == 0:
        end -= 1
    return payload[:end]


def pack_frame(
    msg_id: int, crc_extra: int, payload: bytes, seq: int, sysid: int, compid: int
) -> bytes:
    """One unsigned MAVLink 2 frame, byte for byte what pymavlink's `msg.pack(mav)` writes."""
    body = _trimmed(payload)
    head = _HEADER.pack(
        MAGIC_V2, len(body), 0, 0, seq, sysid, compid, msg_id & 0xFFFF, msg_id >> 16
    )
    frame = head + body
    return frame + _CRC.pack(x25_crc(frame[1:], crc_extra))


def actuator_frame(
    time_us: int, controls: list[float], mode: int, flags: int, seq: int, sysid: int, compid: int
) -> bytes:
    """HIL_ACTUATOR_CONTROLS frame; `controls` holds 16 floats (float32 on the wire)."""
    payload = _ACTUATOR_STRUCT.pack(time_us, flags, *controls, mode)
    return pack_frame(HIL_ACTUATOR_CONTROLS_ID, _ACTUATOR.crc_extra, payload, seq, sysid, compid)


class HilSensorFields:
    """A decoded HIL_SENSOR with pymavlink's field names (what `HilDecoder` reads)."""

    __slots__ = (
        "_src",
        "abs_pressure",
        "diff_pressure",
        "fields_updated",
        "id",
        "pressure_alt",
        "temperature",
        "time_usec",
        "xacc",
        "xgyro",
        "xmag",
        "yacc",
        "ygyro",
        "ymag",
        "zacc",
        "zgyro",
        "zmag",
    )  # fmt: skip

    def __init__(self, values: tuple, src: tuple[int, int]) -> None:
        (
            self.time_usec, self.xacc, self.yacc, self.zacc, self.xgyro, self.ygyro, self.zgyro,
            self.xmag, self.ymag, self.zmag, self.abs_pressure, self.diff_pressure,
            self.pressure_alt, self.temperature, self.fields_updated, self.id,
        ) = values  # fmt: skip
        self._src = src

    @staticmethod
    def get_type() -> str:
        return "HIL_SENSOR"

    def get_srcSystem(self) -> int:  # pymavlink's name
        return self._src[0]

    def get_srcComponent(self) -> int:  # pymavlink's name
        return self._src[1]


def decode_sensor_payload(payload: bytes | memoryview, src: tuple[int, int]) -> HilSensorFields:
    """HIL_SENSOR payload (possibly trimmed) -> fields, zero-padded as pymavlink pads."""
    size = _SENSOR_STRUCT.size
    n = len(payload)
    if n < size:
        payload = bytes(payload) + bytes(size - n)
    elif n > size:
        payload = payload[:size]
    return HilSensorFields(_SENSOR_STRUCT.unpack(payload), src)


class _DecodePlan:
    """How pymavlink's `decode` maps one message's unpacked payload onto its constructor."""

    __slots__ = ("args", "cls", "struct")

    def __init__(self, cls) -> None:
        self.cls = cls
        self.struct = struct.Struct(cls.unpacker.format)
        zero = self.struct.unpack(bytes(self.struct.size))
        lengths = cls.lengths
        args = []  # per constructor argument: (start, length, kind) kind 0 scalar 1 array 2 str
        for order in cls.orders:
            start = sum(lengths[:order])
            length = lengths[order]
            if isinstance(zero[start], bytes):
                args.append((start, 1, 2))
            else:
                args.append((start, length, 0 if length == 1 else 1))
        self.args = tuple(args)


#: Messages the sim sends besides HIL_SENSOR that `decode_message` builds without pymavlink's
#: parser (same message objects, same field values, same `get_msgbuf()`).
LEAN_DECODE_IDS = frozenset(
    cls.id
    for cls in (
        mavlink2.MAVLink_hil_gps_message,
        mavlink2.MAVLink_hil_state_quaternion_message,
        mavlink2.MAVLink_battery_status_message,
        mavlink2.MAVLink_esc_telemetry_1_to_4_message,
        mavlink2.MAVLink_debug_float_array_message,
    )
)
_PLANS = {msg_id: _DecodePlan(mavlink2.mavlink_map[msg_id]) for msg_id in LEAN_DECODE_IDS}


def decode_message(raw: bytes) -> mavlink2.MAVLink_message:
    """One whole, CRC-checked, unsigned MAVLink 2 frame of a `LEAN_DECODE_IDS` message -> the
    pymavlink message object pymavlink's own `decode` would build (strings NUL-stripped,
    arrays as lists, trimmed payloads zero-padded, header and buffer attached)."""
    msg_id = raw[7] | (raw[8] << 8) | (raw[9] << 16)
    plan = _PLANS[msg_id]
    size = plan.struct.size
    payload = raw[HEADER_LEN:-CRC_LEN]
    n = len(payload)
    if n < size:
        payload += bytes(size - n)
    elif n > size:
        payload = payload[:size]
    t = plan.struct.unpack(payload)
    args = []
    for start, length, kind in plan.args:
        if kind == 0:
            args.append(t[start])
        elif kind == 1:
            args.append(list(t[start : start + length]))
        else:
            args.append(t[start].rstrip(b"\x00"))
    msg = plan.cls(*args)
    msg._signed = False
    msg._msgbuf = bytearray(raw)
    msg._payload = msg._msgbuf[6:-CRC_LEN]
    msg._crc = raw[-2] | (raw[-1] << 8)
    msg._header = mavlink2.MAVLink_header(msg_id, raw[2], raw[3], raw[1], raw[4], raw[5], raw[6])
    return msg


def split_frames(data: bytes) -> tuple[list[tuple[int, int, int]], int]:
    """Walk `data` frame by frame while it is clean MAVLink 2 with good CRCs.

    Returns (frames, rest): `frames` is a list of (msg_id, start, end) for whole, unsigned,
    CRC-checked frames of known messages from the start of `data`; `rest` is the offset of the
    first byte that is not such a frame (a partial frame, MAVLink 1, signed or unknown
    incompatibility flags, an unknown message id, a bad CRC, garbage): the caller gives
    `data[rest:]` to pymavlink, which decides what it is (parsing from a frame boundary with an
    empty parser is what pymavlink would have done with the whole of `data`).
    """
    frames = []
    i = 0
    n = len(data)
    view = memoryview(data)  # CRC input without copies
    extras = _CRC_EXTRA_BYTES
    while i + HEADER_LEN <= n:
        if data[i] != MAGIC_V2 or data[i + 2] != 0:
            break
        end = i + HEADER_LEN + data[i + 1] + CRC_LEN
        if end > n:
            break
        msg_id = data[i + 7] | (data[i + 8] << 8) | (data[i + 9] << 16)
        extra = extras.get(msg_id)
        if extra is None:
            break
        if mcrf4xx(extra, mcrf4xx(view[i + 1 : end - 2])) != data[end - 2] | (data[end - 1] << 8):
            break
        frames.append((msg_id, i, end))
        i = end
    return frames, i
