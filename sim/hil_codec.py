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


class FramePlan:
    """One message type laid out for packing straight into the caller's buffer.

    The MAVLink 2 header and the payload are one `struct` (only the length and sequence bytes
    vary), so a frame costs one `pack_into`, a trailing-zero trim and one CRC call over the
    buffer in place: no intermediate bytes objects. `wire_values(fields)` flattens constructor
    order fields to wire order when the message has arrays or reordered fields.
    """

    __slots__ = (
        "crc_extra", "defaults", "flat", "id_hi", "id_lo", "msg_id", "parts", "payload_len",
        "struct",
    )  # fmt: skip

    def __init__(self, cls) -> None:
        pack = _PackPlan(cls)
        self.msg_id = cls.id
        self.id_lo = cls.id & 0xFFFF
        self.id_hi = cls.id >> 16
        self.crc_extra = cls.crc_extra
        self.payload_len = pack.struct.size
        self.struct = struct.Struct(_HEADER.format + cls.unpacker.format.lstrip("<"))
        self.flat = pack.flat
        self.parts = pack.parts
        # Trailing (extension) fields a caller leaves out are zero, as pymavlink's defaults.
        zero = pack.struct.unpack(bytes(pack.struct.size))
        defaults: list = [None] * len(pack.parts)
        k = 0
        for arg, n in pack.parts:
            defaults[arg] = zero[k : k + n] if n else zero[k]
            k += n or 1
        self.defaults = tuple(defaults)

    @property
    def max_frame_len(self) -> int:
        """Bytes of the longest (untrimmed, unsigned) frame of this message."""
        return HEADER_LEN + self.payload_len + CRC_LEN

    def wire_values(self, fields: tuple) -> tuple:
        """Constructor-order `fields` (arrays as sequences) -> the payload struct's values.

        Trailing fields left out (MAVLink 2 extensions) are zero, as pymavlink's defaults.
        """
        if len(fields) < len(self.defaults):
            fields = (*fields, *self.defaults[len(fields) :])
        if self.flat:
            return fields
        values: list = []
        for arg, n in self.parts:
            if n:
                values.extend(fields[arg][:n])
            else:
                values.append(fields[arg])
        return tuple(values)


_FRAME_PLANS: dict[type, FramePlan] = {}


def frame_plan(cls) -> FramePlan:
    """The (cached) `FramePlan` of a pymavlink message class."""
    plan = _FRAME_PLANS.get(cls)
    if plan is None:
        plan = _FRAME_PLANS[cls] = FramePlan(cls)
    return plan


def write_frame(
    plan: FramePlan,
    buf: bytearray,
    view: memoryview,
    offset: int,
    seq: int,
    sysid: int,
    compid: int,
    values: tuple,
) -> int:
    """Pack one unsigned MAVLink 2 frame into `buf` at `offset`; returns the offset after it.

    `view` is `memoryview(buf)` (kept by the caller: the CRC reads the buffer in place);
    `values` are the payload struct's values in wire order. Same bytes as `pack_frame`. `buf`
    needs `plan.max_frame_len` bytes free at `offset`.
    """
    plan.struct.pack_into(
        buf, offset, MAGIC_V2, plan.payload_len, 0, 0, seq, sysid, compid, plan.id_lo,
        plan.id_hi, *values,
    )  # fmt: skip
    return _seal(plan, buf, view, offset)


def finish_frame(
    plan: FramePlan,
    buf: bytearray,
    view: memoryview,
    offset: int,
    seq: int,
    sysid: int,
    compid: int,
) -> int:
    """Header, trim and CRC of a frame whose whole untrimmed payload the caller already wrote
    at `offset + HEADER_LEN` (e.g. an array copied in by numpy); returns the offset after it."""
    _HEADER.pack_into(
        buf, offset, MAGIC_V2, plan.payload_len, 0, 0, seq, sysid, compid, plan.id_lo, plan.id_hi
    )
    return _seal(plan, buf, view, offset)


