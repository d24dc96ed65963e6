"""MAVLink transports of the fcu: UDP out, TCP server, stream client — one interface for all.

Every transport is non-blocking and polled by the fcu's loop: `poll()` returns the frames that
arrived since the last call, parsed by pymavlink, each with the raw bytes exactly as received and
the peer it came from; `send(msg)` packs one message and sends it to every peer of the link.
A link keeps one pymavlink parser per peer (byte streams never mix) and one encoder (so the
sequence number counts per link, as ArduPilot's channels do). Malformed input is counted, never
raised. Nothing here knows what the messages mean.

A GCS link may carry MAVLink 2 signing (`fcu.link.signing`, installed with `set_signing`): then
every frame it sends is signed, and a frame that fails the signing gate is counted (unsigned,
bad signature, replay) and never returned by `poll()`. The tap still sees every frame on the
wire, except that SETUP_SIGNING reaches it with the key bytes zeroed (the key is never logged).
"""

from __future__ import annotations

import contextlib
import errno
import socket
from collections.abc import Callable
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from fcu.link.hil_codec import pack_message
from fcu.link.signing import (
    SETUP_SIGNING_ID,
    SigningState,
    Verdict,
    redact_setup_signing,
    unsign_encoder,
)

Peer = tuple[str, int]
#: Where a stream client connects: (host, port) over TCP, or a Unix-domain socket path (str).
StreamAddress = Peer | str
#: Called for every frame on the wire: (link name, "rx"|"tx", peer "host:port" or
#: "unix:/path", raw bytes).
FrameTap = Callable[[str, str, str, bytes], None]

_RECV_BYTES = 65536
#: Largest datagram a corked UDP link sends (several whole frames): within an Ethernet MTU, and
#: within the 2 KiB receive buffer of MAVSDK's UDP connection.
MAX_DATAGRAM_BYTES = 1400


@dataclass(slots=True)
class LinkCounters:
    """What a link has seen; exposed for tests, logs and the fuzzing report."""

    rx_frames: int = 0
    tx_frames: int = 0
    rx_bad: int = 0  # bytes/frames the parser rejected (bad CRC, garbage, truncated)
    rx_bytes: int = 0
    tx_errors: int = 0
    peers_seen: set[str] = field(default_factory=set)
    # MAVLink 2 signing gate (only while signing is on): frames refused, never handled
    rx_unsigned: int = 0  # no signature (RADIO_STATUS / RADIO excepted)
    rx_bad_signature: int = 0  # signed with another key, or altered
    rx_replay: int = 0  # a timestamp already seen on its stream, or a new stream > 1 min old

    @property
    def rx_signing_refused(self) -> int:
        return self.rx_unsigned + self.rx_bad_signature + self.rx_replay


@dataclass(frozen=True, slots=True)
class Received:
    """One parsed frame: the decoded message, its exact bytes and who sent it."""

    msg: mavlink2.MAVLink_message
    raw: bytes
    peer: Peer


def _peer_str(peer: StreamAddress) -> str:
    if type(peer) is str:
        return f"unix:{peer}"
    return f"{peer[0]}:{peer[1]}"


def new_codec(sysid: int, compid: int) -> mavlink2.MAVLink:
    """A pymavlink codec with no file attached (used for both parsing and packing)."""
    mav = mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    mav.robust_parsing = True
    return mav


