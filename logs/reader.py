"""Reading quadsitl MCAP recordings, including damaged ones.

`open_recording(path)` uses the MCAP summary (footer, indexes) when the file is complete and
falls back to a linear scan otherwise: a file whose writer was killed has no summary or footer
and may end in a partial chunk. The scan keeps every complete record, decompresses what it can
of a truncated zstd chunk, skips over corrupt regions to the next valid chunk, and reports
what was lost in `Recording.damage`. A file that is not MCAP raises `RecordingError`.
"""

from __future__ import annotations

import io
import struct
import zlib
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import orjson
import zstandard
from mcap.data_stream import ReadDataStream
from mcap.reader import SeekingReader
from mcap.records import Channel, Chunk, Metadata, Schema

MAGIC = bytes((137, 77, 67, 65, 80, 48, 13, 10))
_OP_HEADER, _OP_FOOTER, _OP_SCHEMA, _OP_CHANNEL, _OP_MESSAGE, _OP_CHUNK = 1, 2, 3, 4, 5, 6
_OP_METADATA, _OP_DATA_END = 0x0C, 0x0F
_VALID_OPCODES = frozenset(range(0x01, 0x10))
_U64 = struct.Struct("<Q")
_MSG_HEAD = struct.Struct("<HIQQ")
_CHUNK_HEAD = struct.Struct("<QQQI")
_MAX_RECORD = 1 << 32


class RecordingError(ValueError):
    """The file is not a readable MCAP recording (message says why)."""


@dataclass(frozen=True, slots=True)
class ChannelInfo:
    """One MCAP channel: topic, encodings, schema and metadata (link, direction, peer...)."""

    id: int
    topic: str
    message_encoding: str
    schema_name: str
    schema_encoding: str
    schema_data: bytes
    metadata: dict[str, str]


@dataclass
class Damage:
    """What a linear scan could not read: where, how many bytes, which time span."""

    offset: int
    lost_bytes: int
    reason: str
    start_ns: int | None = None
    end_ns: int | None = None

    def __str__(self) -> str:
        span = ""
        if self.start_ns is not None and self.end_ns is not None:
            span = f", messages logged {self.start_ns / 1e9:.3f}..{self.end_ns / 1e9:.3f} s"
        return f"offset {self.offset}: {self.reason} ({self.lost_bytes} bytes{span})"


@dataclass
class _Scan:
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    messages: list[tuple[int, int, bytes]] = field(default_factory=list)  # (log_ns, cid, data)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    damage: list[Damage] = field(default_factory=list)
    footer: bool = False
    orphans: int = 0