def _seal(plan: FramePlan, buf: bytearray, view: memoryview, offset: int) -> int:
    """Trim the packed frame at `offset` (MAVLink 2 drops trailing zero bytes, keeping one) and
    append its CRC in place; returns the offset after the frame."""
    start = offset + HEADER_LEN
    end = start + plan.payload_len
    if buf[end - 1] == 0:  # the zeros are found in C (rstrip)
        end = start + max(1, len(view[start:end].tobytes().rstrip(b"\0")))
    buf[offset + 1] = end - start
    buf[end] = plan.crc_extra  # the CRC covers len..payload, then CRC_EXTRA: one call
    crc = mcrf4xx(view[offset + 1 : end + 1])
    buf[end] = crc & 0xFF
    buf[end + 1] = crc >> 8
    return end + 2


_ACTUATOR_HEAD = struct.Struct("<QQffff")  # time_usec, flags, controls[0..3]: the first 32 bytes
#: The header fields checked (magic, len, incompat; msgid as its low byte and high 16 bits) and
#: the payload's first 32 bytes, in one unpack: the answer of an armed autopilot.
_ACTUATOR_FRAME_HEAD = struct.Struct("<BBB4xBHQQffff")
_ACTUATOR_EXTRA = bytes((_ACTUATOR.crc_extra,))
_ACTUATOR_LEN = _ACTUATOR_STRUCT.size  # 81: the mode byte is the last
assert HIL_ACTUATOR_CONTROLS_ID < 256  # one msgid byte to compare


def clean_actuator_frame(data: bytes | bytearray | memoryview) -> tuple | None:
    """(time_usec, flags, c0, c1, c2, c3, mode) if `data` is exactly one clean frame.

    Clean: one unsigned MAVLink 2 HIL_ACTUATOR_CONTROLS frame with a good CRC and a payload of
    1..81 bytes (trailing zeros trimmed; what is trimmed reads as zero). None for
    anything else (more or fewer bytes, other messages, a bad CRC): the caller parses it the
    general way. The per-step answer of a lockstep autopilot is such a frame; this is its
    decode without a frame walk, a parser or message objects.
    """
    n = len(data)
    plen = n - HEADER_LEN - CRC_LEN
    if _ACTUATOR_HEAD.size <= plen <= _ACTUATOR_LEN:  # the common case: one unpack
        magic, length, incompat, id_lo, id_hi, time_us, flags, c0, c1, c2, c3 = (
            _ACTUATOR_FRAME_HEAD.unpack_from(data)
        )
        if (
            magic != MAGIC_V2
            or length != plen
            or incompat
            or id_lo != HIL_ACTUATOR_CONTROLS_ID
            or id_hi
            or mcrf4xx(_ACTUATOR_EXTRA, mcrf4xx(data[1 : n - 2]))
            != data[n - 2] | (data[n - 1] << 8)
        ):
            return None
        return time_us, flags, c0, c1, c2, c3, data[n - 3] if plen == _ACTUATOR_LEN else 0
    if (
        plen < 1
        or plen > _ACTUATOR_LEN
        or data[1] != plen
        or data[0] != MAGIC_V2
        or data[2] != 0
        or data[7] != HIL_ACTUATOR_CONTROLS_ID
        or data[8] != 0
        or data[9] != 0
    ):
        return None
    if mcrf4xx(_ACTUATOR_EXTRA, mcrf4xx(data[1 : n - 2])) != data[n - 2] | (data[n - 1] << 8):
        return None
    if plen >= _ACTUATOR_HEAD.size:
        time_us, flags, c0, c1, c2, c3 = _ACTUATOR_HEAD.unpack_from(data, HEADER_LEN)
    else:  # a disarmed autopilot's zero controls are trimmed away
        head = bytes(data[HEADER_LEN : HEADER_LEN + plen]).ljust(_ACTUATOR_HEAD.size, b"\0")
        time_us, flags, c0, c1, c2, c3 = _ACTUATOR_HEAD.unpack(head)
    mode = data[HEADER_LEN + _ACTUATOR_LEN - 1] if plen == _ACTUATOR_LEN else 0
    return time_us, flags, c0, c1, c2, c3, mode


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