class Link:
    """Base of all transports: per-peer parsers, one encoder, counters, an optional tap."""

    def __init__(self, name: str, sysid: int, compid: int, tap: FrameTap | None = None) -> None:
        self.name = name
        self.counters = LinkCounters()
        self._encoder = new_codec(sysid, compid)
        self._parsers: dict[Peer, mavlink2.MAVLink] = {}
        self._sysid = sysid
        self._compid = compid
        self.tap = tap
        self.signing: SigningState | None = None  # set by SigningProtocol; never on the HIL link
        self.link_id = 0  # MAVLink 2 signature link id of this link
        self._corked: list[bytes] | None = None  # frames held back by `cork()`, packed

    def set_signing(self, state: SigningState | None, link_id: int) -> None:
        """Sign everything sent and gate everything received with `state` (None: off)."""
        self.signing = state
        self.link_id = link_id & 0xFF
        if state is None:
            unsign_encoder(self._encoder)

    # -- parsing ---------------------------------------------------------------------------
    #: Datagram links: a MAVLink frame never spans two datagrams (MAVLink over UDP sends whole
    #: frames), so bytes of a frame cut short in one datagram are dropped before the next is
    #: parsed instead of swallowing its first frame. Stream links (TCP) keep them.
    datagrams = False

    def _parse(self, peer: Peer, data: bytes, out: list[Received]) -> None:
        parser = self._parsers.get(peer)
        if parser is None:
            parser = self._parsers[peer] = new_codec(self._sysid, self._compid)
            self.counters.peers_seen.add(_peer_str(peer))
        elif self.datagrams and parser.buf_index < len(parser.buf):
            self.counters.rx_bad += 1  # the truncated frame left from the last datagram
            del parser.buf[:]
            parser.buf_index = 0
            parser.expected_length = mavlink2.HEADER_LEN_V1 + 2
        self.counters.rx_bytes += len(data)
        try:
            msgs = parser.parse_buffer(data) or []
        except Exception:  # pymavlink raises on some malformed input even when robust
            self.counters.rx_bad += 1
            return
        signing = self.signing
        for msg in msgs:
            if msg.get_type() == "BAD_DATA":
                self.counters.rx_bad += 1
                continue
            raw = bytes(msg.get_msgbuf())
            self.counters.rx_frames += 1
            msg_id = msg.get_msgId()
            if self.tap is not None:
                logged = redact_setup_signing(raw) if msg_id == SETUP_SIGNING_ID else raw
                self.tap(self.name, "rx", _peer_str(peer), logged)
            if signing is not None:
                verdict = signing.check(raw, msg_id, msg.get_srcSystem(), msg.get_srcComponent())
                if verdict > Verdict.ALLOWED_UNSIGNED:
                    self._refused(verdict)
                    continue
            out.append(Received(msg, raw, peer))

    def _refused(self, verdict: Verdict) -> None:
        if verdict is Verdict.UNSIGNED:
            self.counters.rx_unsigned += 1
        elif verdict is Verdict.BAD_SIGNATURE:
            self.counters.rx_bad_signature += 1
        else:
            self.counters.rx_replay += 1

    def _pack(self, msg: mavlink2.MAVLink_message) -> bytes:
        enc = self._encoder
        signing = self.signing
        if signing is None:  # pymavlink's bytes, framed lean (`pack_message`)
            raw = pack_message(msg, enc.seq, enc.srcSystem, enc.srcComponent)
        else:
            raw = signing.sign(msg, enc, self.link_id)
        enc.seq = (enc.seq + 1) % 256  # pymavlink counts only in send()
        return raw

    def _sent(self, peer: Peer, raw: bytes) -> None:
        self.counters.tx_frames += 1
        if self.tap is not None:
            self.tap(self.name, "tx", _peer_str(peer), raw)

    # -- batching ----------------------------------------------------------------------------
    def cork(self) -> None:
        """Hold back what is sent to every peer (packed at once, in order) until `uncork()`,
        which sends it in as few writes as possible: one datagram per peer (up to
        `MAX_DATAGRAM_BYTES`) instead of one per message. Sends to one peer go at once."""
        if self._corked is None:
            self._corked = []

    def uncork(self) -> None:
        """Send what `cork()` held back (nothing to do if nothing was sent meanwhile)."""
        frames, self._corked = self._corked, None
        if frames:
            self._send_frames(frames)

    def _send_frames(self, frames: list[bytes]) -> None:
        """Send packed frames to every peer (transports that batch override this)."""
        raise NotImplementedError

    # -- interface -------------------------------------------------------------------------
    def poll(self) -> list[Received]:
        raise NotImplementedError

    def send(self, msg: mavlink2.MAVLink_message, peer: Peer | None = None) -> None:
        """Send to one peer, or to every peer of the link when `peer` is None."""
        raise NotImplementedError

    def fileno_list(self) -> list[socket.socket]:
        raise NotImplementedError

    def close(self) -> None:
        raise NotImplementedError