class Recording:
    """An opened recording. Iterate with `messages()`; `damage` lists what could not be read."""

    def __init__(
        self,
        path: Path,
        channels: dict[int, ChannelInfo],
        metadata: dict[str, dict[str, str]],
        *,
        complete: bool,
        damage: list[Damage],
        counts: dict[int, int],
        start_ns: int,
        end_ns: int,
        scan: _Scan | None,
    ) -> None:
        self.path = path
        self.channels = channels
        self.metadata = metadata
        self.complete = complete
        self.damage = damage
        self.start_ns = start_ns
        self.end_ns = end_ns
        self._counts = counts
        self._scan = scan
        self._shortfall_reported = False

    @property
    def indexed(self) -> bool:
        """True when read through the summary (fast path), False after a linear scan."""
        return self._scan is None

    @property
    def start_epoch_us(self) -> int | None:
        """Wall-clock epoch of sim time 0, from the recorder's metadata (None if unknown)."""
        value = self.metadata.get("quadsitl", {}).get("start_epoch_us")
        return int(value) if value is not None else None

    @property
    def duration_s(self) -> float:
        return max(0, self.end_ns - self.start_ns) / 1e9

    def message_counts(self) -> dict[str, int]:
        """Messages per topic (channels sharing a topic are summed)."""
        out: dict[str, int] = {}
        for cid, n in self._counts.items():
            ch = self.channels.get(cid)
            topic = ch.topic if ch else f"<unknown channel {cid}>"
            out[topic] = out.get(topic, 0) + n
        return dict(sorted(out.items()))

    def topics(self) -> list[str]:
        return sorted({c.topic for c in self.channels.values()})

    def messages(
        self, topics: Iterable[str] | None = None, start: int | None = None, end: int | None = None
    ) -> Iterator[tuple[ChannelInfo, int, bytes]]:
        """Yield (channel, log_time_ns, data) in log-time order; `start`/`end` are log_time ns
        (inclusive start, exclusive end) and `topics` an optional topic filter."""
        wanted = None if topics is None else set(topics)
        if self._scan is None:
            everything = wanted is None and start is None and end is None
            yielded = 0
            try:
                with open(self.path, "rb") as f:
                    reader = SeekingReader(f)
                    for _schema, ch, msg in reader.iter_messages(
                        topics=None if wanted is None else sorted(wanted),
                        start_time=start,
                        end_time=end,
                        log_time_order=True,
                    ):
                        yielded += 1
                        yield self.channels[ch.id], msg.log_time, msg.data
            except (RecordingError, OSError):
                raise
            except Exception as exc:  # the index is intact but the data behind it is not
                raise RecordingError(
                    f"{self.path}: damaged data behind an intact index "
                    f"({type(exc).__name__}: {exc})"
                ) from exc
            expected = sum(self._counts.values())
            if everything and yielded != expected and not self._shortfall_reported:
                # the file changed after open, or damage the chunk check could not see
                self._shortfall_reported = True
                self.damage.append(
                    Damage(0, 0, f"index lists {expected} messages, the chunks held {yielded}")
                )
            return
        for log_ns, cid, data in self._scan.messages:
            if start is not None and log_ns < start:
                continue
            if end is not None and log_ns >= end:
                continue
            ch = self.channels.get(cid)
            if ch is None or (wanted is not None and ch.topic not in wanted):
                continue
            yield ch, log_ns, data

    def json_messages(
        self, topics: Iterable[str] | None = None, start: int | None = None, end: int | None = None
    ) -> Iterator[tuple[ChannelInfo, int, Any]]:
        """Like `messages()` but only JSON channels, decoded."""
        for ch, t, data in self.messages(topics, start, end):
            if ch.message_encoding == "json":
                try:
                    yield ch, t, orjson.loads(data)
                except orjson.JSONDecodeError:
                    continue

    def summary_lines(self) -> list[str]:
        """Human-readable state of the file: complete or how it was damaged."""
        if self.complete and not self.damage:
            return ["complete (summary and footer present)"]
        lines = (
            []
            if self.complete
            else ["incomplete: no footer (writer killed or still running); read linearly"]
        )
        lines += [str(d) for d in self.damage]
        if self._scan is not None and self._scan.orphans:
            lines.append(f"{self._scan.orphans} messages on channels whose definition was lost")
        return lines


def open_recording(path: Path | str) -> Recording:
    """Open an MCAP recording; raise `RecordingError` if it is not MCAP or unreadable."""
    path = Path(path)
    try:
        size = path.stat().st_size
    except OSError as exc:
        raise RecordingError(f"{path}: cannot open: {exc.strerror or exc}") from exc
    if path.is_dir():
        raise RecordingError(f"{path}: is a directory, not an MCAP file")
    with open(path, "rb") as f:
        head = f.read(8)
        if head != MAGIC:
            raise RecordingError(
                f"{path}: not an MCAP file (starts with {head[:8].hex() or 'nothing'}"
                f", {size} bytes)"
            )
        f.seek(max(0, size - 8))
        tail = f.read(8)
    if size > 16 and tail == MAGIC:
        rec = _open_indexed(path)
        if rec is not None:
            return rec
    return _open_linear(path)


def _channel_info(ch: Channel, schemas: dict[int, Schema]) -> ChannelInfo:
    sc = schemas.get(ch.schema_id)
    return ChannelInfo(
        id=ch.id,
        topic=ch.topic,
        message_encoding=ch.message_encoding,
        schema_name=sc.name if sc else "",
        schema_encoding=sc.encoding if sc else "",
        schema_data=bytes(sc.data) if sc else b"",
        metadata=dict(ch.metadata),
    )


def _open_indexed(path: Path) -> Recording | None:
    try:
        with open(path, "rb") as f:
            reader = SeekingReader(f)
            summary = reader.get_summary()
            if summary is None or summary.statistics is None:
                return None
            metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
            if not _chunks_intact(f, summary.chunk_indexes):
                return None  # damage behind an intact index: the linear scan salvages and lists it
    except Exception:  # any inconsistency: the linear scan will explain it
        return None
    stats = summary.statistics
    channels = {cid: _channel_info(ch, summary.schemas) for cid, ch in summary.channels.items()}
    return Recording(
        path,
        channels,
        metadata,
        complete=True,
        damage=[],
        counts=dict(stats.channel_message_counts),
        start_ns=stats.message_start_time,
        end_ns=stats.message_end_time,
        scan=None,
    )


