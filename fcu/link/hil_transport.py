"""The fcu's stream link to the sim (TCP or Unix socket) with a lean per-step receive path.

`HilClientLink` is a `TcpClientLink` (same connect/reconnect, counters, recording tap, pymavlink
for everything that is not hot). The fcu loop reads it with `receive()` + `next_frame()`:

- `receive(wait)` is one `recv_into` a preallocated buffer: blocking up to `recv_timeout_s`
  (the socket's SO_RCVTIMEO, so the lockstep wait is that one syscall, no `poll` before it), or
  only what is there;
- `next_frame(decoder, on_other)` walks the buffered bytes frame by frame while they are clean
  MAVLink 2 (whole, unsigned, known id, good CRC) and has the decoder unpack each HIL message
  in place in the buffer (`HilDecoder.sensor_from` / `feed_from`) — no pymavlink message
  objects, no `Received`, no payload copies — returning at the first HIL_SENSOR with its
  `SensorFrame` (the rest stays buffered, so a frame's cycle runs before anything after it is
  decoded). Everything else (other message types, MAVLink 1, signed frames, bad CRCs, garbage)
  goes to pymavlink from that byte on, exactly as a plain pymavlink link would parse it, and
  comes out through `decoder.feed` / `on_other(rx)`;
- `await_frame(decoder, on_other)` is the lockstep loop's one call per cycle: what is buffered,
  else one blocking `receive`; a receive that holds exactly one clean HIL_SENSOR (three steps
  in four: the 100 Hz messages come with the others) is checked and decoded without the walk.

The tap sees every frame in both directions, byte for byte; counters count as pymavlink's
path counts. `send_actuator` packs HIL_ACTUATOR_CONTROLS without pymavlink, in place into one
preallocated buffer (`fcu.link.hil_codec.ActuatorFramer`), and sends it from there.
`poll()` (the `Link` interface: `Received` objects, all pymavlink) still works, but a caller
uses either it or `receive`/`next_frame`, not both.
"""

from __future__ import annotations

import errno
import math
import socket
import struct
from collections import deque
from collections.abc import Callable

from fastcrc.crc16 import mcrf4xx

from fcu.core.sensors import SensorFrame
from fcu.link.hil import HIL_SENSOR_ID, WIRE_IDS, HilDecoder, actuator_message
from fcu.link.hil_codec import CRC_EXTRA_BYTES, MAGIC_V2, ActuatorFramer
from fcu.link.transports import FrameTap, Received, StreamAddress, TcpClientLink, new_codec

HIL_LOCKSTEP_FLAG = 1  # HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP
ARMED_MODE_FLAG = 128  # MAV_MODE_FLAG_SAFETY_ARMED
_ZERO_CONTROLS = (0.0,) * 16
_ZERO_TAIL_4 = (0.0,) * 12
_MAX_FRAME = 280  # a MAVLink 2 frame with signature
_SENSOR_CRC_EXTRA = CRC_EXTRA_BYTES[HIL_SENSOR_ID]
assert HIL_SENSOR_ID < 256  # the fast path in `await_frame` reads the id's low byte only
RX_BUFFER_BYTES = 1 << 16
#: Default wall time `receive(wait=True)` blocks for (the fcu's lockstep wait).
RECV_TIMEOUT_S = 0.02


def actuator_controls(motors) -> list[float]:
    """The 16 HIL_ACTUATOR_CONTROLS.controls: the motor commands, non-finite -> 0, zero tail."""
    if len(motors) == 4:  # a quad: every cycle
        m0, m1, m2, m3 = motors
        isfinite = math.isfinite
        if isfinite(m0) and isfinite(m1) and isfinite(m2) and isfinite(m3):
            return [m0, m1, m2, m3, *_ZERO_TAIL_4]
    controls = list(_ZERO_CONTROLS)
    for i, v in enumerate(motors[:16]):
        controls[i] = v if math.isfinite(v) else 0.0
    return controls


