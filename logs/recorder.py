"""FlightRecorder: the one MCAP writer of a quadsitl run, cheap enough for the packet path.

The public calls (`mavlink`, `truth`, ...) only validate and queue. `mavlink`, called for
every frame on every link (tens of thousands per wall second at 25x real time), does no
per-frame tuple, dict or JSON work: it queues the frame as one bytes record, a 12-byte header
(`FRAME_HEADER`: sim time, channel number, length) followed by the exact wire bytes; the
channel (link, direction, peer) is announced once by an `OP_CHANNEL` operation. At shipping
time consecutive records are joined into one `OP_FRAMES` buffer, so a batch of frames costs one
pickled bytes object (about 1 µs per frame in the caller all told: see
tests/bench/bench_recording.py). `frame_writer` gives a link an even cheaper tap (no checks
beyond a dict lookup, no wall-clock read; `tick` ships once per control cycle). Structured values
are snapshotted to JSON bytes by orjson (a few microseconds). Work the worker can do from what
it receives anyway is left to it: `truth_from_link` has it build /sim/truth from the HIL
link's frames (the sim's TRUTH array), so the flight process does nothing per truth sample,
and `internals` hands over controller internals as one JSON object that it splits into
topics. A `RecordingSink` does the real work (MCAP records, pymavlink decoding to JSON,
Foxglove conversion, zstd) and closes a chunk at least once per `flush_interval_s` of wall
time, so a SIGKILL loses at most about that much.

Two backends:
- ``"process"`` (default): the sink runs in a child Python process fed through a pipe, so the
  decoding and compression use the other core instead of the recording process's GIL. The
  queue is shipped every `ship_interval_s` by the *calling* thread itself, with one
  non-blocking pipe write (no second Python thread competing for the GIL with the flight
  loop; a profile showed that contention, not CPU, costing real-time factor on a loaded
  machine). A helper thread only ships when the caller has gone quiet. The flight never
  blocks on the recorder: what the pipe does not take waits in memory, and if the worker
  falls behind, work is shed in this order, counted in `stats["shed"]` and in the file's
  ``quadsitl.recorder`` metadata record:
  1. the worker stops decoding MAVLink to /mavlink/decoded/* (raw frames are still written,
     byte for byte) while its input backlog exceeds `decode_shed_bytes` (what waits in the
     pipe and in the worker, plus what this process still holds unsent: `OP_BACKLOG`);
  2. this process drops truth, controller, gesture and image records while more than
     `backlog_limit_bytes` wait unsent. Raw MAVLink frames, events, STATUSTEXT and home are
     never shed.
  If the recording process is SIGKILLed the child sees end-of-file and still writes a
  complete file (footer included) from everything it received.
- ``"thread"``: the sink runs in the shipper thread of this process (simple, no child, costs
  GIL time; no shedding).

Times are sim time in microseconds (`time_us`); MCAP log_time is
``start_epoch_us * 1000 + time_us * 1000`` ns, so the file follows sim time.
"""

from __future__ import annotations

import collections
import contextlib
import errno
import fcntl
import itertools
import math
import os
import pickle
import select
import struct
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Mapping
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import orjson

from logs.sink import (
    DECODE_SHED_BYTES,
    FRAME_HEADER,
    MAX_FRAME_CHANNELS,
    OP_BACKLOG,
    OP_CHANNEL,
    OP_CONTROLLER,
    OP_CONTROLLERS,
    OP_EVENT,
    OP_FLUSH,
    OP_FRAMES,
    OP_GESTURE,
    OP_HOME,
    OP_IMAGE,
    OP_INTERNALS,
    OP_SHED,
    OP_STATUSTEXT,
    OP_TRUTH,
    OP_TRUTH_LINK,
    RecordingSink,
)
from logs.truth_frames import TruthFromFrames

_DIRECTIONS = frozenset(("rx", "tx"))
_LEN = struct.Struct("<I")
_REPLY_TIMEOUT_S = 30.0
_PIPE_BYTES = 1 << 20  # asked of the kernel for the worker pipe (Linux F_SETPIPE_SZ)
_F_SETPIPE_SZ = 1031
_IOV_BUFFERS = 64  # most buffers one writev takes (Linux IOV_MAX is 1024)
BACKLOG_LIMIT_BYTES = 16 << 20  # unsent bytes beyond which truth/controller/... are dropped
#: Operations the recording process may drop when the worker is far behind, by name.
SHEDDABLE = {OP_TRUTH: "truth", OP_CONTROLLER: "controller", OP_CONTROLLERS: "controller",
             OP_INTERNALS: "internals", OP_GESTURE: "gesture", OP_IMAGE: "image"}  # fmt: skip
