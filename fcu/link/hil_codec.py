"""Lean MAVLink 2 framing for the HIL messages of every lockstep step (the fcu's side).

Why hand-written: per 400 Hz step the fcu decodes one HIL_SENSOR and encodes one
HIL_ACTUATOR_CONTROLS. Through pymavlink (parser state machine, message objects, header
objects) that cost ~70 µs per step of the ~100 µs budget a 25x real-time stack has
(`tests/bench/bench_hil.py` prints both codecs side by side). This module packs frames byte for
byte as pymavlink does, with one `struct` call, a precomputed header layout and fastcrc's X.25
(CRC-16/MCRF4XX) CRC; the receive side (`fcu.link.hil_transport`) checks frames with the same
CRC and unpacks payloads with pymavlink's own layouts (`fcu.link.hil`), and hands everything
else to pymavlink unchanged: other message types, MAVLink 1 frames, signed frames or unknown
incompatibility flags, bad CRCs, garbage.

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

_ACTUATOR = mavlink2.MAVLink_hil_actuator_controls_message
HIL_ACTUATOR_CONTROLS_ID = _ACTUATOR.id
_ACTUATOR_STRUCT = struct.Struct(_ACTUATOR.unpacker.format)  # <QQ16fB: time, flags, controls, mode
_HEADER = struct.Struct("<BBBBBBBHB")
_CRC = struct.Struct("<H")
_CRC_EXTRA = {msg_id: cls.crc_extra for msg_id, cls in mavlink2.mavlink_map.items()}
#: CRC_EXTRA of every known message as one byte, the form `fastcrc` takes it in.
CRC_EXTRA_BYTES = {msg_id: bytes((extra,)) for msg_id, extra in _CRC_EXTRA.items()}


def x25_crc(header_and_payload: bytes | bytearray | memoryview, crc_extra: int) -> int:
    """MAVLink's CRC over the frame from `len` to the end of the payload, then CRC_EXTRA."""
    return mcrf4xx(bytes([crc_extra]), mcrf4xx(header_and_payload))


def _trimmed(payload: bytes) -> bytes:
    """MAVLink 2 payload truncation: trailing zero bytes go, at least one byte stays."""
    return payload.rstrip(b"\x00") or payload[:1]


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


_BYTE = tuple(bytes((b,)) for b in range(256))  # CRC_EXTRA in the form `fastcrc` takes it


def _payload_only(mav, crc_extra: int, payload: bytes, force_mavlink1: bool = False) -> bytes:
    """Stands in for `MAVLink_message._pack` while `pack_message` runs: the packed payload."""
    return payload


def pack_message(msg: mavlink2.MAVLink_message, seq: int, sysid: int, compid: int) -> bytes:
    """Any message as one unsigned MAVLink 2 frame: pymavlink's `msg.pack(mav)` bytes, at
    about half its cost (the GCS links pack every telemetry message this way).

    The payload comes from the message's own generated `pack` (its field order, types and
    array handling), with `_pack` — pymavlink's framing: header object, CRC object,
    bytearray copies — replaced for the call by one that hands the payload back; the framing
    is `pack_frame`'s. The message's `_header`/`_msgbuf` are not updated (nothing reads them
    on a sent message)."""
    msg._pack = _payload_only
    try:
        payload = msg.pack(None)
    finally:
        del msg._pack
    body = payload.rstrip(b"\x00") or payload[:1]
    msg_id = msg._header.msgId  # not `msg.id`: a field of that name shadows it (STATUSTEXT)
    frame = _HEADER.pack(
        MAGIC_V2, len(body), 0, 0, seq, sysid, compid, msg_id & 0xFFFF, msg_id >> 16
    ) + body  # fmt: skip
    return frame + _CRC.pack(mcrf4xx(_BYTE[msg.crc_extra], mcrf4xx(frame[1:])))


_ACTUATOR_EXTRA = bytes((_ACTUATOR.crc_extra,))
_ACTUATOR_ID_LOW, _ACTUATOR_ID_HIGH = (
    HIL_ACTUATOR_CONTROLS_ID & 0xFFFF,
    HIL_ACTUATOR_CONTROLS_ID >> 16,
)


