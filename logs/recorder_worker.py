"""Child process of `FlightRecorder(backend="process")`: runs the `RecordingSink`.

Protocol on stdin: frames of ``<u32 little-endian length><pickle>``; the first is the config
dict, every next one a list of operations (`logs.sink.OP_*`). `OP_FLUSH` and `OP_STATS` are
answered on stdout with one frame holding the stats dict. The chunk is closed at least once
per ``flush_interval_s`` of wall time while data arrives. At end of input (parent closed the
pipe, or died) the file is finished with its summary and footer.

Each wait takes everything the pipe holds into memory, so the recording process keeps no
backlog of its own while this one is busy (what it holds is lost if it is SIGKILLed).

Load shedding: while more than ``decode_shed_bytes`` of input wait (in the pipe, read but not
yet applied, and still unsent in the recording process: the batch's `OP_BACKLOG`), the worker
is behind the flight, and a batch's MAVLink frames are written raw only, without their
/mavlink/decoded/* JSON (counted in the stats' ``shed``).
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import pickle
import select
import signal
import struct
import sys
import termios
import time

from logs.sink import DECODE_SHED_BYTES, OP_BACKLOG, OP_FLUSH, OP_STATS, RecordingSink

_LEN = struct.Struct("<I")
_READ_BYTES = 1 << 20  # one read: the pipe's size (FlightRecorder asks for 1 MiB)
_FILL_BYTES = 4 << 20  # most taken per wait: the pipe is read again after ~0.2 s of work


class _FrameReader:
    """Reads length-prefixed frames from a file descriptor, with a timeout."""

    def __init__(self, fd: int) -> None:
        self.fd = fd
        self.buf = bytearray()
        self.eof = False

    def frames(self) -> list[bytes]:
        out = []
        while len(self.buf) >= _LEN.size:
            (n,) = _LEN.unpack_from(self.buf)
            if len(self.buf) < _LEN.size + n:
                break
            out.append(bytes(self.buf[_LEN.size : _LEN.size + n]))
            del self.buf[: _LEN.size + n]
        return out

    def waiting_bytes(self) -> int:
        """Input received but not yet taken as frames: in the pipe plus in the buffer."""
        try:
            n = struct.unpack("i", fcntl.ioctl(self.fd, termios.FIONREAD, b"\0\0\0\0"))[0]
        except OSError:
            n = 0
        return n + len(self.buf)

    def fill(self, timeout_s: float | None) -> None:
        """Wait up to `timeout_s` for input, then take everything the pipe holds (up to
        `_FILL_BYTES`): the recording process ships into an emptied pipe, so it never keeps
        a backlog of its own while this process is merely busy (lost if it is SIGKILLed)."""
        ready, _, _ = select.select([self.fd], [], [], timeout_s)
        taken = 0
        while ready:
            chunk = os.read(self.fd, _READ_BYTES)
            if not chunk:
                self.eof = True
                return
            self.buf += chunk
            taken += len(chunk)
            if taken >= _FILL_BYTES:
                return
            ready, _, _ = select.select([self.fd], [], [], 0)


def _reply(obj: dict) -> None:
    blob = pickle.dumps(obj)
    sys.stdout.buffer.write(_LEN.pack(len(blob)) + blob)
    sys.stdout.buffer.flush()


RECORDER_CPUS_ENV = "QUADSITL_RECORDER_CPUS"  # set by the launcher: "1" or "1,2,3"


def move_to_recorder_cpus() -> None:
    """Run on the CPUs the launcher set aside for recording, if it named any.

    The launcher pins each sim/fcu pair to one CPU (lockstep: one core holds the pair); this
    process inherits the fcu's pin and would take time from the flight loop on its core. The
    launcher names the other allowed CPUs in $QUADSITL_RECORDER_CPUS; unset (a standalone fcu)
    or unusable, the worker stays where it was started. Linux only; elsewhere a no-op.
    """
    text = os.environ.get(RECORDER_CPUS_ENV, "")
    setter = getattr(os, "sched_setaffinity", None)
    if not text or setter is None:
        return
    try:
        cpus = {int(c) for c in text.split(",") if c.strip()}
        if cpus:
            setter(0, cpus)
    except (ValueError, OSError):
        pass


def main() -> int:
    """Run until stdin closes; exit 0 when the MCAP file was finished cleanly."""
    move_to_recorder_cpus()
    # Ctrl-C / SIGTERM to the process group are the parent's business: it closes the pipe and
    # this process then finishes the file. Only SIGKILL stops it early (losing <= 1 s).
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    reader = _FrameReader(sys.stdin.fileno())
    first = reader.frames()
    while not first and not reader.eof:
        reader.fill(None)
        first = reader.frames()
    if not first:
        return 2
    config = pickle.loads(first[0])
    pending = first[1:]
    sink = RecordingSink(
        config["path"], start_epoch_us=config["start_epoch_us"], metadata=config.get("metadata")
    )
    interval = float(config.get("flush_interval_s", 1.0))
    shed_bytes = int(config.get("decode_shed_bytes", DECODE_SHED_BYTES))
    last_flush = time.monotonic()
    dirty = False
    try:
        while True:
            for i, blob in enumerate(pending):
                ops = pickle.loads(blob)
                control = [op for op in ops if op[0] in (OP_FLUSH, OP_STATS)]
                data = [op for op in ops if op[0] not in (OP_FLUSH, OP_STATS)] if control else ops
                if data:
                    # input not yet written: in the pipe, read but not applied, and what the
                    # recording process still held when it made this batch (OP_BACKLOG)
                    upstream = ops[0][1] if ops and ops[0][0] == OP_BACKLOG else 0
                    backlog = reader.waiting_bytes() + sum(len(b) for b in pending[i + 1 :])
                    backlog += upstream
                    sink.apply(data, decode=backlog <= shed_bytes)
                    dirty = True
                for op in control:
                    if op[0] == OP_FLUSH:
                        sink.flush()
                        last_flush, dirty = time.monotonic(), False
                    _reply(sink.stats())
            pending = []
            now = time.monotonic()
            if dirty and now - last_flush >= interval:
                sink.flush()
                last_flush, dirty = now, False
            if reader.eof:
                break
            reader.fill(max(0.0, interval - (now - last_flush)) if dirty else None)
            pending = reader.frames()
    finally:
        sink.close()
    with contextlib.suppress(OSError):  # parent gone: the file is complete anyway
        _reply(sink.stats())
    return 0


if __name__ == "__main__":
    sys.exit(main())