class UdpOutLink(Link):
    """UDP to a fixed target (QGC on 14550), replying also to any peer that talks to us.

    This is ArduPilot SITL's `--out udp:HOST:PORT` and PX4's "remote port": we bind an ephemeral
    (or given) local port, stream to the target, and whoever sends to our port is added as a peer
    so MAVProxy/QGC/MAVSDK talking from elsewhere get the replies too.
    """

    datagrams = True

    def __init__(
        self,
        name: str,
        target: Peer,
        sysid: int,
        compid: int,
        *,
        bind: Peer = ("127.0.0.1", 0),
        tap: FrameTap | None = None,
    ) -> None:
        super().__init__(name, sysid, compid, tap)
        self.target = target
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.setblocking(False)
        self._sock.bind(bind)
        self._peers: list[Peer] = [target]

    @property
    def local_address(self) -> Peer:
        return self._sock.getsockname()

    def poll(self) -> list[Received]:
        out: list[Received] = []
        while True:
            try:
                data, peer = self._sock.recvfrom(_RECV_BYTES)
            except (BlockingIOError, InterruptedError):
                return out
            except ConnectionRefusedError:  # ICMP port unreachable from an earlier send
                continue
            except OSError:
                return out
            if peer in self._peers:
                self._parse(peer, data, out)
                continue
            accepted = len(out)
            self._parse(peer, data, out)
            # A new peer gets our traffic once it has sent one frame we take: while signing is
            # on, a sender without the key (or a spoofed source) is not streamed to.
            if self.signing is None or len(out) > accepted:
                self._peers.append(peer)

    def send(self, msg: mavlink2.MAVLink_message, peer: Peer | None = None) -> None:
        raw = self._pack(msg)
        if peer is None and self._corked is not None:
            self._corked.append(raw)
            return
        for p in self._peers if peer is None else (peer,):
            try:
                self._sock.sendto(raw, p)
            except OSError:  # nobody listening yet (ECONNREFUSED) or buffer full: UDP drops
                self.counters.tx_errors += 1
                continue
            self._sent(p, raw)

    def _send_frames(self, frames: list[bytes]) -> None:
        """Whole frames, several per datagram (MAVLink over UDP allows it; ArduPilot does it),
        each datagram at most `MAX_DATAGRAM_BYTES` (a frame is never split)."""
        chunks: list[list[bytes]] = []
        chunk: list[bytes] = []
        size = 0
        for raw in frames:
            if chunk and size + len(raw) > MAX_DATAGRAM_BYTES:
                chunks.append(chunk)
                chunk, size = [], 0
            chunk.append(raw)
            size += len(raw)
        chunks.append(chunk)
        datagrams = [(c, c[0] if len(c) == 1 else b"".join(c)) for c in chunks]
        sendto, counters = self._sock.sendto, self.counters
        for p in self._peers:
            for chunk, data in datagrams:
                try:
                    sendto(data, p)
                except OSError:  # nobody listening yet or buffer full: the datagram is lost
                    counters.tx_errors += len(chunk)
                    continue
                for raw in chunk:
                    self._sent(p, raw)

    def fileno_list(self) -> list[socket.socket]:
        return [self._sock]

    def close(self) -> None:
        self._sock.close()


TCP_BACKLOG_BYTES = 4 << 20  # per client: bytes queued beyond what its socket took


class TcpServerLink(Link):
    """TCP server (5760, Mission Planner style) with any number of clients.

    Sends never block the flight loop and never cut a frame: what a client's socket does not
    take now waits in that client's backlog (in order) and goes out on the next send or poll.
    Only a client more than `TCP_BACKLOG_BYTES` behind loses frames, whole ones (counted in
    `tx_errors`), like a saturated radio; a COMMAND_ACK behind a burst of telemetry still arrives.
    """

    def __init__(
        self,
        name: str,
        bind: Peer,
        sysid: int,
        compid: int,
        *,
        tap: FrameTap | None = None,
    ) -> None:
        super().__init__(name, sysid, compid, tap)
        self._server = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self._server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self._server.bind(bind)
        self._server.listen(8)
        self._server.setblocking(False)
        self._clients: dict[Peer, socket.socket] = {}
        self._backlog: dict[Peer, bytearray] = {}

    @property
    def local_address(self) -> Peer:
        return self._server.getsockname()

    def _flush(self, peer: Peer, sock: socket.socket) -> bool:
        """Give `peer`'s socket what it takes of its backlog; True when the backlog is empty."""
        pending = self._backlog.get(peer)
        if not pending:
            return True
        try:
            n = sock.send(pending)
        except (BlockingIOError, InterruptedError):
            return False
        except OSError:
            self._drop(peer)
            return False
        del pending[:n]
        return not pending

    def _accept(self) -> None:
        while True:
            try:
                sock, peer = self._server.accept()
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                return
            sock.setblocking(False)
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            self._clients[peer] = sock

    def _drop(self, peer: Peer) -> None:
        self._backlog.pop(peer, None)
        sock = self._clients.pop(peer, None)
        if sock is not None:
            with contextlib.suppress(OSError):
                sock.close()
        self._parsers.pop(peer, None)

    def poll(self) -> list[Received]:
        self._accept()
        out: list[Received] = []
        for peer, sock in list(self._clients.items()):
            if peer in self._backlog:
                self._flush(peer, sock)
            while True:
                try:
                    data = sock.recv(_RECV_BYTES)
                except (BlockingIOError, InterruptedError):
                    break
                except OSError:
                    self._drop(peer)
                    break
                if not data:
                    self._drop(peer)
                    break
                self._parse(peer, data, out)
        return out

    def send(self, msg: mavlink2.MAVLink_message, peer: Peer | None = None) -> None:
        if not self._clients:
            return
        raw = self._pack(msg)
        if peer is None:
            if self._corked is not None:
                self._corked.append(raw)
                return
            for p, sock in list(self._clients.items()):
                self._send_to(p, sock, raw, (raw,))
            return
        sock = self._clients.get(peer)
        if sock is not None:
            self._send_to(peer, sock, raw, (raw,))

    def _send_frames(self, frames: list[bytes]) -> None:
        """Whole frames to every client, one write each (the stream does not care)."""
        if not self._clients:
            return
        data = frames[0] if len(frames) == 1 else b"".join(frames)
        for p, sock in list(self._clients.items()):
            self._send_to(p, sock, data, frames)

    def _send_to(self, p: Peer, sock: socket.socket, data: bytes, frames) -> None:
        """`data` (the whole `frames`, in order) to one client, now or from its backlog."""
        pending = self._backlog.get(p)
        if pending and not self._flush(p, sock):
            if p not in self._clients:
                return  # the flush found it gone
            if len(pending) + len(data) > TCP_BACKLOG_BYTES:
                self.counters.tx_errors += len(frames)  # too far behind: these frames are lost
                return
            pending += data
            for raw in frames:
                self._sent(p, raw)
            return
        try:
            n = sock.send(data)
        except (BlockingIOError, InterruptedError):
            n = 0
        except OSError:
            self._drop(p)
            return
        if n < len(data):  # the rest waits, in order, for the next send or poll
            self._backlog.setdefault(p, bytearray()).extend(data[n:])
        for raw in frames:
            self._sent(p, raw)

    def fileno_list(self) -> list[socket.socket]:
        return [self._server, *self._clients.values()]

    def close(self) -> None:
        for peer in list(self._clients):
            self._drop(peer)
        self._server.close()