class HilClientLink(TcpClientLink):
    """Stream client to the sim; lean HIL receive into `SensorFrame`s, lean actuator answer."""

    def __init__(
        self,
        name: str,
        remote: StreamAddress,
        sysid: int,
        compid: int,
        *,
        tap: FrameTap | None = None,
        recv_timeout_s: float = RECV_TIMEOUT_S,
    ) -> None:
        super().__init__(name, remote, sysid, compid, tap=tap)
        self.recv_timeout_s = recv_timeout_s
        self._buf = bytearray(RX_BUFFER_BYTES)
        self._view = memoryview(self._buf)
        self._start = 0  # buf[_start:_end] holds bytes not parsed yet
        self._end = 0
        self._pending: deque[Received] = deque()  # parsed by pymavlink, not handed out yet
        self._pymavlink_partial = False  # pymavlink holds part of a frame: it gets what follows
        self._seen = False  # a frame came from this connection's peer (its parser exists)
        self._peer_text = self.describe().removeprefix("tcp:")
        self.lean_frames = 0  # frames decoded or encoded by the lean codec (tests, bench)
        self._framer = ActuatorFramer(sysid, compid)

    def connect(self, timeout_s: float = 1.0) -> bool:
        if not super().connect(timeout_s):
            return False
        sock = self._sock
        assert sock is not None
        for opt in (socket.SO_RCVBUF, socket.SO_SNDBUF):
            sock.setsockopt(socket.SOL_SOCKET, opt, 1 << 20)
        timeout_us = max(1, round(self.recv_timeout_s * 1e6))
        timeval = struct.pack("ll", *divmod(timeout_us, 10**6))
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVTIMEO, timeval)
        self._reset_receive()
        return True

    def disconnect(self) -> None:
        self._reset_receive()
        super().disconnect()

    def _reset_receive(self) -> None:
        self._start = self._end = 0
        self._pending.clear()
        self._pymavlink_partial = False
        self._seen = False

    # -- receiving ---------------------------------------------------------------------------
    def receive(self, wait: bool) -> bool:
        """Read once from the sim into the buffer: blocking up to `recv_timeout_s` if `wait`,
        else only what has arrived. False if nothing came; a closed or failed link is
        disconnected (the runtime reconnects)."""
        sock = self._sock
        if sock is None:
            return False
        end = self._end
        if self._start == end:  # all parsed: start over at the front
            self._start = self._end = end = 0
        elif end > RX_BUFFER_BYTES - _MAX_FRAME:
            end = self._compact()
            if end == RX_BUFFER_BYTES:
                return True  # full of unparsed bytes (`next_frame` was not called): parse first
        try:
            n = sock.recv_into(self._view[end:], 0, 0 if wait else socket.MSG_DONTWAIT)
        except (BlockingIOError, InterruptedError):
            return False  # SO_RCVTIMEO ran out, or nothing there
        except OSError:
            self.disconnect()
            return False
        if not n:
            self.disconnect()
            return False
        self._end = end + n
        return True

    def feed_bytes(self, data: bytes) -> None:
        """Buffer bytes as `receive` does, without a socket (tests, fuzzing, benchmarks)."""
        end = self._end
        if end + len(data) > RX_BUFFER_BYTES:
            end = self._compact()
        if end + len(data) > RX_BUFFER_BYTES:
            raise ValueError(f"{len(data)} bytes do not fit the receive buffer")
        self._buf[end : end + len(data)] = data
        self._end = end + len(data)

    def _compact(self) -> int:
        start, end = self._start, self._end
        self._buf[: end - start] = self._buf[start:end]
        self._start, self._end = 0, end - start
        return self._end

    def next_frame(
        self, decoder: HilDecoder, on_other: Callable[[Received], None]
    ) -> SensorFrame | None:
        """The next sensor frame in what was received, or None when the buffer holds none.

        Messages before it update `decoder` (GPS, truth, battery, ESC telemetry) or, when the
        decoder does not take them (PARAM_VALUE, ...), go to `on_other` one by one, in order.
        """
        pending = self._pending
        while True:
            while pending:
                rx = pending.popleft()
                frame = decoder.feed(rx)
                if frame is not None:
                    return frame
                if rx.msg.get_msgId() not in WIRE_IDS:
                    on_other(rx)
            if self._start == self._end:
                self._start = self._end = 0
                return None
            if not self._pymavlink_partial and self.signing is None:
                frame = self._walk(decoder)
                if frame is not None:
                    return frame
                if pending:
                    continue  # a frame pymavlink parsed: hand it out before walking on
                if self._start == self._end or self._clean_start():
                    return None  # all walked, or the rest of a clean frame is on its way
            # Not clean MAVLink 2 from here (or pymavlink holds a partial frame): pymavlink takes
            # the rest, as a plain pymavlink link would from this frame boundary.
            data = bytes(self._view[self._start : self._end])
            self._start = self._end = 0
            self._pymavlink(data)
            if not pending:
                return None

    def await_frame(
        self, decoder: HilDecoder, on_other: Callable[[Received], None]
    ) -> SensorFrame | None:
        """The next sensor frame: from what is buffered (`next_frame`), else from one
        `receive(True)`. None if none came: nothing within `recv_timeout_s`, a closed link, or
        only part of a frame or other messages. The lockstep loop's one call per cycle (the
        buffer is usually empty: straight to the receive)."""
        if self._start != self._end or self._pending:
            frame = self.next_frame(decoder, on_other)
            if frame is not None:
                return frame
        if not self.receive(True):
            return None
        # The usual lockstep step: the buffer holds exactly one clean HIL_SENSOR (unsigned
        # MAVLink 2, good CRC) from a peer already seen. `_walk` in short: checked, counted,
        # tapped and decoded here; anything else is walked as usual.
        buf, end = self._buf, self._end
        if (
            self._start == 0
            and end == buf[1] + 12
            and buf[7] == HIL_SENSOR_ID
            and buf[0] == MAGIC_V2
            and not (buf[2] or buf[8] or buf[9])
            and self._seen
            and self.signing is None
            and not self._pymavlink_partial
            and mcrf4xx(_SENSOR_CRC_EXTRA, mcrf4xx(self._view[1 : end - 2]))
            == (buf[end - 2] | (buf[end - 1] << 8))
        ):
            self._start = end
            counters = self.counters
            counters.rx_bytes += end
            counters.rx_frames += 1
            self.lean_frames += 1
            if self.tap is not None:
                self.tap(self.name, "rx", self._peer_text, bytes(buf[:end]))
            return decoder.sensor_from(buf, 10, end - 12)
        return self.next_frame(decoder, on_other)

    def _pymavlink(self, data: bytes) -> None:
        """Parse `data` with the link's pymavlink parser into `_pending`."""
        self._parse(self.remote, data, self._pending)
        self._pymavlink_partial = self._parsers[self.remote].buf_len() > 0

    def _walk(self, decoder: HilDecoder) -> SensorFrame | None:
        """Decode whole, clean MAVLink 2 frames from `_start` on, up to the first HIL_SENSOR
        (its frame is returned). Stops early at anything else, with `_start` on that byte; a
        clean frame of a message the decoder does not take goes to pymavlink (`_pending`).
        HIL_SENSOR (every cycle) is unpacked straight from the buffer; the counters are
        written once per walk."""
        buf, view, crc_extra, tap = self._buf, self._view, CRC_EXTRA_BYTES, self.tap
        i, end = self._start, self._end
        frame = None
        frames = nbytes = 0
        # MAVLink 2: a 10-byte header (magic, len, incompat, compat, seq, sysid, compid, 3-byte
        # msgid), the payload, a 2-byte CRC; `len` is buf[i + 1]
        while i + 10 <= end:
            if buf[i] != MAGIC_V2 or buf[i + 2] != 0:
                break
            fend = i + buf[i + 1] + 12
            if fend > end:
                break  # the rest of this frame is still on its way
            msg_id = buf[i + 7] | (buf[i + 8] << 8) | (buf[i + 9] << 16)
            extra = crc_extra.get(msg_id)
            if extra is None or mcrf4xx(extra, mcrf4xx(view[i + 1 : fend - 2])) != (
                buf[fend - 2] | (buf[fend - 1] << 8)
            ):
                break
            self._start = fend
            if msg_id not in WIRE_IDS:  # one whole frame of another message: pymavlink
                self._pymavlink(bytes(view[i:fend]))
                break
            if not self._seen:
                self._seen = True
                if self.remote not in self._parsers:
                    self._parsers[self.remote] = new_codec(self._sysid, self._compid)
                self.counters.peers_seen.add(self._peer_text)
            frames += 1
            nbytes += fend - i
            if tap is not None:
                tap(self.name, "rx", self._peer_text, bytes(view[i:fend]))
            if msg_id == HIL_SENSOR_ID:
                frame = decoder.sensor_from(buf, i + 10, fend - i - 12)
                if frame is not None:
                    break
            else:
                decoder.feed_from(msg_id, buf, i + 10, fend - i - 12)
            i = fend
        if frames:
            counters = self.counters
            counters.rx_bytes += nbytes
            counters.rx_frames += frames
            self.lean_frames += frames
        return frame

    def _clean_start(self) -> bool:
        """True if the bytes at `_start` can still become a clean MAVLink 2 frame."""
        buf, i, n = self._buf, self._start, self._end - self._start
        if buf[i] != MAGIC_V2 or (n > 2 and buf[i + 2] != 0):
            return False
        if n < 10:
            return True
        msg_id = buf[i + 7] | (buf[i + 8] << 8) | (buf[i + 9] << 16)
        return i + buf[i + 1] + 12 > self._end and msg_id in CRC_EXTRA_BYTES

    # -- sending -----------------------------------------------------------------------------
    def send_actuator(self, time_us: int, motors, armed: bool) -> None:
        """HIL_ACTUATOR_CONTROLS answering the sensor frame of `time_us` (lockstep flag set),
        packed in place (`ActuatorFramer`) and sent from that buffer."""
        sock = self._sock
        if sock is None:
            return
        if self.signing is not None:  # never on the HIL link; pymavlink signs
            self.send(actuator_message(time_us, motors, armed))
            return
        enc = self._encoder
        seq = enc.seq
        mode = ARMED_MODE_FLAG if armed else 0
        if len(motors) == 4:  # a quad: every cycle
            m0, m1, m2, m3 = motors
            isfinite = math.isfinite
            if isfinite(m0) and isfinite(m1) and isfinite(m2) and isfinite(m3):
                raw = self._framer.quad(time_us, m0, m1, m2, m3, mode, HIL_LOCKSTEP_FLAG, seq)
            else:
                raw = self._framer.controls(
                    time_us, actuator_controls(motors), mode, HIL_LOCKSTEP_FLAG, seq
                )
        else:
            raw = self._framer.controls(
                time_us, actuator_controls(motors), mode, HIL_LOCKSTEP_FLAG, seq
            )
        enc.seq = (seq + 1) & 0xFF
        self.send_raw(raw)

    def send_raw(self, raw: bytes | memoryview) -> None:
        """Send one already packed frame (counted and tapped like `send`); the tap gets bytes
        (a copy of a view into a reused buffer, the bytes object itself otherwise)."""
        sock = self._sock
        if sock is None:
            return
        try:
            sock.sendall(raw)
        except OSError as exc:
            if exc.errno not in (errno.EPIPE, errno.ECONNRESET):
                self.counters.tx_errors += 1
            self.disconnect()
            return
        self.lean_frames += 1
        self.counters.tx_frames += 1  # `_sent`, with the peer text made once
        if self.tap is not None:
            self.tap(self.name, "tx", self._peer_text, bytes(raw))