#: HIL_ACTUATOR_CONTROLS' full payload size (time_usec, flags, 16 controls, mode: 81 bytes).
ACTUATOR_PAYLOAD_LEN = _ACTUATOR_STRUCT.size
#: The quad's payload: 4 controls, the 12 unused ones zero (pad bytes, written as zeros).
_ACTUATOR_QUAD_STRUCT = struct.Struct("<QQ4f48xB")
assert _ACTUATOR_QUAD_STRUCT.size == ACTUATOR_PAYLOAD_LEN
_FULL_END = HEADER_LEN + ACTUATOR_PAYLOAD_LEN  # where the CRC of an untrimmed frame goes


class ActuatorFramer:
    """HIL_ACTUATOR_CONTROLS packed in place into one preallocated frame buffer, every cycle.

    Why: the fcu sends one of these per 400 Hz cycle; packing into a reused buffer (one
    `pack_into`, the header bytes written once, the CRC written in place) costs about half of
    building the frame from new byte strings (`actuator_frame`). Same bytes as pymavlink's
    `msg.pack(mav)` (tests/unit/fcu/test_hil_codec.py checks it frame by frame).
    """

    __slots__ = ("_buf", "_crc_span", "_frame", "_view")

    def __init__(self, sysid: int, compid: int) -> None:
        self._buf = bytearray(HEADER_LEN + ACTUATOR_PAYLOAD_LEN + CRC_LEN)
        self._view = memoryview(self._buf)
        # the whole (untrimmed) frame and what its CRC covers, as views made once
        self._frame = self._view[: _FULL_END + CRC_LEN]
        self._crc_span = self._view[1:_FULL_END]
        _HEADER.pack_into(self._buf, 0, MAGIC_V2, ACTUATOR_PAYLOAD_LEN, 0, 0, 0, sysid, compid,
                          _ACTUATOR_ID_LOW, _ACTUATOR_ID_HIGH)  # fmt: skip

    def quad(
        self, time_us: int, m0: float, m1: float, m2: float, m3: float, mode: int, flags: int,
        seq: int,
    ) -> memoryview:  # fmt: skip
        """The frame for four (finite) motor commands: a view of the buffer, valid until the
        next call."""
        buf = self._buf
        _ACTUATOR_QUAD_STRUCT.pack_into(buf, HEADER_LEN, time_us, flags, m0, m1, m2, m3, mode)
        if not mode:
            return self._seal(seq)  # disarmed: the payload is trimmed
        # armed (every flying cycle): `mode` is the last payload byte, so nothing is trimmed
        buf[1] = ACTUATOR_PAYLOAD_LEN
        buf[4] = seq
        _CRC.pack_into(buf, _FULL_END, mcrf4xx(_ACTUATOR_EXTRA, mcrf4xx(self._crc_span)))
        return self._frame

    def controls(
        self, time_us: int, controls: list[float], mode: int, flags: int, seq: int
    ) -> memoryview:
        """The frame for 16 controls (float32 on the wire): a view, valid until the next call."""
        _ACTUATOR_STRUCT.pack_into(self._buf, HEADER_LEN, time_us, flags, *controls, mode)
        return self._seal(seq)

    def _seal(self, seq: int) -> memoryview:
        """Trim the payload (MAVLink 2 truncation), set len and seq, write the CRC in place."""
        buf, view = self._buf, self._view
        end = HEADER_LEN + ACTUATOR_PAYLOAD_LEN
        if buf[end - 1] == 0:  # mode 0 (disarmed): trailing zero bytes go, at least one stays
            end = HEADER_LEN + (len(buf[HEADER_LEN:end].rstrip(b"\x00")) or 1)
        buf[1] = end - HEADER_LEN
        buf[4] = seq
        _CRC.pack_into(buf, end, mcrf4xx(_ACTUATOR_EXTRA, mcrf4xx(view[1:end])))
        return view[: end + CRC_LEN]


def actuator_frame(
    time_us: int, controls: list[float], mode: int, flags: int, seq: int, sysid: int, compid: int
) -> bytes:
    """HIL_ACTUATOR_CONTROLS frame; `controls` holds 16 floats (float32 on the wire).

    `pack_frame` spelled out for the one frame the fcu sends every cycle."""
    body = _ACTUATOR_STRUCT.pack(time_us, flags, *controls, mode).rstrip(b"\x00") or b"\x00"
    frame = _HEADER.pack(
        MAGIC_V2, len(body), 0, 0, seq, sysid, compid, _ACTUATOR_ID_LOW, _ACTUATOR_ID_HIGH
    ) + body  # fmt: skip
    return frame + _CRC.pack(mcrf4xx(_ACTUATOR_EXTRA, mcrf4xx(frame[1:])))
