"""MCAP <-> MAVLink telemetry log (.tlog).

A .tlog is what MAVProxy and Mission Planner write: for every frame, an 8-byte big-endian
Unix timestamp in microseconds followed by the frame's exact bytes. pymavlink's
`mavutil.mavlink_connection("x.tlog")` reads it.
"""

from __future__ import annotations

import struct
from collections.abc import Iterable, Iterator
from pathlib import Path

from logs.reader import RecordingError, open_recording
from logs.sink import OP_MAVLINK, RAW_ENCODING, RecordingSink

_TS = struct.Struct(">Q")
_V1, _V2 = 0xFE, 0xFD
_MAV_TYPE_GCS = 6
_HEARTBEAT_ID = 0


class TlogError(ValueError):
    """A .tlog file that cannot be read (message says why)."""


def mcap_to_tlog(
    src: Path | str,
    dst: Path | str,
    *,
    links: Iterable[str] | None = None,
    directions: Iterable[str] | None = None,
) -> int:
    """Write the raw MAVLink frames of `src` to the .tlog `dst`; return frames written.

    `links` / `directions` ("rx", "tx") filter channels; default everything, in log-time order.
    Timestamps are the recording's log_time (start epoch + sim time) in microseconds.
    """
    rec = open_recording(src)
    want_links = None if links is None else set(links)
    want_dirs = None if directions is None else set(directions)
    topics = [
        c.topic
        for c in rec.channels.values()
        if c.message_encoding == RAW_ENCODING
        and (want_links is None or c.metadata.get("link") in want_links)
        and (want_dirs is None or c.metadata.get("direction") in want_dirs)
    ]
    n = 0
    with open(dst, "wb") as f:
        for _ch, log_ns, data in rec.messages(topics=sorted(set(topics))):
            f.write(_TS.pack(log_ns // 1000))
            f.write(data)
            n += 1
    return n


def _frame_length(buf: bytes, pos: int) -> int | None:
    """Length of the MAVLink frame starting at `pos`, or None if not a frame start."""
    if pos + 2 > len(buf):
        return None
    marker, plen = buf[pos], buf[pos + 1]
    if marker == _V2:
        if pos + 3 > len(buf):
            return None
        signed = buf[pos + 2] & 0x01
        return plen + 12 + (13 if signed else 0)
    if marker == _V1:
        return plen + 8
    return None


def read_tlog(path: Path | str) -> Iterator[tuple[int, bytes]]:
    """Yield (unix time µs, exact frame bytes) from a .tlog; garbage between entries skipped."""
    buf = Path(path).read_bytes()
    pos, n = 0, len(buf)
    while pos + 8 < n:
        (ts,) = _TS.unpack_from(buf, pos)
        length = _frame_length(buf, pos + 8)
        if length is None or pos + 8 + length > n:
            pos += 1  # resynchronise on the next plausible timestamp + marker
            continue
        yield ts, buf[pos + 8 : pos + 8 + length]
        pos += 8 + length


def _sysid(frame: bytes) -> int:
    return frame[5] if frame[0] == _V2 else frame[3]


def _msgid(frame: bytes) -> int:
    if frame[0] == _V2:
        return frame[7] | frame[8] << 8 | frame[9] << 16
    return frame[5]


def tlog_to_mcap(src: Path | str, dst: Path | str, *, link: str = "tlog") -> int:
    """Convert a .tlog to a quadsitl MCAP (raw + decoded channels); return frames written.

    Frames from systems whose HEARTBEAT says MAV_TYPE_GCS go to /mavlink/<link>/rx, all
    others (the vehicle) to /mavlink/<link>/tx. The first timestamp becomes sim time 0.
    """
    entries = list(read_tlog(src))
    if not entries:
        raise TlogError(f"{src}: no MAVLink frames found (not a .tlog?)")
    gcs_sysids = set()
    for _ts, frame in entries:
        if _msgid(frame) == _HEARTBEAT_ID and frame[1] >= 5:
            payload_type = frame[10 + 4] if frame[0] == _V2 else frame[6 + 4]
            if payload_type == _MAV_TYPE_GCS:
                gcs_sysids.add(_sysid(frame))
    t0 = entries[0][0]
    sink = RecordingSink(dst, start_epoch_us=t0, metadata={"source": f"tlog:{Path(src).name}"})
    try:
        ops = [
            (
                OP_MAVLINK,
                max(0, ts - t0),
                link,
                "rx" if _sysid(frame) in gcs_sysids else "tx",
                "tlog",
                frame,
            )
            for ts, frame in entries
        ]
        sink.apply(ops)
    finally:
        sink.close()
    return len(entries)


__all__ = ["RecordingError", "TlogError", "mcap_to_tlog", "read_tlog", "tlog_to_mcap"]
