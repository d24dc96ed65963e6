"""Lean MAVLink 2 codec for the two HIL messages of every lockstep step (the sim's side).

Why hand-written: per 400 Hz step the sim encodes one HIL_SENSOR and decodes one
HIL_ACTUATOR_CONTROLS; through pymavlink (message objects, header objects, the parser's state
machine) that cost ~45 µs per step of the ~100 µs a 25x real-time stack has
(`tests/bench/bench_hil.py` prints both codecs side by side). This module writes the same bytes
pymavlink writes and reads the same field values, with one `struct` call, a precomputed header
layout and fastcrc's X.25 (CRC-16/MCRF4XX) CRC; everything else stays on pymavlink: other
message types, MAVLink 1 frames, signed frames or unknown incompatibility flags, bad CRCs,
garbage and partial frames (`split_frames` stops at the first such byte and the caller hands
the rest to pymavlink). The fcu has its own copy (`fcu.link.hil_codec`): sim and fcu share only
MAVLink.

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
    return mcrf4xx(bytes((crc_extra,)), mcrf4xx(header_and_payload))


def pack_frame(
    msg_id: int, crc_extra: int, payload: bytes, seq: int, sysid: int, compid: int
) -> bytes:
    """One unsigned MAVLink 2 frame, byte for byte what pymavlink's `msg.pack(mav)` writes."""
    end = len(payload)
    while end > 1 and payload[end - 1] == 0:  # MAVLink 2 trims trailing zeros, keeps one byte
        end -= 1
    frame = (
        _HEADER.pack(MAGIC_V2, end, 0, 0, seq, sysid, compid, msg_id & 0xFFFF, msg_id >> 16)
        + payload[:end]
    )
    return frame + _CRC.pack(x25_crc(frame[1:], crc_extra))


def hil_sensor_frame(fields: tuple, seq: int, sysid: int, compid: int) -> bytes:
    """HIL_SENSOR frame from its 16 fields in pymavlink's constructor order (which for this
    message is the wire order): time_usec, xacc..zmag, abs_pressure, diff_pressure,
    pressure_alt, temperature, fields_updated, id."""
    payload = _SENSOR_STRUCT.pack(*fields)
    return pack_frame(HIL_SENSOR_ID, _SENSOR.crc_extra, payload, seq, sysid, compid)


class _PackPlan:
    """How pymavlink's generated `pack` lays one message's constructor arguments on the wire."""

    __slots__ = ("crc_extra", "flat", "msg_id", "parts", "struct")

    def __init__(self, cls) -> None:
        self.msg_id = cls.id
        self.crc_extra = cls.crc_extra
        self.struct = struct.Struct(cls.unpacker.format)
        zero = self.struct.unpack(bytes(self.struct.size))
        lengths = cls.lengths
        parts = []  # wire order: (constructor argument index, array length or 0)
        for wire_index, length in enumerate(lengths):
            arg = cls.orders.index(wire_index)
            is_str = isinstance(zero[sum(lengths[:wire_index])], bytes)
            parts.append((arg, 0 if length == 1 or is_str else length))
        self.parts = tuple(parts)
        self.flat = all(n == 0 for _, n in parts) and [a for a, _ in parts] == list(
            range(len(parts))
        )


_PACK_PLANS: dict[type, _PackPlan] = {}


def lean_frame(cls, fields: tuple, seq: int, sysid: int, compid: int) -> bytes:
    """`cls(*fields).pack(mav)` bytes without pymavlink's objects: `fields` in the message
    constructor's order (arrays as sequences, char arrays as bytes), unsigned MAVLink 2."""
    plan = _PACK_PLANS.get(cls)
    if plan is None:
        plan = _PACK_PLANS[cls] = _PackPlan(cls)
    if plan.flat:
        payload = plan.struct.pack(*fields)
    else:
        values: list = []
        for arg, n in plan.parts:
            if n:
                values.extend(fields[arg][:n])
            else:
                values.append(fields[arg])
        payload = plan.struct.pack(*values)
    return pack_frame(plan.msg_id, plan.crc_extra, payload, seq, sysid, compid)


def decode_actuator_payload(payload: bytes | memoryview) -> tuple[int, tuple[float, ...], int, int]:
    """HIL_ACTUATOR_CONTROLS payload (possibly trimmed) -> (time_usec, controls[16], mode, flags),
    zero-padded as pymavlink pads a trimmed payload."""
    size = _ACTUATOR_STRUCT.size
    n = len(payload)
    if n < size:
        payload = bytes(payload) + bytes(size - n)
    elif n > size:
        payload = payload[:size]
    values = _ACTUATOR_STRUCT.unpack(payload)
    return values[0], values[2:18], values[18], values[1]


def split_frames(data: bytes) -> tuple[list[tuple[int, int, int]], int]:
    """Walk `data` frame by frame while it is clean MAVLink 2 with good CRCs.

    Returns (frames, rest): `frames` lists (msg_id, start, end) of whole, unsigned,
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
