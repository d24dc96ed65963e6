"""MAVLink-FTP (FILE_TRANSFER_PROTOCOL) server with no files: every request answered at once.

MAVProxy, MAVSDK and Mission Planner try `@PARAM/param.pck` over FTP before the classic
PARAM_REQUEST_LIST; a vehicle that does not answer makes them wait for a timeout (seconds). This
server exposes an empty, read-only file system, so a GCS falls back immediately:

- path lookups (OpenFileRO, OpenFileWO, ListDirectory, CalcFileCRC32, RemoveFile,
  RemoveDirectory, TruncateFile, Rename) -> NAK FileNotFound;
- creation (CreateFile, CreateDirectory) -> NAK FileProtected (nothing is writable);
- session operations (ReadFile, BurstReadFile, WriteFile) -> NAK InvalidSession (none is open);
- None, TerminateSession, ResetSessions -> ACK (size 0), as ArduPilot answers them;
- any other opcode -> NAK UnknownCommand; ACK/NAK sent *to* us are ignored (never answer a reply).

Payload layout (https://mavlink.io/en/services/ftp.html), little-endian, 251 bytes:
seq_number u16, session u8, opcode u8, size u8, req_opcode u8, burst_complete u8, padding u8,
offset u32, data[239]. A response carries seq_number = request seq + 1 (mod 2**16), the request's
session and offset, req_opcode = the request's opcode; a NAK has size 1 and data[0] = the error.
The answer depends on the request only, so a retransmitted request gets the same answer, as the
spec requires.
"""

from __future__ import annotations

import struct
from collections.abc import Sequence
from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from fcu.link.gcs import GcsEndpoint, Request

_M = mavlink2
HEADER = struct.Struct("<HBBBBBBI")
PAYLOAD_LEN = 251
DATA_MAX = PAYLOAD_LEN - HEADER.size  # 239

OP_NONE = _M.MAV_FTP_OPCODE_NONE
OP_TERMINATE_SESSION = _M.MAV_FTP_OPCODE_TERMINATESESSION
OP_RESET_SESSIONS = _M.MAV_FTP_OPCODE_RESETSESSION
OP_ACK = _M.MAV_FTP_OPCODE_ACK
OP_NAK = _M.MAV_FTP_OPCODE_NAK

ERR_FILE_NOT_FOUND = _M.MAV_FTP_ERR_FILENOTFOUND
ERR_FILE_PROTECTED = _M.MAV_FTP_ERR_FILEPROTECTED
ERR_INVALID_SESSION = _M.MAV_FTP_ERR_INVALIDSESSION
ERR_UNKNOWN_COMMAND = _M.MAV_FTP_ERR_UNKNOWNCOMMAND

_ACKED = frozenset({OP_NONE, OP_TERMINATE_SESSION, OP_RESET_SESSIONS})
_NAK_ERROR = {
    _M.MAV_FTP_OPCODE_OPENFILERO: ERR_FILE_NOT_FOUND,
    _M.MAV_FTP_OPCODE_OPENFILEWO: ERR_FILE_NOT_FOUND,
    _M.MAV_FTP_OPCODE_LISTDIRECTORY: ERR_FILE_NOT_FOUND,
    _M.MAV_FTP_OPCODE_CALCFILECRC: ERR_FILE_NOT_FOUND,
    _M.MAV_FTP_OPCODE_REMOVEFILE: ERR_FILE_NOT_FOUND,
    _M.MAV_FTP_OPCODE_REMOVEDIRECTORY: ERR_FILE_NOT_FOUND,
    _M.MAV_FTP_OPCODE_TRUNCATEFILE: ERR_FILE_NOT_FOUND,
    _M.MAV_FTP_OPCODE_RENAME: ERR_FILE_NOT_FOUND,
    _M.MAV_FTP_OPCODE_CREATEFILE: ERR_FILE_PROTECTED,
    _M.MAV_FTP_OPCODE_CREATEDIRECTORY: ERR_FILE_PROTECTED,
    _M.MAV_FTP_OPCODE_READFILE: ERR_INVALID_SESSION,
    _M.MAV_FTP_OPCODE_BURSTREADFILE: ERR_INVALID_SESSION,
    _M.MAV_FTP_OPCODE_WRITEFILE: ERR_INVALID_SESSION,
}


class FtpFormatError(ValueError):
    """A FILE_TRANSFER_PROTOCOL payload too short to hold the FTP header."""


@dataclass(frozen=True, slots=True)
class FtpPacket:
    """One FTP request or response (the decoded FILE_TRANSFER_PROTOCOL payload)."""

    seq: int
    session: int
    opcode: int
    size: int
    req_opcode: int
    burst_complete: int
    offset: int
    data: bytes

    @classmethod
    def decode(cls, payload: Sequence[int] | bytes) -> FtpPacket:
        raw = bytes(payload)
        if len(raw) < HEADER.size:
            raise FtpFormatError(f"FTP payload of {len(raw)} bytes, header needs {HEADER.size}")
        seq, session, opcode, size, req_opcode, burst, _pad, offset = HEADER.unpack_from(raw)
        data = raw[HEADER.size : HEADER.size + min(size, DATA_MAX)]
        return cls(seq, session, opcode, size, req_opcode, burst, offset, data)

    def encode(self) -> list[int]:
        """The 251-byte payload as the list of ints pymavlink wants."""
        data = self.data[:DATA_MAX]
        head = HEADER.pack(
            self.seq & 0xFFFF,
            self.session & 0xFF,
            self.opcode & 0xFF,
            len(data),
            self.req_opcode & 0xFF,
            self.burst_complete & 0xFF,
            0,
            self.offset & 0xFFFFFFFF,
        )
        return list((head + data).ljust(PAYLOAD_LEN, b"\x00"))

    @property
    def path(self) -> str:
        """The data as a path (requests that carry one), NUL-terminated or not."""
        return self.data.split(b"\x00", 1)[0].decode("utf-8", errors="replace")


def _response(request: FtpPacket, opcode: int, data: bytes = b"") -> FtpPacket:
    return FtpPacket(
        (request.seq + 1) & 0xFFFF,
        request.session,
        opcode,
        len(data),
        request.opcode,
        0,
        request.offset,
        data,
    )


def answer(request: FtpPacket) -> FtpPacket | None:
    """The response of the empty file system to one request; None for ACK/NAK sent to us."""
    if request.opcode in (OP_ACK, OP_NAK):
        return None
    if request.opcode in _ACKED:
        return _response(request, OP_ACK)
    error = _NAK_ERROR.get(request.opcode, ERR_UNKNOWN_COMMAND)
    return _response(request, OP_NAK, bytes((error,)))


class FtpServer:
    """Answers FILE_TRANSFER_PROTOCOL on the GCS links (to the asking peer only)."""

    def __init__(self, gcs: GcsEndpoint) -> None:
        self.gcs = gcs
        self.requests = 0
        self.malformed = 0
        self.last_path = ""
        gcs.on("FILE_TRANSFER_PROTOCOL", self._on_ftp)

    def _on_ftp(self, req: Request) -> None:
        m = req.msg
        try:
            request = FtpPacket.decode(m.payload)
        except FtpFormatError:
            self.malformed += 1
            return
        self.requests += 1
        if _NAK_ERROR.get(request.opcode) == ERR_FILE_NOT_FOUND:
            self.last_path = request.path  # what the GCS looked for (diagnostics)
        reply = answer(request)
        if reply is None:
            return
        self.gcs.reply(
            req,
            _M.MAVLink_file_transfer_protocol_message(
                0, req.src_system, req.src_component, reply.encode()
            ),
        )