def _chunks_intact(f, chunk_indexes) -> bool:
    """Check every indexed chunk against its own checksum before trusting the summary.

    Why: bytes zeroed or flipped inside a chunk leave the summary and footer intact, and the
    mcap reader then skips the garbage as "unknown records" - fewer messages with no error.
    Each chunk must sit where its index says, agree with its index on compression and sizes,
    decompress to its declared size, and match its CRC-32 (or, if the writer left the CRC at
    0, walk cleanly record by record to its end).
    """
    for ci in chunk_indexes:
        f.seek(ci.chunk_start_offset)
        head = f.read(9)
        if len(head) != 9 or head[0] != _OP_CHUNK:
            return False
        (length,) = _U64.unpack_from(head, 1)
        if length + 9 != ci.chunk_length:
            return False
        chunk = Chunk.read(ReadDataStream(f))
        if (chunk.compression, chunk.uncompressed_size, len(chunk.data)) != (
            ci.compression,
            ci.uncompressed_size,
            ci.compressed_size,
        ):  # a zeroed chunk header (no compression, size 0, CRC 0) would pass the checks below
            return False
        data = _decompress(chunk.compression, chunk.data, chunk.uncompressed_size)
        if data is None or len(data) != chunk.uncompressed_size:
            return False
        if chunk.uncompressed_crc:
            if zlib.crc32(data) != chunk.uncompressed_crc:
                return False
        elif not _records_walk_to_end(data):
            return False
    return True


def _decompress(compression: str, records: bytes, usize: int) -> bytes | None:
    """A chunk's records, decompressed; None if the compression is unknown or fails."""
    try:
        if compression == "zstd":
            return zstandard.ZstdDecompressor().decompress(records, max_output_size=usize)
        if compression == "lz4":
            import lz4.frame  # type: ignore[import-not-found]

            return lz4.frame.decompress(records)
        if compression == "":
            return bytes(records)
    except Exception:
        return None
    return None


def _records_walk_to_end(data: bytes) -> bool:
    """True if `data` is a clean sequence of valid (opcode, u64 length, body) records."""
    pos, n = 0, len(data)
    while pos < n:
        if pos + 9 > n or data[pos] not in _VALID_OPCODES:
            return False
        (length,) = _U64.unpack_from(data, pos + 1)
        pos += 9 + length
    return pos == n


def _open_linear(path: Path) -> Recording:
    data = path.read_bytes()
    scan = _scan_file(data, len(data))
    scan.messages.sort(key=lambda m: m[0])
    channels = {cid: _channel_info(ch, scan.schemas) for cid, ch in scan.channels.items()}
    counts: dict[int, int] = {}
    for _t, cid, _d in scan.messages:
        counts[cid] = counts.get(cid, 0) + 1
    scan.orphans = sum(n for cid, n in counts.items() if cid not in channels)
    start = scan.messages[0][0] if scan.messages else 0
    end = scan.messages[-1][0] if scan.messages else 0
    return Recording(
        path,
        channels,
        scan.metadata,
        complete=scan.footer,
        damage=scan.damage,
        counts=counts,
        start_ns=start,
        end_ns=end,
        scan=scan,
    )


def _stream(body: bytes | memoryview) -> ReadDataStream:
    return ReadDataStream(io.BytesIO(bytes(body)))


def _read_inner(buf: bytes | memoryview, scan: _Scan, *, base: int, allow_partial: bool) -> int:
    """Parse records inside a chunk (or the data section); return bytes consumed cleanly."""
    pos, n = 0, len(buf)
    while pos + 9 <= n:
        opcode = buf[pos]
        (length,) = _U64.unpack_from(buf, pos + 1)
        end = pos + 9 + length
        if opcode not in _VALID_OPCODES or end > n:
            if end > n and allow_partial:
                return pos
            scan.damage.append(Damage(base + pos, n - pos, "corrupt record inside chunk"))
            return pos
        body = buf[pos + 9 : end]
        try:
            if opcode == _OP_MESSAGE:
                cid, _seq, log_ns, _pub = _MSG_HEAD.unpack_from(body)
                scan.messages.append((log_ns, cid, bytes(body[_MSG_HEAD.size :])))
            elif opcode == _OP_CHANNEL:
                ch = Channel.read(_stream(body))
                scan.channels[ch.id] = ch
            elif opcode == _OP_SCHEMA:
                sc = Schema.read(_stream(body))
                scan.schemas[sc.id] = sc
        except Exception:
            scan.damage.append(Damage(base + pos, n - pos, "unparseable record inside chunk"))
            return pos
        pos = end
    return pos


