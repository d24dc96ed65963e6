"""The MCAP writing core: turns recorder operations into MCAP channels and messages.

`RecordingSink` owns the `mcap.writer.Writer`. It is driven by batches of operation tuples
(see the ``OP_*`` constants) so the same code runs inside the recording process or in a
separate worker process (see `logs.recorder`). No threads, no clock: callers decide when to
flush. Times in operations are sim time in microseconds; MCAP log_time is
``start_epoch_us * 1000 + time_us * 1000`` nanoseconds.

MAVLink frames arrive in batches (`OP_FRAMES`: packed `FRAME_HEADER` records on channels named
by `OP_CHANNEL`), and every message goes into the open chunk through `MessageAppender`, so the
per-message cost here is decoding and JSON, not record bookkeeping; it also closes the chunks,
compressed at zstd level `ZSTD_LEVEL` (bench_recording prints the worker's CPU per sim second
of the stack). Each MAVLink 2 frame of a known type is checked, unpacked and encoded to its
decoded JSON in one call of its type's `logs.mavlink_json.FrameJson` (the same bytes as the
pymavlink-backed `FrameDecoder` dict through orjson: tests/unit/logs/test_sink_lean.py), the
truth link's HIL frames feed `TruthFromFrames` from that same unpack, and the Foxglove truth
messages are filled into JSON templates.
"""

from __future__ import annotations

import itertools
import math
import os
import struct
import zlib
from collections import defaultdict
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import orjson
import zstandard
from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import Chunk, ChunkIndex, MessageIndex
from mcap.writer import CompressionType, IndexType, Writer

from logs import foxglove_schemas as fox
from logs import frames
from logs.mavlink_json import (
    FrameDecodeError,
    FrameDecoder,
    FrameJson,
    has_message_id,
    has_message_schema,
    message_schema,
)
from logs.truth_frames import TRUTH_MSG_IDS, TruthFromFrames

# Operation codes (first element of every operation tuple).
OP_MAVLINK = 0  # (OP, time_us, link, direction, peer, raw)
OP_TRUTH = 1  # (OP, time_us, values)
OP_CONTROLLER = 2  # (OP, time_us, name, values)
OP_EVENT = 3  # (OP, time_us, kind, values)
OP_STATUSTEXT = 4  # (OP, time_us, severity, text)
OP_GESTURE = 5  # (OP, time_us, values)
OP_IMAGE = 6  # (OP, time_us, data, frame_id, fmt)
OP_HOME = 7  # (OP, lat_deg, lon_deg, alt_m)
OP_FLUSH = 8  # (OP,)  worker protocol only
OP_STATS = 9  # (OP,)  worker protocol only
OP_SHED = 10  # (OP, {kind: count})  what the recording process shed (cumulative totals)
OP_CHANNEL = 11  # (OP, number, link, direction, peer)  names a frame channel for OP_FRAMES
OP_FRAMES = 12  # (OP, records)  MAVLink frames, each a FRAME_HEADER then the raw bytes
OP_CONTROLLERS = 13  # (OP, time_us, n_topics, ((name, JSON), ...)) topics of one instant
OP_TRUTH_LINK = 14  # (OP, link, direction, array_name, groups)  truth from that link's frames
OP_INTERNALS = 15  # (OP, time_us, JSON object)  split into topics here (see _internals)
OP_BACKLOG = 16  # (OP, bytes)  what the recording process still held unsent (worker protocol)

#: Header of one frame record in an OP_FRAMES buffer: sim time (us), channel number (from an
#: earlier OP_CHANNEL), frame length; the exact wire bytes of the frame follow.
FRAME_HEADER = struct.Struct("<QHH")
MAX_FRAME_CHANNELS = 1 << 16

#: Worker input backlog (bytes) beyond which it writes MAVLink raw only (see recorder_worker):
#: about a second of input at 25x real time (~10 MB/s), so a worker that a loaded machine
#: holds back for a moment catches up instead of shedding (the bench prints what was shed).
DECODE_SHED_BYTES = 8 << 20
#: Metadata record holding what the recorder shed to keep up (written at close).
SHED_METADATA = "quadsitl.recorder"

#: Message encoding of raw MAVLink channels (schemaless: data is the exact frame bytes).
RAW_ENCODING = "mavlink"
PROFILE = "quadsitl"
WORLD_FRAME = "map"  # ENU
BODY_FRAME = "base_link"  # FLU
MCAP_CHUNK_SIZE = 4 * 1024 * 1024  # flushes close chunks long before this size
#: zstd level of the recorder's chunks: level 1 compresses them as well as mcap's default 3
#: (4.9:1 on a recorded flight) for about half the CPU (bench_logs).
ZSTD_LEVEL = 1

_JSON_OPTS = orjson.OPT_SERIALIZE_NUMPY | orjson.OPT_NON_STR_KEYS


def dumps(value: Any) -> bytes:
    """JSON-encode for MCAP (compact; numpy arrays/scalars allowed; NaN -> null)."""
    return orjson.dumps(value, option=_JSON_OPTS)