_JSON_OPTS = orjson.OPT_SERIALIZE_NUMPY | orjson.OPT_NON_STR_KEYS
# orjson with no options: refuses what only the options allow (numpy, non-str keys), and
# writes everything else byte for byte as with them
_dumps = orjson.dumps
_pack_header = FRAME_HEADER.pack
_monotonic = time.monotonic
_MAX_FRAME_BYTES = (1 << 16) - 1  # the header's length field (MAVLink frames are <= 280 B)


def batch_frames(queued: list) -> list[tuple]:
    """Queue items -> operations: each run of consecutive frame records (bytes, see
    `FRAME_HEADER`) becomes one ``(OP_FRAMES, joined bytes)``; operation tuples pass through.
    Order is kept, so the file interleaves frames and other records as they were recorded."""
    ops: list[tuple] = []
    for is_frame, run in itertools.groupby(queued, bytes.__instancecheck__):
        if is_frame:
            ops.append((OP_FRAMES, b"".join(run)))
        else:
            ops.extend(run)
    return ops


def shed_batch(batch: list[tuple], shed: dict[str, int]) -> list[tuple]:
    """The operations of `batch` that are kept when the worker is far behind; the dropped
    ones (truth, controller, gesture, image: see `SHEDDABLE`) are counted into `shed` by kind.
    Raw MAVLink frames, events, STATUSTEXT and home are always kept, in order."""
    kept = []
    for op in batch:
        kind = SHEDDABLE.get(op[0])
        if kind is None:
            kept.append(op)
        else:  # counted in records: an OP_CONTROLLERS holds op[2] of them
            shed[kind] = shed.get(kind, 0) + (op[2] if op[0] == OP_CONTROLLERS else 1)
    return kept


class RecorderError(RuntimeError):
    """The recorder cannot write (closed, worker died, disk error)."""


def _plain(value: Any) -> Any:
    """Snapshot a value into plain, immutable-by-copy Python data (numpy -> lists/floats)."""
    if isinstance(value, float | int | str | bool) or value is None:
        return value
    tolist = getattr(value, "tolist", None)
    if tolist is not None:  # numpy array or scalar: copies
        return tolist()
    if isinstance(value, Mapping):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    if isinstance(value, bytes | bytearray):
        return bytes(value).hex()
    if hasattr(value, "__dataclass_fields__"):
        return {k: _plain(getattr(value, k)) for k in value.__dataclass_fields__}
    if hasattr(value, "value") and hasattr(value, "name"):  # enum
        return value.name
    raise TypeError(f"cannot record value of type {type(value).__name__}: {value!r}")


def _mapping(values: Any, what: str) -> bytes:
    """Snapshot a mapping (or dataclass) to compact JSON bytes, now: later changes to `values`
    are not recorded. orjson does it in C (numpy arrays, dataclasses, tuples included); values
    it does not take (bytes, non-contiguous arrays, ...) go through `_plain` first."""
    if type(values) is not dict and not (
        isinstance(values, Mapping) or hasattr(values, "__dataclass_fields__")
    ):
        raise TypeError(f"{what} must be a mapping, got {type(values).__name__}")
    try:
        return orjson.dumps(values, option=_JSON_OPTS)
    except TypeError:  # orjson.JSONEncodeError
        return orjson.dumps(_plain(values), option=_JSON_OPTS)


def _check_time(time_us: Any) -> int:
    try:
        t = int(time_us)
    except (TypeError, ValueError, OverflowError):
        raise TypeError(
            f"time_us must be an integer number of microseconds, got {time_us!r}"
        ) from None
    if t < 0 or t != time_us:
        raise ValueError(f"time_us must be a non-negative integer, got {time_us!r}")
    return t


def _frame_bytes(raw: Any) -> bytes:
    if not isinstance(raw, bytearray | memoryview):
        raise TypeError(f"raw must be bytes, got {type(raw).__name__}")
    return bytes(raw)