def _parse_chunk(
    body: memoryview, scan: _Scan, offset: int, *, truncated: bool, declared: int
) -> bool:
    """Read one chunk record body; salvage complete inner records of a truncated one."""
    if len(body) < _CHUNK_HEAD.size + 4:
        scan.damage.append(Damage(offset, len(body) + 9, "truncated chunk header"))
        return False
    t0, t1, usize, crc = _CHUNK_HEAD.unpack_from(body)
    p = _CHUNK_HEAD.size
    (clen,) = struct.unpack_from("<I", body, p)
    p += 4
    if clen > 16 or p + clen + 8 > len(body):
        if not truncated:
            return False
        scan.damage.append(Damage(offset, len(body) + 9, "truncated chunk header", t0, t1))
        return False
    try:
        compression = bytes(body[p : p + clen]).decode()
    except UnicodeDecodeError:
        return False
    if compression not in ("", "zstd", "lz4"):
        return False
    p += clen
    (rlen,) = _U64.unpack_from(body, p)
    p += 8
    if not truncated and p + rlen != len(body):  # a whole chunk's records fill it exactly
        reason = "chunk records do not fill the chunk (corrupt header)"
        scan.damage.append(Damage(offset, declared + 9, reason, t0, t1))
        return True
    records = body[p : p + rlen]
    complete = not truncated and len(records) == rlen
    try:
        if compression == "zstd":
            if complete:
                data = zstandard.ZstdDecompressor().decompress(
                    bytes(records), max_output_size=usize
                )
            else:
                data = zstandard.ZstdDecompressor().decompressobj().decompress(bytes(records))
        elif compression == "lz4":
            import lz4.frame  # type: ignore[import-not-found]

            data = lz4.frame.decompress(bytes(records))
        else:
            data = bytes(records)
    except Exception as exc:
        if not truncated:
            scan.damage.append(
                Damage(offset, declared + 9, f"chunk does not decompress: {exc}", t0, t1)
            )
            return True
        data = b""
    if complete and crc and zlib.crc32(data) != crc:
        before = len(scan.messages)
        _read_inner(data, scan, base=offset, allow_partial=False)
        scan.damage.append(
            Damage(
                offset,
                declared + 9,
                f"chunk CRC mismatch (kept {len(scan.messages) - before} parseable messages)",
                t0,
                t1,
            )
        )
        return True
    before = len(scan.messages)
    used = _read_inner(data, scan, base=offset, allow_partial=not complete)
    if not complete:
        kept = len(scan.messages) - before
        scan.damage.append(
            Damage(
                offset,
                declared + 9 - used,
                f"truncated chunk: kept {kept} complete messages, lost the "
                f"rest ({usize - used} of {usize} uncompressed bytes)",
                t0,
                t1,
            )
        )
    return True


def _resync(raw: bytes, start: int, size: int) -> int | None:
    """Find the next offset >= start holding a plausible, decodable chunk record."""
    buf = memoryview(raw)
    pos = start
    while True:
        pos = raw.find(b"\x06", pos, size)
        if pos < 0 or pos + 9 > size:
            return None
        (length,) = _U64.unpack_from(buf, pos + 1)
        if _CHUNK_HEAD.size + 12 <= length <= size - pos - 9:
            trial = _Scan()
            body = buf[pos + 9 : pos + 9 + length]
            if (
                _parse_chunk(body, trial, pos, truncated=False, declared=length)
                and not trial.damage
            ):
                return pos
        pos += 1


def _scan_file(raw: bytes, size: int) -> _Scan:
    scan = _Scan()
    buf = memoryview(raw)
    pos = 8
    while pos < size:
        if size - pos < 9:
            scan.damage.append(Damage(pos, size - pos, "truncated record header"))
            break
        opcode = buf[pos]
        (length,) = _U64.unpack_from(buf, pos + 1)
        end = pos + 9 + length
        bad = opcode not in _VALID_OPCODES or length > _MAX_RECORD
        if not bad and end > size:
            if opcode == _OP_CHUNK:
                _parse_chunk(buf[pos + 9 : size], scan, pos, truncated=True, declared=length)
            else:
                scan.damage.append(
                    Damage(pos, size - pos, f"truncated record (opcode 0x{opcode:02x})")
                )
            break
        if not bad:
            body = buf[pos + 9 : end]
            try:
                if opcode == _OP_CHUNK:
                    bad = not _parse_chunk(body, scan, pos, truncated=False, declared=length)
                elif opcode in (_OP_SCHEMA, _OP_CHANNEL, _OP_MESSAGE):
                    _read_inner(buf[pos:end], scan, base=pos, allow_partial=False)
                elif opcode == _OP_METADATA:
                    md = Metadata.read(_stream(body))
                    scan.metadata[md.name] = dict(md.metadata)
                elif opcode == _OP_FOOTER:
                    scan.footer = True
                    break
                elif opcode == _OP_DATA_END:
                    pass
            except Exception:
                bad = True
        if bad:
            nxt = _resync(raw, pos + 1, size)
            lost_to = size if nxt is None else nxt
            scan.damage.append(Damage(pos, lost_to - pos, "corrupt data skipped"))
            if nxt is None:
                break
            pos = nxt
            continue
        pos = end
    return scan