def _infer_schema(title: str, sample: Mapping[str, Any]) -> dict[str, Any]:
    """A permissive JSON schema describing the keys of the first message on a channel."""

    def kind(v: Any) -> dict[str, Any]:
        if isinstance(v, bool):
            return {"type": "boolean"}
        if isinstance(v, int):
            return {"type": "integer"}
        if isinstance(v, float):
            return {"type": ["number", "null"]}
        if isinstance(v, str):
            return {"type": "string"}
        if isinstance(v, list | tuple):
            return {"type": "array", "items": kind(v[0]) if v else {}}
        if isinstance(v, Mapping):
            return {"type": "object", "properties": {str(k): kind(x) for k, x in v.items()}}
        if v is None:
            return {}
        return {"type": ["number", "array", "null"]}  # numpy values

    return {
        "title": title,
        "type": "object",
        "additionalProperties": True,
        "properties": {str(k): kind(v) for k, v in sample.items()},
    }


def _finalize_chunk(writer: Writer) -> None:
    """Close the open chunk and push it to the file.

    `Writer.flush()` is public since mcap 1.3; older releases only have the name-mangled
    private `__finalize_chunk`, used here and nowhere else.
    """
    flush = getattr(writer, "flush", None)
    if flush is not None:
        flush()
    else:  # pragma: no cover - mcap < 1.3
        writer._Writer__finalize_chunk()  # type: ignore[attr-defined]


_MESSAGE_HEAD = struct.Struct("<BQHIQQ")  # MCAP Message record: opcode, length, fields
_OPCODE_MESSAGE = 0x05
_MESSAGE_FIELDS_BYTES = 22  # channel id u16, sequence u32, log time u64, publish time u64
_pack_message_head = _MESSAGE_HEAD.pack
_MAGIC_V2 = 0xFD  # MAVLink 2 start byte
_UNKNOWN_TYPE = ()  # RecordingSink._frame_kinds: a message id the dialect lacks (falsy)


class _MessageIndex(MessageIndex):
    """mcap's MessageIndex record with its (log time, offset) entries packed in one struct
    call instead of two Python writes per entry (the same bytes)."""

    def write(self, stream: RecordBuilder) -> None:
        stream.start_record(Opcode.MESSAGE_INDEX)
        stream.write2(self.channel_id)
        stream.write4(len(self.records) * 16)
        if self.records:
            flat = itertools.chain.from_iterable(self.records)
            stream.write(struct.pack(f"<{2 * len(self.records)}Q", *flat))
        stream.finish_record()