def _checked_header(time_us: Any, cid: int, raw: bytes) -> bytes:
    """The frame header when the fast pack refused: a clear error, or the header of an
    integral non-int time (``3.0``, numpy integers)."""
    t = _check_time(time_us)
    if len(raw) > _MAX_FRAME_BYTES:
        raise ValueError(f"raw must be one MAVLink frame (<= {_MAX_FRAME_BYTES} bytes), "
                         f"got {len(raw)} bytes")  # fmt: skip
    try:
        return _pack_header(t, cid, len(raw))
    except struct.error:
        raise ValueError(f"time_us {t} is beyond the recorder's 64-bit range") from None


class FlightRecorder:
    """Records one run to one MCAP file. Thread-safe; use as a context manager or `close()`.

    `stats` (dict): messages per topic, decode errors, bytes, `shed` (what load shedding left
    out, by kind: ``decoded_frames``, ``truth``, ``controller``, ...) and ``unsent_bytes``;
    live for the thread backend, refreshed at each `flush()`/`close()` for the process backend
    (this process's own shed counts and ``unsent_bytes`` are always live).
    """

    def __init__(
        self,
        path: Path | str,
        *,
        start_epoch_us: int,
        flush_interval_s: float = 1.0,
        metadata: dict[str, str] | None = None,
        backend: str = "process",
        ship_interval_s: float = 0.05,
        decode_shed_bytes: int = DECODE_SHED_BYTES,
        backlog_limit_bytes: int = BACKLOG_LIMIT_BYTES,
    ) -> None:
        if not (isinstance(flush_interval_s, int | float) and 0 < flush_interval_s <= 1.0):
            raise ValueError(f"flush_interval_s must be in (0, 1] s, got {flush_interval_s!r}")
        if backend not in ("process", "thread"):
            raise ValueError(f"backend must be 'process' or 'thread', got {backend!r}")
        for name, value in (
            ("decode_shed_bytes", decode_shed_bytes),
            ("backlog_limit_bytes", backlog_limit_bytes),
        ):
            if type(value) is not int or value <= 0:
                raise ValueError(f"{name} must be a positive number of bytes, got {value!r}")
        start_epoch_us = _check_time(start_epoch_us)
        self.path = Path(path)
        if self.path.is_dir():
            raise ValueError(f"{self.path} is a directory; use FlightRecorder.in_folder()")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.start_epoch_us = start_epoch_us
        self.flush_interval_s = float(flush_interval_s)
        self.backend = backend
        self._ship_interval_s = min(float(ship_interval_s), self.flush_interval_s / 2)
        # Frame records (bytes) and operation tuples, in call order. A list: appends are atomic
        # from any thread and the one drainer (lock held) takes a prefix with two C calls.
        self._queue: list[bytes | tuple] = []
        self._channels: dict[tuple[str, str, str], int] = {}  # (link, direction, peer) -> number
        self._topic_names: dict[str, str] = {}  # controller names already checked
        self._lock = threading.Lock()  # serialises sink / pipe access
        self._channel_lock = threading.Lock()  # numbering of new frame channels only
        self._closed = False
        self._error: BaseException | None = None
        self._stats: dict[str, Any] = {
            "messages": {},
            "total_messages": 0,
            "decode_errors": 0,
            "bytes": 0,
        }
        self._sink: RecordingSink | None = None
        self._proc: subprocess.Popen[bytes] | None = None
        self._out: collections.deque[bytes | memoryview] = collections.deque()  # unsent frames
        self._out_bytes = 0  # their total size
        self._backlog_limit_bytes = backlog_limit_bytes
        self._shed: dict[str, int] = {}  # ops dropped here (SHEDDABLE kinds), cumulative
        self._shed_sent = 0  # sum of _shed last told to the worker
        # monotonic time the caller ships inline next (never for the thread backend)
        self._next_ship = math.inf if backend == "thread" else 0.0
        self._last_ship = time.monotonic()
        config = {
            "path": os.fspath(self.path),
            "start_epoch_us": start_epoch_us,
            "metadata": dict(metadata or {}),
            "flush_interval_s": self.flush_interval_s,
            "decode_shed_bytes": decode_shed_bytes,
        }
        if backend == "thread":
            self._sink = RecordingSink(self.path, start_epoch_us=start_epoch_us, metadata=metadata)
        else:
            self._proc = self._start_worker(config)
        self._last_flush = time.monotonic()
        self._wake = threading.Event()
        self._shipper = threading.Thread(
            target=self._ship_loop, name="flight-recorder", daemon=True
        )
        self._shipper.start()

    @classmethod
    def in_folder(
        cls, folder: Path | str = "flights", *, start_epoch_us: int | None = None, **kw: Any
    ) -> FlightRecorder:
        """A recorder writing ``<folder>/<UTC start time>.mcap`` (suffix added if taken)."""
        if start_epoch_us is None:
            start_epoch_us = time.time_ns() // 1000
        stamp = datetime.fromtimestamp(start_epoch_us / 1e6, UTC).strftime("%Y-%m-%dT%H-%M-%SZ")
        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        n = 0
        while True:  # claim the name atomically so two recorders never share a file
            path = folder / (f"{stamp}.mcap" if n == 0 else f"{stamp}-{n}.mcap")
            try:
                with open(path, "xb"):
                    break
            except FileExistsError:
                n += 1
        return cls(path, start_epoch_us=start_epoch_us, **kw)

    # -- hot path -----------------------------------------------------------------------
    def mavlink(self, time_us: int, link: str, direction: str, peer: str, raw: bytes) -> None:
        """Record one MAVLink frame exactly as on the wire (`raw`), on `link` in `direction`.

        `direction` is "rx" (received by this process) or "tx" (sent); `peer` is the remote
        address ("127.0.0.1:14550"). Goes to /mavlink/<link>/<direction> and, decoded by
        pymavlink, to /mavlink/decoded/<MSG_NAME>.
        """
        # Per frame: one dict lookup, one header pack, one concatenation, one list append and
        # a clock read (bench_recording: ~1 µs per frame in the caller, shipping included).
        cid = self._channels.get((link, direction, peer))
        if cid is None:
            cid = self._add_channel(link, direction, peer)
        if type(raw) is not bytes:
            raw = _frame_bytes(raw)
        if self._closed:
            raise RecorderError("recorder is closed")
        try:
            header = _pack_header(time_us, cid, len(raw))
        except struct.error:
            header = _checked_header(time_us, cid, raw)
        self._queue.append(header + raw)
        if _monotonic() >= self._next_ship:
            self._ship_inline()

    def frame_writer(
        self, now_us: Callable[[], int], on_error: Callable[[Exception], None]
    ) -> Callable[[str, str, str, bytes], None]:
        """A frame tap ``(link, direction, peer, raw) -> None`` for a link's hot path: records
        like ``mavlink(now_us(), link, direction, peer, raw)`` for ~25 % less CPU than a tap
        calling `mavlink` (bench_recording), and never raises: an error (bad frame, closed
        recorder) goes to `on_error` instead.

        Per frame it does only a dict lookup, one header pack, one concatenation and one list
        append; the first frame of a new channel, a non-bytes frame and anything out of range
        take the checked `mavlink`. It does not ship: call `tick()` once per control cycle
        (the helper thread ships anyway when nobody does)."""
        channels_get = self._channels.get
        queue_append = self._queue.append
        mavlink = self.mavlink
        pack = _pack_header

        def frame(link: str, direction: str, peer: str, raw: bytes) -> None:
            try:
                cid = channels_get((link, direction, peer))
                if cid is not None and type(raw) is bytes:
                    try:
                        queue_append(pack(now_us(), cid, len(raw)) + raw)
                        return
                    except struct.error:
                        pass  # out of range: the checked path says why
                mavlink(now_us(), link, direction, peer, raw)
            except Exception as exc:  # the recorder must never take the caller down
                on_error(exc)

        return frame

    def tick(self) -> None:
        """Ship what is queued if it is due (what `mavlink` and `_put` check per call): the
        flight loop's once-per-cycle call when it records frames through `frame_writer`."""
        if _monotonic() >= self._next_ship:
            self._ship_inline()

    def _add_channel(self, link: str, direction: str, peer: str) -> int:
        """Number a new (link, direction, peer) and queue its `OP_CHANNEL` announcement."""
        if direction not in _DIRECTIONS:
            raise ValueError(f"direction must be 'rx' or 'tx', got {direction!r}")
        if not isinstance(link, str) or not link or "/" in link or link != link.strip():
            raise ValueError(f"link must be a non-empty name without '/' or spaces, got {link!r}")
        if not isinstance(peer, str):
            raise TypeError(f"peer must be a str address, got {type(peer).__name__}")
        if self._closed:
            raise RecorderError("recorder is closed")
        # Two threads meeting the same new peer must not number it twice. A lock of its own:
        # `_lock` may be held by a flush waiting for the worker, and frames never wait.
        with self._channel_lock:
            cid = self._channels.get((link, direction, peer))
            if cid is None:
                cid = len(self._channels)
                if cid >= MAX_FRAME_CHANNELS:
                    raise RecorderError(f"more than {MAX_FRAME_CHANNELS} MAVLink channels")
                self._queue.append((OP_CHANNEL, cid, link, direction, peer))
                self._channels[(link, direction, peer)] = cid
        return cid

    # -- other channels -----------------------------------------------------------------
    def _put(self, op: tuple) -> None:
        if self._closed:
            raise RecorderError("recorder is closed")
        self._queue.append(op)
        if _monotonic() >= self._next_ship:
            self._ship_inline()

    def set_home(self, lat_deg: float, lon_deg: float, alt_m: float) -> None:
        """Home (WGS-84 deg, m AMSL) that NED truth positions are offsets from (for the map)."""
        lat, lon, alt = float(lat_deg), float(lon_deg), float(alt_m)
        if not (-90 <= lat <= 90 and -180 <= lon <= 180 and math.isfinite(alt)):
            raise ValueError(f"invalid home lat/lon/alt: {lat_deg!r}, {lon_deg!r}, {alt_m!r}")
        self._put((OP_HOME, lat, lon, alt))

    def truth(self, time_us: int, truth: Mapping[str, Any]) -> None:
        """Sim ground truth (pos_ned_m, vel_ned_m_s, q_wxyz, omega_frd_rad_s, ...) -> /sim/truth
        plus Foxglove /tf, /sim/pose and (with home or lat_deg/lon_deg keys) /sim/fix in ENU/FLU.
        """
        self._put((OP_TRUTH, _check_time(time_us), _mapping(truth, "truth")))

    def controller(self, time_us: int, name: str, values: Mapping[str, Any]) -> None:
        """Controller internals (setpoints, PID terms) -> /fcu/<name>."""
        self._put(
            (OP_CONTROLLER, _check_time(time_us), self._topic_name(name),
             _mapping(values, "values"))
        )  # fmt: skip

    def controllers(self, time_us: int, topics: Mapping[str, Any]) -> None:
        """Several controllers' internals of one instant -> /fcu/<name> each, as `controller`
        per item, in one snapshot: one queued record for all of them (the fcu's 50 Hz
        internals: ~8 topics of nested dataclasses), each topic's JSON made here by orjson,
        so the worker writes it as it is (no parsing and re-encoding there)."""
        if type(topics) is not dict:
            if not isinstance(topics, Mapping):
                raise TypeError(f"topics must be a mapping, got {type(topics).__name__}")
            topics = dict(topics)
        t = _check_time(time_us)
        blobs = []
        for name, values in topics.items():
            if type(values) is not dict and not (
                isinstance(values, Mapping) or hasattr(values, "__dataclass_fields__")
            ):
                raise TypeError(f"values of {name!r} must be a mapping, got "
                                f"{type(values).__name__}")  # fmt: skip
            blobs.append((self._topic_name(name), _mapping(values, "values")))
        self._put((OP_CONTROLLERS, t, len(blobs), tuple(blobs)))

    def internals(self, time_us: int, values: Any) -> None:
        """A snapshot of controller internals, split into topics by the writer: each member
        whose value is a mapping or dataclass -> /fcu/<key>, the others (numbers, strings,
        tuples) together -> /fcu/state. The same records as `controllers` with that split
        (fcu.app's `_internals_topics`), for one orjson call here and none of the splitting:
        the worker re-encodes each topic (exactly: orjson round-trips floats)."""
        if type(values) is not dict and not isinstance(values, Mapping):
            raise TypeError(f"internals must be a mapping, got {type(values).__name__}")
        try:  # plain data (the fcu's `internals_plain`): orjson without options, ~40 % faster
            blob = _dumps(values)
        except TypeError:  # numpy, non-str keys, ...: the options (same bytes where both work)
            blob = _mapping(values, "internals")
        if type(time_us) is not int or time_us < 0:
            time_us = _check_time(time_us)
        self._put((OP_INTERNALS, time_us, blob))

    def truth_from_link(
        self, link: str, groups: Any, array_name: str = "TRUTH", direction: str = "rx"
    ) -> None:
        """Record /sim/truth (and its Foxglove /tf, /sim/pose, /sim/fix) from the frames of
        `link` in `direction` instead of from `truth` calls: the sim's DEBUG_FLOAT_ARRAY
        `array_name` laid out by `groups` ``((name, size), ...)``, plus lat/lon/alt of its
        HIL_STATE_QUATERNION, one record per HIL_SENSOR step (see `logs.truth_frames`). The
        frames are recorded anyway, so the recording process does no per-sample work."""
        if direction not in _DIRECTIONS:
            raise ValueError(f"direction must be 'rx' or 'tx', got {direction!r}")
        if not isinstance(link, str) or not link or "/" in link:
            raise ValueError(f"link must be a non-empty name without '/', got {link!r}")
        groups = tuple((str(name), int(size)) for name, size in groups)
        TruthFromFrames(groups, array_name)  # raises on a bad layout, here and not in the worker
        self._put((OP_TRUTH_LINK, link, direction, array_name, groups))

    def _topic_name(self, name: Any) -> str:
        """A controller topic name, checked once per name."""
        clean = self._topic_names.get(name) if type(name) is str else None
        if clean is None:
            if not isinstance(name, str) or not name.strip("/") or any(c.isspace() for c in name):
                raise ValueError(f"controller name must be a non-empty topic name, got {name!r}")
            clean = self._topic_names[name] = name.strip("/")
        return clean

    def event(self, time_us: int, kind: str, values: Mapping[str, Any] | None = None) -> None:
        """A discrete event (kind "mode", "arm", "disarm", "failsafe", ...) -> /events."""
        if not isinstance(kind, str) or not kind:
            raise ValueError(f"event kind must be a non-empty string, got {kind!r}")
        self._put((OP_EVENT, _check_time(time_us), kind, _mapping(values or {}, "values")))

    def statustext(self, time_us: int, severity: int, text: str) -> None:
        """A STATUSTEXT (MAV_SEVERITY 0..7) -> /log as foxglove.Log."""
        if not isinstance(severity, int) or not 0 <= severity <= 7:
            raise ValueError(f"severity must be a MAV_SEVERITY 0..7, got {severity!r}")
        if isinstance(text, bytes | bytearray):
            text = bytes(text).decode("utf-8", "replace")
        if not isinstance(text, str):
            raise TypeError(f"text must be str, got {type(text).__name__}")
        self._put((OP_STATUSTEXT, _check_time(time_us), severity, text.rstrip("\x00")))

    def gesture(self, time_us: int, values: Mapping[str, Any]) -> None:
        """Gesture pipeline output (observation, gesture, setpoint) -> /gcs/gesture."""
        self._put((OP_GESTURE, _check_time(time_us), _mapping(values, "values")))

    def image(self, time_us: int, jpeg: bytes, frame_id: str, fmt: str = "jpeg") -> None:
        """A compressed camera frame -> /camera/<frame_id> as foxglove.CompressedImage."""
        if not isinstance(jpeg, bytes | bytearray | memoryview) or len(jpeg) == 0:
            raise ValueError("image data must be non-empty bytes")
        if not isinstance(frame_id, str) or not frame_id or "/" in frame_id:
            raise ValueError(f"frame_id must be a non-empty name without '/', got {frame_id!r}")
        self._put((OP_IMAGE, _check_time(time_us), bytes(jpeg), frame_id, fmt))

    # -- shipping -----------------------------------------------------------------------
    def _drain(self) -> list[tuple]:
        """Take what is queued (lock held), frame records joined into `OP_FRAMES` buffers."""
        q = self._queue
        n = len(q)
        if n == 0:
            return []
        taken = q[:n]
        del q[:n]  # appends made meanwhile (other threads) stay queued, in order
        return batch_frames(taken)

    def _ship(self, *, force_flush: bool) -> None:
        """Hand everything queued to the sink; flush if due (or forced). Caller holds lock."""
        if self._error is not None:
            self._queue.clear()
            self._out.clear()
            self._out_bytes = 0
            return
        now = time.monotonic()
        flush = force_flush or now - self._last_flush >= self.flush_interval_s
        try:
            if self._sink is not None:
                batch = self._drain()
                if batch:
                    self._sink.apply(batch)
                if flush:
                    self._sink.flush()
                    self._stats = self._sink.stats()
            else:
                self._pump(now)
                if force_flush:
                    self._frame([(OP_FLUSH,)])
                    self._write_all()
                    self._stats = self._reply()
            if flush:
                self._last_flush = now
        except BaseException as exc:  # keep the flight going; report at flush/close
            self._error = exc

    def _pump(self, now: float) -> None:
        """Pickle the queue onto the outgoing buffer and give the pipe what it takes now,
        without blocking; shed `SHEDDABLE` ops while the backlog is over its limit. Lock held."""
        self._next_ship = now + self._ship_interval_s
        self._last_ship = now
        batch = self._drain()
        if batch and self._out_bytes > self._backlog_limit_bytes:
            batch = shed_batch(batch, self._shed)
        total_shed = sum(self._shed.values())
        if total_shed != self._shed_sent:
            batch.append((OP_SHED, dict(self._shed)))
            self._shed_sent = total_shed
        if batch and self._out_bytes:
            # the worker counts what still waits here into its backlog (decode shedding): a
            # starved worker otherwise sees only its pipe while megabytes wait in this process,
            # all lost if it is killed (a launcher's stop timeout, SIGKILL)
            batch.insert(0, (OP_BACKLOG, self._out_bytes))
        if batch:
            self._frame(batch)
        self._write_some()

    def _ship_inline(self) -> None:
        """Ship from the caller's thread (process backend): never waits for the lock."""
        if not self._lock.acquire(blocking=False):
            return
        try:
            if self._closed:
                return
            if self._error is not None:
                self._queue.clear()
                self._out.clear()
                self._out_bytes = 0
                return
            try:
                self._pump(time.monotonic())
            except BaseException as exc:  # keep the flight going; report at flush/close
                self._error = exc
        finally:
            self._lock.release()

    def _ship_loop(self) -> None:
        while not self._closed:
            self._wake.wait(self._ship_interval_s)
            self._wake.clear()
            if self._closed:
                break
            with self._lock:
                if self._closed:
                    break
                if self._sink is not None or self._error is not None:
                    self._ship(force_flush=False)
                elif time.monotonic() - self._last_ship >= 2 * self._ship_interval_s or self._out:
                    # the caller went quiet (or the pipe was full): ship for it
                    try:
                        self._pump(time.monotonic())
                    except BaseException as exc:
                        self._error = exc

    def flush(self) -> None:
        """Write everything recorded so far through to the file (a chunk boundary)."""
        with self._lock:
            if self._closed:
                return
            self._ship(force_flush=True)
        self._raise_error()

    def close(self) -> None:
        """Flush, write the MCAP summary and footer, and stop. Idempotent."""
        with self._lock:
            if self._closed:
                return
            if self._sink is not None:
                self._ship(force_flush=False)
            elif self._error is None:
                try:
                    self._pump(time.monotonic())
                    self._write_all()
                except BaseException as exc:
                    self._error = exc
            self._closed = True
            # `frame_writer` taps find no channel from now on, so they take the checked path,
            # which refuses (a closed recorder queues nothing)
            with self._channel_lock:
                self._channels.clear()
            self._wake.set()
            try:
                if self._sink is not None:
                    self._sink.close()
                    self._stats = self._sink.stats()
                elif self._proc is not None:
                    self._stop_worker()
            except BaseException as exc:
                self._error = self._error or exc
        self._shipper.join(timeout=5)
        self._raise_error()

    def _raise_error(self) -> None:
        if self._error is not None:
            raise RecorderError(f"recording to {self.path} failed: {self._error}") from self._error

    def __enter__(self) -> FlightRecorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __del__(self) -> None:  # best effort: never leave a worker behind
        proc = getattr(self, "_proc", None)
        if proc is not None and proc.poll() is None and proc.stdin is not None:
            with contextlib.suppress(OSError):
                proc.stdin.close()

    @property
    def stats(self) -> dict[str, Any]:
        """Messages written per topic, decode errors, bytes (see class docstring)."""
        out = dict(self._stats)
        out["queued"] = len(self._queue)
        out["unsent_bytes"] = self._out_bytes
        shed = dict(out.get("shed", {}))
        shed.update(self._shed)  # this process's counts are live; the worker's at flush
        out["shed"] = shed
        return out

    # -- worker process -----------------------------------------------------------------
    @staticmethod
    def _start_worker(config: dict[str, Any]) -> subprocess.Popen[bytes]:
        root = str(Path(__file__).resolve().parent.parent)
        env = dict(os.environ)
        env["PYTHONPATH"] = root + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
        proc = subprocess.Popen(
            [sys.executable, "-m", "logs.recorder_worker"],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            env=env,
            cwd=root,
        )
        blob = pickle.dumps(config, protocol=pickle.HIGHEST_PROTOCOL)
        assert proc.stdin is not None
        proc.stdin.write(_LEN.pack(len(blob)) + blob)
        proc.stdin.flush()
        fd = proc.stdin.fileno()
        with contextlib.suppress(OSError):  # a bigger pipe rides out worker hiccups
            fcntl.fcntl(fd, _F_SETPIPE_SZ, _PIPE_BYTES)
        os.set_blocking(fd, False)  # from here on written with os.write, never blocking
        return proc

    def _frame(self, ops: list[tuple]) -> None:
        # the length prefix and the pickle go as two buffers of one `writev`: no joined copy
        blob = pickle.dumps(ops, protocol=pickle.HIGHEST_PROTOCOL)
        self._out.append(_LEN.pack(len(blob)))
        self._out.append(blob)
        self._out_bytes += _LEN.size + len(blob)

    def _write_some(self) -> bool:
        """Write what the pipe takes without blocking; True when nothing is left unsent.
        Unsent frames are a queue of buffers, so a large backlog costs no copying per write;
        one `writev` takes up to `_IOV_BUFFERS` of them (a batch is two: length and pickle)."""
        assert self._proc is not None and self._proc.stdin is not None
        out = self._out
        fd = self._proc.stdin.fileno()
        while out:
            try:
                n = os.writev(fd, out if len(out) <= _IOV_BUFFERS else
                              list(itertools.islice(out, _IOV_BUFFERS)))  # fmt: skip
            except BlockingIOError:
                return False
            except InterruptedError:
                continue
            except OSError as exc:
                if exc.errno == errno.EAGAIN:
                    return False
                raise RecorderError(f"recorder worker exited (code {self._proc.poll()})") from exc
            self._out_bytes -= n
            while n:
                head = out[0]
                if n >= len(head):
                    n -= len(head)
                    out.popleft()
                else:
                    out[0] = memoryview(head)[n:]
                    n = 0
        return True

    def _write_all(self, timeout_s: float = _REPLY_TIMEOUT_S) -> None:
        """Write everything unsent, waiting for the worker (flush/close only, never per frame)."""
        assert self._proc is not None and self._proc.stdin is not None
        deadline = time.monotonic() + timeout_s
        while not self._write_some():
            left = deadline - time.monotonic()
            if left <= 0:
                raise RecorderError(f"recorder worker took no data for {timeout_s:.0f} s")
            select.select([], [self._proc.stdin.fileno()], [], min(left, 1.0))

    def _reply(self) -> dict[str, Any]:
        assert self._proc is not None and self._proc.stdout is not None
        head = self._proc.stdout.read(_LEN.size)
        if len(head) < _LEN.size:
            raise RecorderError(f"recorder worker exited (code {self._proc.wait(5)})")
        (n,) = _LEN.unpack(head)
        reply = pickle.loads(self._proc.stdout.read(n))
        if "error" in reply:
            raise RecorderError(reply["error"])
        return reply

    def _stop_worker(self) -> None:
        assert self._proc is not None and self._proc.stdin is not None
        with contextlib.suppress(OSError):
            self._proc.stdin.close()
        try:
            if self._error is None:
                self._stats = self._reply()
            code = self._proc.wait(timeout=_REPLY_TIMEOUT_S)
        finally:
            if self._proc.poll() is None:
                self._proc.kill()
                self._proc.wait()
            if self._proc.stdout is not None:
                self._proc.stdout.close()
        if code != 0:
            raise RecorderError(f"recorder worker exited with code {code}")
