"""The fcu's TCP link to the sim with the lean codec on the per-step HIL messages.

`HilClientLink` is a `TcpClientLink` (same connect/reconnect, counters, recording tap, pymavlink
for everything that is not hot) whose receive path splits clean MAVLink 2 frames itself and
decodes HIL_SENSOR with `fcu.link.hil_codec` (other frames still go through pymavlink, one whole
frame at a time), and whose `send_actuator` packs HIL_ACTUATOR_CONTROLS without pymavlink.
The tap sees every frame in both directions, byte for byte, exactly as before.

`wait_readable(timeout_s)` blocks on the sim socket alone (one registered `poll` object, no
list building per call): the fcu loop sleeps there between lockstep steps.
"""

from __future__ import annotations

import errno
import math
import select
import socket

from fcu.link.hil import actuator_message
from fcu.link.hil_codec import (
    HIL_SENSOR_ID,
    LEAN_DECODE_IDS,
    actuator_frame,
    decode_message,
    decode_sensor_payload,
    split_frames,
)
from fcu.link.transports import Received, TcpClientLink, new_codec

HIL_LOCKSTEP_FLAG = 1  # HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP
ARMED_MODE_FLAG = 128  # MAV_MODE_FLAG_SAFETY_ARMED
_ZERO_CONTROLS = (0.0,) * 16


def actuator_controls(motors) -> list[float]:
    """The 16 HIL_ACTUATOR_CONTROLS.controls: the motor commands, non-finite -> 0, zero tail."""
    controls = list(_ZERO_CONTROLS)
    for i, v in enumerate(motors[:16]):
        controls[i] = v if math.isfinite(v) else 0.0
    return controls


class HilClientLink(TcpClientLink):
    """TCP client to the sim; lean HIL_SENSOR in and HIL_ACTUATOR_CONTROLS out."""

    def __init__(self, name, remote, sysid, compid, *, tap=None) -> None:
        super().__init__(name, remote, sysid, compid, tap=tap)
        self._poller: select.poll | None = None
        self._peer_text = f"{remote[0]}:{remote[1]}"
        self.lean_frames = 0  # frames decoded or encoded by the lean codec (tests, bench)

    def connect(self, timeout_s: float = 1.0) -> bool:
        if not super().connect(timeout_s):
            return False
        sock = self._sock
        assert sock is not None
        for opt in (socket.SO_RCVBUF, socket.SO_SNDBUF):
            sock.setsockopt(socket.SOL_SOCKET, opt, 1 << 20)
        self._poller = select.poll()
        self._poller.register(sock.fileno(), select.POLLIN)
        return True

    def disconnect(self) -> None:
        self._poller = None
        super().disconnect()

    def wait_readable(self, timeout_s: float) -> bool:
        """Block until the sim sent something (or closed), at most `timeout_s`."""
        poller = self._poller
        if poller is None:
            return False
        try:
            return bool(poller.poll(timeout_s * 1000.0))
        except InterruptedError:
            return False

    # -- receiving ---------------------------------------------------------------------------
    # `TcpClientLink.poll` reads the socket and hands each read to `_consume` = `_feed` here.

    def feed(self, data: bytes) -> list[Received]:
        """Parse bytes from the sim as `poll` does (sans-I/O; tests and fuzzing)."""
        out: list[Received] = []
        self._feed(data, out)
        return out

    def _consume(self, data: bytes, out: list[Received]) -> None:
        self._feed(data, out)

    def _feed(self, data: bytes, out: list[Received]) -> None:
        remote = self.remote
        parser = self._parsers.get(remote)
        if getattr(self, "signing", None) is not None or (
            parser is not None and parser.buf_len() > 0
        ):
            # pymavlink holds a partial frame (or the link is signed, which the HIL link never
            # is): it goes on
            self._parse(remote, data, out)
            return
        frames, rest = split_frames(data)
        if frames:
            if parser is None:
                self._parsers[remote] = new_codec(self._sysid, self._compid)
                self.counters.peers_seen.add(self._peer_text)
            counters = self.counters
            tap = self.tap
            for msg_id, start, end in frames:
                raw = data[start:end]
                if msg_id == HIL_SENSOR_ID:
                    msg = decode_sensor_payload(raw[10:-2], (raw[5], raw[6]))
                elif msg_id in LEAN_DECODE_IDS:
                    msg = decode_message(raw)
                else:
                    self._parse(remote, raw, out)  # one whole frame: pymavlink as before
                    continue
                counters.rx_bytes += end - start
                counters.rx_frames += 1
                self.lean_frames += 1
                if tap is not None:
                    tap(self.name, "rx", self._peer_text, raw)
                out.append(Received(msg, raw, remote))  # type: ignore[arg-type]
        if rest < len(data):
            self._parse(remote, data[rest:], out)

    # -- sending -----------------------------------------------------------------------------
    def send_actuator(self, time_us: int, motors, armed: bool) -> None:
        """HIL_ACTUATOR_CONTROLS answering the sensor frame of `time_us` (lockstep flag set)."""
        sock = self._sock
        if sock is None:
            return
        if getattr(self, "signing", None) is not None:  # never on the HIL link; pymavlink signs
            self.send(actuator_message(time_us, motors, armed))
            return
        enc = self._encoder
        raw = actuator_frame(
            time_us,
            actuator_controls(motors),
            ARMED_MODE_FLAG if armed else 0,
            HIL_LOCKSTEP_FLAG,
            enc.seq,
            self._sysid,
            self._compid,
        )
        enc.seq = (enc.seq + 1) % 256
        self.send_raw(raw)

    def send_raw(self, raw: bytes) -> None:
        """Send one already packed frame (counted and tapped like `send`)."""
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
        self._sent(self.remote, raw)
