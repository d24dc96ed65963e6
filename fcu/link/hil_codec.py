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


_ACTUATOR_EXTRA = bytes((_ACTUATOR.crc_extra,))
_ACTUATOR_ID_LOW, _ACTUATOR_ID_HIGH = (
    HIL_ACTUATOR_CONTROLS_ID & 0xFFFF,
    HIL_ACTUATOR_CONTROLS_ID >> 16,
)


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
