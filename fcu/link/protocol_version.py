"""PROTOCOL_VERSION (msg 300): the MAVLink version handshake, answered as ArduPilot does.

MAV_CMD_REQUEST_PROTOCOL_VERSION (519), or MAV_CMD_REQUEST_MESSAGE for id 300, gets a
PROTOCOL_VERSION (version 200, min 100, max 200 — we parse MAVLink 1 and 2 and send 2) to the
asker, then the COMMAND_ACK. pymavlink 2.4's generated dialects lack message 300, so it is
declared here the way pymavlink's generator declares messages (same base class, wire layout
and CRC extra 217 from the message definition); encoding still goes through pymavlink.
"""

from __future__ import annotations

import struct
from typing import ClassVar

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

MSG_ID_PROTOCOL_VERSION = 300
MAVLINK_VERSION = 200
MIN_VERSION = 100
MAX_VERSION = 200


class MAVLink_protocol_version_message(mavlink2.MAVLink_message):
    """PROTOCOL_VERSION: MAVLink versions (x100) and the spec/library git hashes (8 bytes)."""

    id = MSG_ID_PROTOCOL_VERSION
    msgname = "PROTOCOL_VERSION"
    fieldnames: ClassVar[list[str]] = [
        "version", "min_version", "max_version", "spec_version_hash", "library_version_hash",
    ]  # fmt: skip
    ordered_fieldnames: ClassVar[list[str]] = fieldnames
    fieldtypes: ClassVar[list[str]] = ["uint16_t", "uint16_t", "uint16_t", "uint8_t", "uint8_t"]
    fielddisplays_by_name: ClassVar[dict[str, str]] = {}
    fieldenums_by_name: ClassVar[dict[str, str]] = {}
    fieldunits_by_name: ClassVar[dict[str, str]] = {}
    native_format = bytearray(b"<HHHBB")
    orders: ClassVar[list[int]] = [0, 1, 2, 3, 4]
    lengths: ClassVar[list[int]] = [1, 1, 1, 8, 8]
    array_lengths: ClassVar[list[int]] = [0, 0, 0, 8, 8]
    crc_extra = 217
    unpacker = struct.Struct("<HHH8B8B")
    instance_field = None
    instance_offset = -1

    def __init__(
        self,
        version: int,
        min_version: int,
        max_version: int,
        spec_version_hash: list[int] | bytes,
        library_version_hash: list[int] | bytes,
    ) -> None:
        mavlink2.MAVLink_message.__init__(self, self.id, self.msgname)
        self._fieldnames = self.fieldnames
        self._instance_field = None
        self._instance_offset = -1
        self.version = version
        self.min_version = min_version
        self.max_version = max_version
        self.spec_version_hash = list(spec_version_hash)[:8] + [0] * (8 - len(spec_version_hash))
        self.library_version_hash = list(library_version_hash)[:8] + [0] * (
            8 - len(library_version_hash)
        )

    def pack(self, mav, force_mavlink1: bool = False) -> bytes:
        payload = self.unpacker.pack(
            self.version, self.min_version, self.max_version,
            *self.spec_version_hash, *self.library_version_hash,
        )  # fmt: skip
        return self._pack(mav, self.crc_extra, payload, force_mavlink1=force_mavlink1)

    @classmethod
    def decode_payload(cls, payload: bytes) -> MAVLink_protocol_version_message:
        """Decode a received payload (MAVLink 2 trims trailing zeros; they are restored)."""
        data = bytes(payload).ljust(cls.unpacker.size, b"\x00")[: cls.unpacker.size]
        v = cls.unpacker.unpack(data)
        return cls(v[0], v[1], v[2], list(v[3:11]), list(v[11:19]))


def protocol_version_message() -> MAVLink_protocol_version_message:
    """What this fcu reports: MAVLink 2 active, 1 and 2 understood; hashes unknown (zero)."""
    return MAVLink_protocol_version_message(
        MAVLINK_VERSION, MIN_VERSION, MAX_VERSION, [0] * 8, [0] * 8
    )