class MessageAppender:
    """`Writer.add_message` for the recorder's rate (thousands of messages per sim second):
    the same Message record, chunk index entry and statistics, written with one struct pack
    and one buffer write per message; message counts and time bounds are kept per batch and
    handed to the writer's chunk builder and statistics by `sync()` (bench_recording).

    It works on the writer's chunk builder and statistics, which mcap keeps private; when they
    are not as expected (another mcap release) it falls back: `append` is then the writer's
    own `add_message`. Every other call into the writer (channels, schemas, metadata, flush,
    finish) must be bracketed by `sync()` before and `refresh()` after, since the writer may
    close the chunk there. tests/unit/logs/test_frame_batching.py checks that both paths write
    the same bytes."""

    def __init__(self, writer: Writer, *, fast: bool = True) -> None:
        self._writer = writer
        self.fast = False
        self._pending: dict[int, list[tuple[int, int]]] = {}  # cid -> index entries not synced
        if fast:
            try:
                self._stats = writer._Writer__statistics  # type: ignore[attr-defined]
                self._chunk = writer._Writer__chunk_builder  # type: ignore[attr-defined]
                self._chunk_size = int(writer._Writer__chunk_size)  # type: ignore[attr-defined]
                self._w_flush = writer._Writer__flush  # type: ignore[attr-defined]
                self._w_records = writer._Writer__record_builder  # type: ignore[attr-defined]
                self._w_stream = writer._Writer__stream  # type: ignore[attr-defined]
                self._w_chunk_indices = writer._Writer__chunk_indices  # type: ignore[attr-defined]
                self._w_crcs = bool(writer._Writer__enable_crcs)  # type: ignore[attr-defined]
                self._w_message_index = bool(
                    writer._Writer__index_types & IndexType.MESSAGE  # type: ignore[attr-defined]
                )
                zstd = writer._Writer__compression == CompressionType.ZSTD  # type: ignore[attr-defined]
                chunk = self._chunk
                self.fast = all(
                    hasattr(chunk, name)
                    for name in ("message_indices", "num_messages", "message_start_time",
                                 "message_end_time", "record_writer")
                ) and hasattr(chunk.record_writer, "_buffer") and all(
                    hasattr(self._stats, name)
                    for name in ("message_count", "message_start_time", "message_end_time",
                                 "channel_message_counts", "chunk_count")
                ) and zstd  # fmt: skip
            except AttributeError:
                self.fast = False
        if self.fast:
            self._zstd = zstandard.ZstdCompressor(level=ZSTD_LEVEL)  # one per sink: not shared
            self.refresh()
        else:
            self.append = self._slow  # type: ignore[method-assign]
            self.append_pair = self._slow_pair  # type: ignore[method-assign]
            self.sync = self.refresh = _nothing  # type: ignore[method-assign]
            self.close_chunk = self._close_chunk_slow  # type: ignore[method-assign]

    def _slow(self, cid: int, log_ns: int, data: bytes) -> None:
        self._writer.add_message(cid, log_ns, data, log_ns)

    def _slow_pair(self, cid: int, data: bytes, cid2: int, data2: bytes, log_ns: int) -> None:
        self._writer.add_message(cid, log_ns, data, log_ns)
        self._writer.add_message(cid2, log_ns, data2, log_ns)

    def append_pair(self, cid: int, data: bytes, cid2: int, data2: bytes, log_ns: int) -> None:
        """`append(cid, log_ns, data)` then `append(cid2, log_ns, data2)` in one call (a
        frame and its decoded JSON: the worker's every frame)."""
        pending = self._pending
        buf = self._buf
        index = pending.get(cid)
        if index is None:
            index = pending[cid] = []
        index.append((log_ns, buf.tell()))
        buf.write(_pack_message_head(_OPCODE_MESSAGE, _MESSAGE_FIELDS_BYTES + len(data), cid, 0,
                                     log_ns, log_ns) + data)  # fmt: skip
        at = buf.tell()
        if at > self._chunk_size:  # as mcap's writer: the chunk may close between the two
            self.close_chunk()  # (a new chunk buffer and a new pending dict)
            buf, pending = self._buf, self._pending
            at = buf.tell()
        index = pending.get(cid2)
        if index is None:
            index = pending[cid2] = []
        index.append((log_ns, at))
        buf.write(_pack_message_head(_OPCODE_MESSAGE, _MESSAGE_FIELDS_BYTES + len(data2), cid2,
                                     0, log_ns, log_ns) + data2)  # fmt: skip
        if buf.tell() > self._chunk_size:
            self.close_chunk()

    def append(self, cid: int, log_ns: int, data: bytes) -> None:
        """One message on channel `cid`, log and publish time `log_ns`, sequence 0 (the time
        bounds are taken from the index entries at `sync`)."""
        buf = self._buf
        at = buf.tell()
        index = self._pending.get(cid)
        if index is None:
            index = self._pending[cid] = []
        index.append((log_ns, at))
        buf.write(_pack_message_head(_OPCODE_MESSAGE, _MESSAGE_FIELDS_BYTES + len(data), cid, 0,
                                     log_ns, log_ns) + data)  # fmt: skip
        if buf.tell() > self._chunk_size:
            self.close_chunk()

    def sync(self) -> None:
        """Hand the pending messages' counts, time bounds and index entries to the writer's
        chunk builder and statistics (before any other writer call)."""
        pending = self._pending
        if not pending:
            return
        t0 = min(min(entries) for entries in pending.values())[0]
        t1 = max(max(entries) for entries in pending.values())[0]
        n = 0
        st = self._stats
        chunk = self._chunk
        indices = chunk.message_indices
        counts = st.channel_message_counts
        for cid, entries in pending.items():
            counts[cid] += len(entries)
            n += len(entries)
            index = indices.get(cid)
            if not index:
                index = indices[cid] = _MessageIndex(channel_id=cid, records=[])
            index.records += entries
        if st.message_count == 0 or t0 < st.message_start_time:
            st.message_start_time = t0
        if t1 > st.message_end_time:
            st.message_end_time = t1
        st.message_count += n
        if chunk.num_messages == 0 or t0 < chunk.message_start_time:
            chunk.message_start_time = t0
        if t1 > chunk.message_end_time:
            chunk.message_end_time = t1
        chunk.num_messages += n
        self._pending = {}

    def refresh(self) -> None:
        """Pick up the chunk buffer again (after any writer call: it may have closed the chunk
        and started a new buffer)."""
        self._buf = self._chunk.record_writer._buffer

    def _close_chunk_slow(self) -> None:
        _finalize_chunk(self._writer)

    def close_chunk(self) -> None:
        """Close the open chunk and write it (Chunk and MessageIndex records, chunk index), as
        mcap's own `Writer` does but compressed at zstd level `ZSTD_LEVEL` (mcap uses 3: 1.6x
        the CPU for the same ratio on recorder chunks). The stream is not flushed."""
        self.sync()
        chunk = self._chunk
        if chunk.num_messages == 0:
            return
        self._stats.chunk_count += 1
        data = chunk.end()
        compressed = self._zstd.compress(data)
        record = Chunk(
            compression="zstd",
            data=compressed,
            message_start_time=chunk.message_start_time,
            message_end_time=chunk.message_end_time,
            uncompressed_crc=zlib.crc32(data) if self._w_crcs else 0,
            uncompressed_size=len(data),
        )
        builder = self._w_records
        self._w_flush()
        chunk_start = self._w_stream.tell()
        record.write(builder)
        chunk_length = builder.count
        index = ChunkIndex(
            message_start_time=record.message_start_time,
            message_end_time=record.message_end_time,
            chunk_start_offset=chunk_start,
            chunk_length=chunk_length,
            message_index_offsets={},
            message_index_length=0,
            compression="zstd",
            compressed_size=len(compressed),
            uncompressed_size=record.uncompressed_size,
        )
        self._w_flush()
        index_start = self._w_stream.tell()
        if self._w_message_index:
            for cid, message_index in chunk.message_indices.items():
                index.message_index_offsets[cid] = index_start + builder.count
                message_index.write(builder)
        index.message_index_length = builder.count
        self._w_flush()
        self._w_chunk_indices.append(index)
        chunk.reset()
        self.refresh()