class TcpClientLink(Link):
    """Stream client (the HIL link to the sim): TCP to (host, port), or a Unix-domain stream
    socket when `remote` is a path (str). Same bytes either way. Blocking sends; non-blocking
    receives."""

    def __init__(
        self,
        name: str,
        remote: StreamAddress,
        sysid: int,
        compid: int,
        *,
        tap: FrameTap | None = None,
    ) -> None:
        super().__init__(name, sysid, compid, tap)
        self.remote = remote
        self._sock: socket.socket | None = None

    @property
    def connected(self) -> bool:
        return self._sock is not None

    @property
    def unix(self) -> bool:
        """True for a Unix-domain socket link."""
        return type(self.remote) is str

    def describe(self) -> str:
        """The remote as the command line spells it: tcp:HOST:PORT or unix:PATH."""
        return _peer_str(self.remote) if self.unix else f"tcp:{_peer_str(self.remote)}"

    def connect(self, timeout_s: float = 1.0) -> bool:
        """Try once to connect; True on success. The caller retries (wall-clock pacing)."""
        family = socket.AF_UNIX if self.unix else socket.AF_INET
        sock = socket.socket(family, socket.SOCK_STREAM)
        sock.settimeout(timeout_s)
        try:
            sock.connect(self.remote)
        except OSError:
            sock.close()
            return False
        if not self.unix:
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        sock.settimeout(None)  # blocking sends; receives use MSG_DONTWAIT
        self._sock = sock
        self._parsers.clear()
        return True

    def disconnect(self) -> None:
        if self._sock is not None:
            with contextlib.suppress(OSError):
                self._sock.close()
        self._sock = None
        self._parsers.clear()

    def poll(self) -> list[Received]:
        out: list[Received] = []
        sock = self._sock
        while sock is not None:
            try:
                data = sock.recv(_RECV_BYTES, socket.MSG_DONTWAIT)
            except (BlockingIOError, InterruptedError):
                return out
            except OSError:
                self.disconnect()
                return out
            if not data:
                self.disconnect()
                return out
            self._consume(data, out)
            if len(data) < _RECV_BYTES:
                return out  # drained for now; the next poll reads what comes after
        return out

    def _consume(self, data: bytes, out: list[Received]) -> None:
        """Frames in bytes read from the stream (the HIL link overrides this with its fast path)."""
        self._parse(self.remote, data, out)

    def send(self, msg: mavlink2.MAVLink_message, peer: Peer | None = None) -> None:
        sock = self._sock
        if sock is None:
            return
        raw = self._pack(msg)
        try:
            sock.sendall(raw)
        except OSError as exc:
            if exc.errno not in (errno.EPIPE, errno.ECONNRESET):
                self.counters.tx_errors += 1
            self.disconnect()
            return
        self._sent(self.remote, raw)

    def fileno_list(self) -> list[socket.socket]:
        return [] if self._sock is None else [self._sock]

    def close(self) -> None:
        self.disconnect()