def _nothing() -> None:
    return None


class RecordingSink:
    """Writes one MCAP file from operation batches. Single-threaded; call `close()` once."""

    def __init__(
        self,
        path: Path | str,
        *,
        start_epoch_us: int,
        metadata: Mapping[str, str] | None = None,
        fast_messages: bool = True,
    ) -> None:
        self.path = Path(path)
        self.start_epoch_ns = int(start_epoch_us) * 1000
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._stream = open(self.path, "wb", buffering=1 << 20)  # noqa: SIM115 - see close()
        self._writer = Writer(
            self._stream, chunk_size=MCAP_CHUNK_SIZE, compression=CompressionType.ZSTD
        )
        self._writer.start(profile=PROFILE, library="quadsitl.logs")
        meta = {"start_epoch_us": str(int(start_epoch_us)), "time_base": "sim"}
        meta.update({str(k): str(v) for k, v in (metadata or {}).items()})
        self._writer.add_metadata("quadsitl", meta)
        self._decoder = FrameDecoder()
        self._appender = MessageAppender(self._writer, fast=fast_messages)
        self._append = self._appender.append
        self._schemas: dict[str, int] = {}
        self._raw_channels: dict[tuple[str, str, str], int] = {}
        self._frame_channels: dict[int, tuple[str, str, str]] = {}  # OP_CHANNEL numbers
        self._frame_routes: dict[int, tuple] = {}  # see _frame_route
        # (link, direction) whose frames carry the sim's truth (OP_TRUTH_LINK), and its reader
        self._truth_link: tuple[str, str] | None = None
        self._truth_frames: TruthFromFrames | None = None
        self._decoded_routes: dict[str, tuple[int, str]] = {}  # see _decoded_route
        # MAVLink 2 message id bytes -> FrameJson (values, json, decoded cid, topic, msgid,
        # encode), or _UNKNOWN_TYPE
        self._frame_kinds: dict[bytes, tuple] = {}
        self._internals_routes: dict[str, tuple[int, str]] = {}  # see _internals_topic
        self._json_channels: dict[str, int] = {}
        self._home: tuple[float, float, float] | None = None
        self.counts: dict[str, int] = defaultdict(int)
        self.decode_errors = 0
        self.op_errors = 0
        self.last_op_error = ""
        self.shed_decoded = 0  # raw frames written without their /mavlink/decoded/* JSON
        self.shed_upstream: dict[str, int] = {}  # ops the recording process dropped (OP_SHED)
        self._closed = False

    # -- registration -------------------------------------------------------------------
    def _schema(self, name: str, data: bytes) -> int:
        sid = self._schemas.get(name)
        if sid is None:
            self._appender.sync()
            sid = self._writer.register_schema(name, "jsonschema", data)
            self._appender.refresh()
            self._schemas[name] = sid
        return sid

    def _json_channel(self, topic: str, schema_name: str, schema: dict[str, Any] | None) -> int:
        cid = self._json_channels.get(topic)
        if cid is None:
            data = fox.schema_bytes(schema_name) if schema is None else dumps(schema)
            sid = self._schema(schema_name, data)
            self._appender.sync()
            cid = self._writer.register_channel(topic, "json", sid)
            self._appender.refresh()
            self._json_channels[topic] = cid
        return cid

    def _raw_channel(self, link: str, direction: str, peer: str) -> int:
        key = (link, direction, peer)
        cid = self._raw_channels.get(key)
        if cid is None:
            self._appender.sync()
            cid = self._writer.register_channel(
                f"/mavlink/{link}/{direction}",
                RAW_ENCODING,
                0,
                {"link": link, "direction": direction, "peer": peer, "protocol": "mavlink"},
            )
            self._appender.refresh()
            self._raw_channels[key] = cid
        return cid

    def _write(self, cid: int, topic: str, log_ns: int, data: bytes) -> None:
        self._append(cid, log_ns, data)
        self.counts[topic] += 1

    def _write_json(
        self, topic: str, schema_name: str, schema: dict[str, Any] | None, log_ns: int, value: Any
    ) -> None:
        cid = self._json_channel(topic, schema_name, schema)
        self._append(cid, log_ns, dumps(value))
        self.counts[topic] += 1

    # -- operations ---------------------------------------------------------------------
    def apply(self, ops: Iterable[tuple], *, decode: bool = True) -> None:
        """Write a batch of operations, in order. One bad operation never stops the recording:
        it is counted in `op_errors` (reason in `last_op_error`) and the rest is written.

        ``decode=False`` is the load-shedding mode of a sink that has fallen behind: MAVLink
        frames are still written raw, byte for byte, but not decoded to /mavlink/decoded/*
        (the costly part); each such frame is counted in `shed_decoded`.
        """
        for op in ops:
            try:
                if op[0] == OP_FRAMES:
                    self._frames(op[1], decode)
                elif not decode and op[0] == OP_MAVLINK:
                    self._mavlink_raw(*op[1:])
                    self.shed_decoded += 1
                else:
                    self._apply_one(op)
            except Exception as exc:
                self._op_failed(exc)

    def _op_failed(self, exc: Exception) -> None:
        self.op_errors += 1
        self.last_op_error = f"{type(exc).__name__}: {exc}"

    def _frames(self, records: bytes, decode: bool) -> None:
        """Write an OP_FRAMES buffer: every record raw, and decoded unless shedding. A record
        on an unannounced channel is counted as an op error and skipped; a truncated tail
        (which the recorder never produces) ends the buffer as one op error.

        The worker's hottest loop (every frame of the flight): what `_mavlink` does, with the
        channels of each frame channel looked up once, and each MAVLink 2 frame of a known
        type checked, unpacked and encoded to its decoded JSON by its type's `FrameJson` (the
        truth link's HIL frames feed `TruthFromFrames` from the same unpack); anything else
        takes `_decode_frame`, the pymavlink-backed decoder."""
        unpack = FRAME_HEADER.unpack_from
        head = FRAME_HEADER.size
        routes = self._frame_routes
        kinds = self._frame_kinds
        append = self._append
        append_pair = self._appender.append_pair
        counts = self.counts
        base_ns = self.start_epoch_ns
        truth_ids = TRUTH_MSG_IDS
        end = len(records)
        at = 0
        while at < end:
            if end - at < head:
                raise ValueError(f"truncated frame record at byte {at} of {end}")
            time_us, fcid, n = unpack(records, at)
            at += head
            raw = records[at : at + n]
            at += n
            if len(raw) != n:
                raise ValueError(f"truncated frame ({len(raw)} of {n} bytes) at the buffer end")
            try:
                route = routes.get(fcid)
                if route is None:
                    route = self._frame_route(fcid)
                raw_cid, raw_topic, link, direction, truth = route
                log_ns = base_ns + time_us * 1000
                kind = kinds.get(raw[7:10]) if n >= 12 and raw[0] == _MAGIC_V2 else None
                if decode and kind and (truth is None or kind[4] not in truth_ids):
                    try:  # the common case: the frame and its JSON in one go
                        data = kind[5](raw, link, direction)
                    except Exception:  # never the raw frame lost: see _decode_frame's verdict
                        data = None
                    if data is not None:
                        append_pair(raw_cid, raw, kind[2], data, log_ns)
                        counts[raw_topic] += 1
                        counts[kind[3]] += 1
                        continue
                append(raw_cid, log_ns, raw)
                counts[raw_topic] += 1
                if not decode:
                    if truth is not None:
                        self._truth_frame(truth, raw)
                    self.shed_decoded += 1
                    continue
                if kind is _UNKNOWN_TYPE:  # an id this dialect lacks: pymavlink fails it too
                    self.decode_errors += 1
                    continue
                data = None
                if kind is not None and truth is not None and kind[4] in truth_ids:
                    values = kind[0](raw)  # the truth reader takes the same unpacked values
                    if values is not None:
                        self._truth_values(truth, kind[4], values)
                        data = kind[1](values, link, direction)
                if data is None:  # not lean: MAVLink 1, a new type, a bad CRC or length, ...
                    self._decode_frame(raw, link, direction, log_ns, truth)
                    continue
                append(kind[2], log_ns, data)
                counts[kind[3]] += 1
            except Exception as exc:
                self._op_failed(exc)

    def _decode_frame(
        self, raw: bytes, link: str, direction: str, log_ns: int, truth: TruthFromFrames | None
    ) -> None:
        """A frame that has no lean `FrameJson` route yet: its truth (on the truth link) and
        decoded JSON the reference way (`FrameDecoder`, pymavlink for anything not lean). The
        first frame of a type that `FrameJson` takes makes that type's route."""
        if truth is not None:
            self._truth_frame(truth, raw)
        try:
            name, fields = self._decoder.decode(raw)
        except FrameDecodeError:
            self.decode_errors += 1
            self._note_unknown_type(raw)
            return
        target = self._decoded_routes.get(name)
        if target is None:
            if not has_message_schema(name):  # e.g. UNKNOWN_436: not in the dialect
                self.decode_errors += 1
                self._note_unknown_type(raw)
                return
            target = self._decoded_route(name)
        header = fields["header"]
        header["link"] = link
        header["direction"] = direction
        self._append(target[0], log_ns, dumps(fields))
        self.counts[target[1]] += 1
        if len(raw) >= 12 and raw[0] == _MAGIC_V2 and raw[7:10] not in self._frame_kinds:
            lean = FrameJson.build(int.from_bytes(raw[7:10], "little"))
            if lean is not None and lean.values(raw) is not None:  # the lean path takes it
                self._frame_kinds[raw[7:10]] = (
                    lean.values, lean.json, *target, lean.msgid, lean.encode
                )  # fmt: skip

    def _note_unknown_type(self, raw: bytes) -> None:
        """A MAVLink 2 frame whose message id the dialect lacks fails to decode whatever its
        bytes: later frames of that id are counted as decode errors at once."""
        if len(raw) >= 12 and raw[0] == _MAGIC_V2 and not has_message_id(raw[7:10]):
            self._frame_kinds[raw[7:10]] = _UNKNOWN_TYPE

    def _truth_values(self, reader: TruthFromFrames, msg_id: int, values: tuple) -> None:
        """`_truth_frame` for a frame `FrameJson` has checked and unpacked."""
        try:
            sample = reader.feed_values(msg_id, values)
            if sample is not None:
                self._truth(*sample)
        except Exception as exc:
            self._op_failed(exc)

    def _frame_route(self, fcid: int) -> tuple[int, str, str, str, TruthFromFrames | None]:
        """(raw channel id, raw topic, link, direction, truth reader or None) of an OP_CHANNEL
        frame channel."""
        channel = self._frame_channels.get(fcid)
        if channel is None:
            raise ValueError(f"frame on channel {fcid}, which no OP_CHANNEL named")
        link, direction, peer = channel
        truth = self._truth_frames if self._truth_link == (link, direction) else None
        route = (self._raw_channel(link, direction, peer), f"/mavlink/{link}/{direction}",
                 link, direction, truth)  # fmt: skip
        self._frame_routes[fcid] = route
        return route

    def _decoded_route(self, name: str) -> tuple[int, str]:
        """(channel id, topic) of /mavlink/decoded/<name>, registered with its schema."""
        topic = f"/mavlink/decoded/{name}"
        cid = self._json_channels.get(topic)
        if cid is None:
            schema = message_schema(name)
            schema["properties"]["header"]["properties"].update(
                {"link": {"type": "string"}, "direction": {"type": "string"}}
            )
            cid = self._json_channel(topic, f"mavlink.{name}", schema)
        self._decoded_routes[name] = (cid, topic)
        return cid, topic

    def _json_value(
        self, topic: str, schema_name: str, log_ns: int, values: Mapping[str, Any] | bytes
    ) -> None:
        """A JSON message whose schema is inferred from its first value; `values` may arrive
        already encoded (bytes from the recorder's snapshot), then it is written as is."""
        cid = self._json_channels.get(topic)
        if cid is None:
            sample = orjson.loads(values) if isinstance(values, bytes) else values
            if not isinstance(sample, Mapping):
                raise TypeError(f"{topic}: values must be a JSON object")
            cid = self._json_channel(topic, schema_name, _infer_schema(schema_name, sample))
        data = values if isinstance(values, bytes) else dumps(values)
        self._append(cid, log_ns, data)
        self.counts[topic] += 1

    def _apply_one(self, op: tuple) -> None:
        code = op[0]
        if code == OP_MAVLINK:
            self._mavlink(*op[1:])
        elif code == OP_TRUTH:
            self._truth(op[1], op[2])
        elif code == OP_CONTROLLER:
            name = op[2]
            self._json_value(f"/fcu/{name}", f"quadsitl.fcu.{name}", self._log_ns(op[1]), op[3])
        elif code == OP_CHANNEL:
            self._frame_channels[int(op[1])] = (str(op[2]), str(op[3]), str(op[4]))
            self._frame_routes.pop(int(op[1]), None)
        elif code == OP_CONTROLLERS:
            log_ns = self._log_ns(op[1])
            topics = op[3]
            if isinstance(topics, bytes):  # one JSON object of all topics
                topics = orjson.loads(topics)
                if not isinstance(topics, dict):
                    raise TypeError("controllers: values must be a JSON object of topics")
                topics = topics.items()
            for name, values in topics:  # values: JSON bytes as the recorder made them
                try:
                    self._json_value(f"/fcu/{name}", f"quadsitl.fcu.{name}", log_ns, values)
                except Exception as exc:  # one bad topic never loses the others
                    self._op_failed(exc)
        elif code == OP_INTERNALS:
            self._internals(self._log_ns(op[1]), op[2])
        elif code == OP_TRUTH_LINK:
            self._truth_frames = TruthFromFrames(op[4], op[3])
            self._truth_link = (str(op[1]), str(op[2]))
            self._frame_routes.clear()  # routes pick up the truth reader again
        elif code == OP_BACKLOG:
            pass  # for the worker's load shedding (recorder_worker); nothing to write
        elif code == OP_SHED:
            self.shed_upstream = {str(k): int(v) for k, v in op[1].items()}
        elif code == OP_EVENT:
            extra = orjson.loads(op[3]) if isinstance(op[3], bytes) else op[3]
            value = {"kind": op[2], **extra}
            self._write_json("/events", "quadsitl.Event", _EVENT_SCHEMA, self._log_ns(op[1]), value)
        elif code == OP_STATUSTEXT:
            log_ns = self._log_ns(op[1])
            msg = fox.log(
                fox.time_ns_to_stamp(log_ns), fox.mav_severity_to_log_level(op[2]), op[3], "fcu"
            )
            self._write_json("/log", "foxglove.Log", None, log_ns, msg)
        elif code == OP_GESTURE:
            self._json_value("/gcs/gesture", "quadsitl.Gesture", self._log_ns(op[1]), op[2])
        elif code == OP_IMAGE:
            log_ns = self._log_ns(op[1])
            msg = fox.compressed_image(fox.time_ns_to_stamp(log_ns), op[3], op[2], op[4])
            self._write_json(f"/camera/{op[3]}", "foxglove.CompressedImage", None, log_ns, msg)
        elif code == OP_HOME:
            self._home = (float(op[1]), float(op[2]), float(op[3]))
            self._appender.sync()
            self._writer.add_metadata(
                "home",
                {
                    "lat_deg": repr(self._home[0]),
                    "lon_deg": repr(self._home[1]),
                    "alt_m": repr(self._home[2]),
                },
            )
            self._appender.refresh()
        else:
            raise ValueError(f"unknown recorder operation {code!r}")

    def _internals(self, log_ns: int, blob: bytes) -> None:
        """An `OP_INTERNALS` snapshot: one JSON object whose object-valued members are topics
        /fcu/<key> of their own and whose other members (numbers, strings, arrays) go together
        to /fcu/state, last. Each topic's JSON is re-encoded by orjson, which round-trips
        floats exactly: the bytes are those the recording process would have written."""
        values = orjson.loads(blob)
        if not isinstance(values, dict):
            raise TypeError("internals: values must be a JSON object")
        routes = self._internals_routes
        append = self._append
        counts = self.counts
        scalars = {}
        for name, value in values.items():
            if type(value) is dict:
                route = routes.get(name)
                if route is None:
                    self._internals_topic(name, log_ns, value)
                else:
                    append(route[0], log_ns, dumps(value))
                    counts[route[1]] += 1
            else:
                scalars[name] = value
        route = routes.get("state")
        if route is None:
            self._internals_topic("state", log_ns, scalars)
        else:
            append(route[0], log_ns, dumps(scalars))
            counts[route[1]] += 1

    def _internals_topic(self, name: str, log_ns: int, value: dict) -> None:
        """One topic of a snapshot, its name checked; once written, its (channel id, topic)
        is kept in `_internals_routes`, so later snapshots write it with no checks."""
        try:
            if not name.strip("/") or any(c.isspace() for c in name):
                raise ValueError(f"controller name must be a non-empty topic name, got {name!r}")
            clean = name.strip("/")
            topic = f"/fcu/{clean}"
            self._json_value(topic, f"quadsitl.fcu.{clean}", log_ns, dumps(value))
            self._internals_routes[name] = (self._json_channels[topic], topic)
        except Exception as exc:  # one bad topic never loses the others
            self._op_failed(exc)

    def _log_ns(self, time_us: int) -> int:
        return self.start_epoch_ns + time_us * 1000

    def _mavlink_raw(self, time_us: int, link: str, direction: str, peer: str, raw: bytes) -> int:
        log_ns = self.start_epoch_ns + time_us * 1000
        topic = f"/mavlink/{link}/{direction}"
        self._write(self._raw_channel(link, direction, peer), topic, log_ns, raw)
        if self._truth_frames is not None and self._truth_link == (link, direction):
            self._truth_frame(self._truth_frames, raw)
        return log_ns

    def _truth_frame(self, reader: TruthFromFrames, raw: bytes) -> None:
        """Feed one frame of the truth link to its reader; write the record it completes.
        A failure is an op error of its own: the frame's decoded JSON is still written."""
        try:
            sample = reader.feed(raw)
            if sample is not None:
                self._truth(*sample)
        except Exception as exc:
            self._op_failed(exc)

    def _mavlink(self, time_us: int, link: str, direction: str, peer: str, raw: bytes) -> None:
        log_ns = self._mavlink_raw(time_us, link, direction, peer, raw)
        try:
            name, fields = self._decoder.decode(raw)
        except FrameDecodeError:
            self.decode_errors += 1
            return
        if not has_message_schema(name):  # e.g. UNKNOWN_436: an id this dialect lacks
            self.decode_errors += 1
            return
        fields["header"]["link"] = link
        fields["header"]["direction"] = direction
        cid, topic = self._decoded_routes.get(name) or self._decoded_route(name)
        self._write(cid, topic, log_ns, dumps(fields))

    def _truth(self, time_us: int, values: Mapping[str, Any] | bytes) -> None:
        log_ns = self._log_ns(time_us)
        self._json_value("/sim/truth", "quadsitl.SimTruth", log_ns, values)
        if isinstance(values, bytes):
            values = orjson.loads(values)
        pos = values.get("pos_ned_m")
        q = values.get("q_wxyz")
        if pos is None or q is None:
            return
        try:
            pos_enu = frames.ned_to_enu(pos)
            q_enu = frames.quat_ned_frd_to_enu_flu(q)
        except (ValueError, TypeError):
            return  # truth JSON is kept; no Foxglove pose for an invalid attitude
        # the three Foxglove messages as fox.frame_transform / pose_in_frame / location_fix
        # with dumps would write them (`_TF_JSON`...: their JSON with the numbers left out),
        # the numbers encoded by one orjson call: 100 Hz in the worker (bench_logs)
        sec, nsec = divmod(log_ns, 1_000_000_000)
        e, n, u = pos_enu
        w, x, y, z = q_enu
        parts = tuple(dumps((sec, nsec, e, n, u, x, y, z, w))[1:-1].split(b","))
        cid = self._json_channels.get("/tf") or self._json_channel(
            "/tf", "foxglove.FrameTransform", None
        )
        self._append(cid, log_ns, _TF_JSON % parts)
        self.counts["/tf"] += 1
        cid = self._json_channels.get("/sim/pose") or self._json_channel(
            "/sim/pose", "foxglove.PoseInFrame", None
        )
        self._append(cid, log_ns, _POSE_JSON % parts)
        self.counts["/sim/pose"] += 1
        if "lat_deg" in values and "lon_deg" in values:
            lat, lon = float(values["lat_deg"]), float(values["lon_deg"])
            alt = float(values.get("alt_amsl_m", values.get("alt_m", math.nan)))
        elif self._home is not None:
            lat, lon, alt = frames.ned_to_geodetic(pos, *self._home)
        else:
            return
        cid = self._json_channels.get("/sim/fix") or self._json_channel(
            "/sim/fix", "foxglove.LocationFix", None
        )
        fix = (parts[0], parts[1], *dumps((lat, lon, alt))[1:-1].split(b","))
        self._append(cid, log_ns, _FIX_JSON % fix)
        self.counts["/sim/fix"] += 1

    # -- lifecycle ----------------------------------------------------------------------
    def flush(self) -> None:
        """Close the current chunk and write it through to the OS (survives SIGKILL)."""
        if self._closed:
            return
        self._appender.close_chunk()
        _finalize_chunk(self._writer)  # nothing left to close: pushes the stream
        self._appender.refresh()
        self._stream.flush()

    def close(self) -> None:
        """Write the summary and footer, close the file. Idempotent."""
        if self._closed:
            return
        self._closed = True
        self._appender.close_chunk()
        self._writer.add_metadata(SHED_METADATA, {k: str(v) for k, v in self.shed().items()})
        self._writer.finish()
        self._stream.flush()
        self._stream.close()

    def shed(self) -> dict[str, int]:
        """What was shed to keep up: raw frames left undecoded here, ops dropped upstream."""
        return {"decoded_frames": self.shed_decoded, **self.shed_upstream}

    def stats(self) -> dict[str, Any]:
        """Messages written per topic, decode errors and bytes written so far."""
        try:
            size = self.path.stat().st_size if self._closed else self._stream.tell()
        except (OSError, ValueError):
            size = 0
        return {
            "messages": dict(self.counts),
            "total_messages": sum(self.counts.values()),
            "decode_errors": self.decode_errors,
            "op_errors": self.op_errors,
            "last_op_error": self.last_op_error,
            "bytes": int(size),
            "shed": self.shed(),
            "path": os.fspath(self.path),
        }


def _stamped_json(*items: bytes) -> bytes:
    """A %-template of a Foxglove message's JSON: its timestamp's sec and nsec, then `items`
    (JSON text, ``%b`` where a number goes). %-signs of names are escaped."""
    return b'{"timestamp":{"sec":%b,"nsec":%b},' + b"".join(items) + b"}"


def _name(text: str) -> bytes:
    return orjson.dumps(text).replace(b"%", b"%%")


#: What dumps(fox.frame_transform(stamp, WORLD_FRAME, BODY_FRAME, (x, y, z), (w, x, y, z)))
#: writes, the numbers (sec, nsec, x, y, z, qx, qy, qz, qw) left out as %b
#: (tests/unit/logs/test_sink_lean.py compares them over random values).
_TF_JSON = _stamped_json(
    b'"parent_frame_id":', _name(WORLD_FRAME), b',"child_frame_id":', _name(BODY_FRAME),
    b',"translation":{"x":%b,"y":%b,"z":%b},"rotation":{"x":%b,"y":%b,"z":%b,"w":%b}',
)  # fmt: skip
#: dumps(fox.pose_in_frame(stamp, WORLD_FRAME, position, q)), the same numbers as `_TF_JSON`.
_POSE_JSON = _stamped_json(
    b'"frame_id":', _name(WORLD_FRAME),
    b',"pose":{"position":{"x":%b,"y":%b,"z":%b},"orientation":{"x":%b,"y":%b,"z":%b,"w":%b}}',
)  # fmt: skip
#: dumps(fox.location_fix(stamp, BODY_FRAME, lat, lon, alt)): sec, nsec, lat, lon, alt.
_FIX_JSON = _stamped_json(
    b'"frame_id":', _name(BODY_FRAME), b',"latitude":%b,"longitude":%b,"altitude":%b',
    b',"position_covariance":[' + b",".join([b"0.0"] * 9) + b'],"position_covariance_type":0',
)  # fmt: skip

_EVENT_SCHEMA: dict[str, Any] = {
    "title": "quadsitl.Event",
    "description": "Mode changes, arming and other discrete events; `kind` says which.",
    "type": "object",
    "additionalProperties": True,
    "properties": {"kind": {"type": "string"}},
}
