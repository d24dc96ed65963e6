"""`gcs relay`: a UDP relay that impairs a MAVLink link (loss, delay, jitter, duplicates, reorder).

Put it between a GCS and the vehicle to see whether a tool survives a bad radio, the way `tc
netem` is used with ArduPilot SITL, but portable and seeded so a failure replays:

    gcs relay --loss 0.3 --delay 50ms --jitter 30ms --duplicate 0.05 --reorder 0.05 \\
        udpin:127.0.0.1:14560 udpin:127.0.0.1:14550

IN is the GCS side (the GCS sends to 14560 and gets its replies from there), OUT the vehicle side
(14550 is where the fcu streams). MAVLink frames are datagrams on UDP, so each datagram is one
unit of impairment, both directions independently.

The model (`Impairment`) is pure: explicit times in seconds, a seeded `numpy.random.Generator`,
no sockets and no clock. The I/O edge (`Relay`) owns two sockets and a sleep-until loop driven by
an injectable clock.
"""

from __future__ import annotations

import argparse
import heapq
import re
import select
import signal
import socket
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

Peer = tuple[str, int]
_RECV_BYTES = 65535
_MAX_WAIT_S = 0.2  # longest select() sleep, so signals and --duration are noticed promptly


@dataclass(frozen=True, slots=True)
class ImpairmentConfig:
    """How one direction of the link misbehaves. Probabilities in [0, 1], times in seconds.

    - `loss`: each datagram is dropped with this probability.
    - `delay_s`, `jitter_s`: a kept datagram is delivered `delay_s + U(-jitter_s, +jitter_s)`
      (never below 0) after it arrived. Jitter alone does not reorder: like a serial radio, an
      in-order datagram is never delivered before the one that arrived ahead of it.
    - `duplicate`: a kept datagram is delivered twice (the copy right after the original).
    - `reorder`: a kept datagram skips the queue and is delivered without delay (netem's
      semantics), overtaking datagrams still in flight. Needs `delay_s > 0` to have an effect.
    """

    loss: float = 0.0
    delay_s: float = 0.0
    jitter_s: float = 0.0
    duplicate: float = 0.0
    reorder: float = 0.0

    def __post_init__(self) -> None:
        for name in ("loss", "duplicate", "reorder"):
            p = getattr(self, name)
            if not (0.0 <= p <= 1.0):
                raise ValueError(f"{name} must be a probability in [0, 1], got {p}")
        for name in ("delay_s", "jitter_s"):
            v = getattr(self, name)
            if not (0.0 <= v < 3600.0):
                raise ValueError(f"{name} must be in [0, 3600) s, got {v}")


@dataclass(slots=True)
class DirectionCounters:
    """What happened to the datagrams of one direction."""

    received: int = 0  # datagrams that arrived at the relay
    forwarded: int = 0  # originals delivered (duplicated copies not included)
    dropped: int = 0  # lost on purpose (`loss`)
    duplicated: int = 0  # extra copies delivered
    reordered: int = 0  # overtaken: delivered after a datagram that arrived later
    undeliverable: int = 0  # due, but the far side has not shown itself yet (udpin, no peer)


@dataclass(order=True, slots=True)
class _Scheduled:
    due_s: float
    order: int  # tie-break: keeps copies and equal times in arrival order
    arrival: int = field(compare=False)
    packet: bytes = field(compare=False)
    copy: bool = field(compare=False)


class Impairment:
    """One direction's impairment: `submit(t, packet)` schedules, `due(t)` hands out deliveries.

    Pure: times are arguments (seconds on any monotonic clock), randomness comes from the given
    generator, so a seed reproduces the exact drop/delay/duplicate/reorder pattern.
    """

    def __init__(self, config: ImpairmentConfig, rng: np.random.Generator) -> None:
        self.config = config
        self.counters = DirectionCounters()
        self._rng = rng
        self._queue: list[_Scheduled] = []
        self._order = 0
        self._arrivals = 0
        self._last_in_order_due_s = -np.inf
        self._highest_delivered = -1

    def submit(self, now_s: float, packet: bytes) -> None:
        """A datagram arrived at `now_s`: drop it or schedule its delivery (and maybe a copy)."""
        c = self.config
        self.counters.received += 1
        arrival = self._arrivals
        self._arrivals += 1
        u_loss, u_reorder, u_dup, u_jitter = self._rng.random(4)
        if u_loss < c.loss:
            self.counters.dropped += 1
            return
        if u_reorder < c.reorder:
            due_s = now_s  # skips the queue
        else:
            delay_s = max(0.0, c.delay_s + (2.0 * u_jitter - 1.0) * c.jitter_s)
            due_s = max(now_s + delay_s, self._last_in_order_due_s)
            self._last_in_order_due_s = due_s
        self._push(due_s, arrival, packet, copy=False)
        if u_dup < c.duplicate:
            self._push(due_s, arrival, packet, copy=True)

    def _push(self, due_s: float, arrival: int, packet: bytes, *, copy: bool) -> None:
        heapq.heappush(self._queue, _Scheduled(due_s, self._order, arrival, packet, copy))
        self._order += 1

    def next_due_s(self) -> float | None:
        """When the next delivery is due, or None if nothing is in flight."""
        return self._queue[0].due_s if self._queue else None

    def in_flight(self) -> int:
        return len(self._queue)

    def due(self, now_s: float) -> list[bytes]:
        """Every datagram due at or before `now_s`, in delivery order; counts them."""
        out: list[bytes] = []
        while self._queue and self._queue[0].due_s <= now_s:
            item = heapq.heappop(self._queue)
            if item.copy:
                self.counters.duplicated += 1
            else:
                self.counters.forwarded += 1
                if item.arrival < self._highest_delivered:
                    self.counters.reordered += 1
                self._highest_delivered = max(self._highest_delivered, item.arrival)
            out.append(item.packet)
        return out


# -- endpoints -----------------------------------------------------------------------------------
@dataclass(frozen=True, slots=True)
class Endpoint:
    """`udpin:HOST:PORT` (bind; reply to whoever last sent) or `udpout:HOST:PORT` (send there)."""

    kind: str
    host: str
    port: int

    @classmethod
    def parse(cls, text: str) -> Endpoint:
        m = re.fullmatch(r"(udpin|udpout):([^:\s]+):(\d{1,5})", text.strip())
        if m is None:
            raise ValueError(f"endpoint {text!r}: expected udpin:HOST:PORT or udpout:HOST:PORT")
        port = int(m.group(3))
        if not (0 <= port <= 65535) or (m.group(1) == "udpout" and port == 0):
            raise ValueError(f"endpoint {text!r}: port out of range")
        return cls(m.group(1), m.group(2), port)

    def open(self) -> tuple[socket.socket, Peer | None]:
        """The socket for this side and the peer known up front (udpout) or None (udpin)."""
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            if self.kind == "udpin":
                sock.bind((self.host, self.port))
                peer = None
            else:
                loopback = self.host in ("127.0.0.1", "localhost")
                sock.bind(("127.0.0.1" if loopback else "0.0.0.0", 0))
                peer = (socket.gethostbyname(self.host), self.port)
        except OSError:
            sock.close()
            raise
        sock.setblocking(False)
        return sock, peer


def parse_duration_s(text: str) -> float:
    """'50ms', '0.05s', '500us' or a bare number of milliseconds -> seconds."""
    m = re.fullmatch(r"\s*(\d+(?:\.\d*)?|\.\d+)\s*(us|ms|s)?\s*", text)
    if m is None:
        raise ValueError(f"duration {text!r}: expected e.g. 50ms, 0.05s or 500us")
    scale = {"us": 1e-6, "ms": 1e-3, "s": 1.0, None: 1e-3}[m.group(2)]
    return float(m.group(1)) * scale


# -- the I/O edge -------------------------------------------------------------------------------
class Relay:
    """Two UDP sockets and two `Impairment`s: GCS side (IN) <-> vehicle side (OUT)."""

    def __init__(
        self,
        gcs_side: Endpoint,
        vehicle_side: Endpoint,
        up: ImpairmentConfig,
        down: ImpairmentConfig,
        *,
        seed: int = 0,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        seq_up, seq_down = np.random.SeedSequence(seed).spawn(2)
        self.uplink = Impairment(up, np.random.default_rng(seq_up))  # GCS -> vehicle
        self.downlink = Impairment(down, np.random.default_rng(seq_down))  # vehicle -> GCS
        self._clock = clock
        self._gcs_sock, self._gcs_peer = gcs_side.open()
        try:
            self._veh_sock, self._veh_peer = vehicle_side.open()
        except OSError:
            self._gcs_sock.close()
            raise
        self._stop = False

    @property
    def gcs_address(self) -> Peer:
        return self._gcs_sock.getsockname()

    @property
    def vehicle_address(self) -> Peer:
        return self._veh_sock.getsockname()

    def stop(self) -> None:
        """Ask `run` to return after the current wait (safe from a signal handler)."""
        self._stop = True

    def run(self, duration_s: float | None = None) -> None:
        """Relay until `stop()` or `duration_s` of the clock have passed."""
        end_s = None if duration_s is None else self._clock() + duration_s
        socks = [self._gcs_sock, self._veh_sock]
        while not self._stop:
            now = self._clock()
            if end_s is not None and now >= end_s:
                return
            nexts = [
                t for t in (self.uplink.next_due_s(), self.downlink.next_due_s()) if t is not None
            ]
            wait_s = _MAX_WAIT_S if not nexts else min(_MAX_WAIT_S, max(0.0, min(nexts) - now))
            try:
                readable, _, _ = select.select(socks, [], [], wait_s)
            except InterruptedError:
                continue
            now = self._clock()
            for sock in readable:
                self._drain(sock, now)
            self._deliver(now)

    def _drain(self, sock: socket.socket, now_s: float) -> None:
        while True:
            try:
                data, peer = sock.recvfrom(_RECV_BYTES)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:  # ICMP port unreachable from an earlier send: UDP shrugs
                continue
            if sock is self._gcs_sock:
                self._gcs_peer = peer
                self.uplink.submit(now_s, data)
            else:
                self._veh_peer = peer
                self.downlink.submit(now_s, data)

    def _deliver(self, now_s: float) -> None:
        for model, sock, peer in (
            (self.uplink, self._veh_sock, self._veh_peer),
            (self.downlink, self._gcs_sock, self._gcs_peer),
        ):
            for packet in model.due(now_s):
                if peer is None:
                    model.counters.undeliverable += 1
                    continue
                try:
                    sock.sendto(packet, peer)
                except OSError:  # nobody listening: that is a lost datagram on UDP too
                    model.counters.undeliverable += 1

    def close(self) -> None:
        self._gcs_sock.close()
        self._veh_sock.close()

    def summary(self) -> str:
        """Counters per direction, one table (printed on exit)."""
        head = f"{'direction':<16}" + "".join(f"{k:>14}" for k in _COUNTER_NAMES)
        rows = [head]
        for name, model in (("gcs->vehicle", self.uplink), ("vehicle->gcs", self.downlink)):
            c = model.counters
            rows.append(f"{name:<16}" + "".join(f"{getattr(c, k):>14}" for k in _COUNTER_NAMES))
        return "\n".join(rows)


_COUNTER_NAMES = ("received", "forwarded", "dropped", "duplicated", "reordered", "undeliverable")


# -- command line -------------------------------------------------------------------------------
def _probability(text: str) -> float:
    try:
        p = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not (0.0 <= p <= 1.0):
        raise argparse.ArgumentTypeError(f"{text!r} is not a probability in [0, 1]")
    return p


def _duration(text: str) -> float:
    try:
        return parse_duration_s(text)
    except ValueError as e:
        raise argparse.ArgumentTypeError(str(e)) from None


def _seed(text: str) -> int:
    try:
        seed = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if seed < 0:
        raise argparse.ArgumentTypeError(f"{text!r}: the seed must be >= 0")
    return seed


def _endpoint(text: str) -> Endpoint:
    try:
        return Endpoint.parse(text)
    except ValueError as e:
        raise argparse.ArgumentTypeError(str(e)) from None


def _one_line_error(parser: argparse.ArgumentParser) -> Callable[[str], Any]:
    def error(message: str) -> Any:
        print(f"{parser.prog}: error: {message}", file=sys.stderr)
        raise SystemExit(2)

    return error


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add `relay` to the gcs command line."""
    p = subparsers.add_parser(
        "relay",
        help="UDP relay that impairs a MAVLink link (loss, delay, jitter, duplicates, reorder)",
        description="Relay UDP datagrams between a GCS (IN) and a vehicle (OUT), impairing both "
        "directions per datagram. Example: gcs relay --loss 0.3 --delay 50ms --jitter 30ms "
        "udpin:127.0.0.1:14560 udpin:127.0.0.1:14550 (point the GCS at 14560; the fcu streams "
        "to 14550). Counters are printed on exit (Ctrl-C).",
    )
    p.error = _one_line_error(p)  # type: ignore[method-assign]
    p.add_argument(
        "gcs_side",
        metavar="IN",
        type=_endpoint,
        help="GCS side: udpin:HOST:PORT (GCS sends here) or udpout:HOST:PORT",
    )
    p.add_argument(
        "vehicle_side",
        metavar="OUT",
        type=_endpoint,
        help="vehicle side: udpin:HOST:PORT (where the fcu streams) or udpout:HOST:PORT",
    )
    p.add_argument("--loss", type=_probability, default=0.0, help="drop probability (0..1)")
    p.add_argument("--delay", type=_duration, default=0.0, help="one-way delay, e.g. 50ms")
    p.add_argument("--jitter", type=_duration, default=0.0, help="delay ± this, uniform, e.g. 30ms")
    p.add_argument("--duplicate", type=_probability, default=0.0, help="duplicate probability")
    p.add_argument(
        "--reorder",
        type=_probability,
        default=0.0,
        help="probability a datagram skips the delay queue (overtakes others)",
    )
    p.add_argument("--seed", type=_seed, default=0, help="random seed (default 0)")
    p.add_argument(
        "--duration",
        type=_duration,
        default=None,
        help="stop after this long (e.g. 60s); default: until Ctrl-C/SIGTERM",
    )
    p.set_defaults(func=_cmd_relay)  # fmt: skip


def _cmd_relay(args: argparse.Namespace) -> int:
    try:
        cfg = ImpairmentConfig(args.loss, args.delay, args.jitter, args.duplicate, args.reorder)
    except ValueError as e:
        print(f"gcs relay: error: {e}", file=sys.stderr)
        return 2
    try:
        relay = Relay(args.gcs_side, args.vehicle_side, cfg, cfg, seed=args.seed)
    except OSError as e:
        print(f"gcs relay: cannot open the sockets: {e.strerror or e}", file=sys.stderr)
        return 1
    previous = {
        s: signal.signal(s, lambda *_: relay.stop()) for s in (signal.SIGINT, signal.SIGTERM)
    }
    g, v = relay.gcs_address, relay.vehicle_address
    print(f"gcs relay: IN {g[0]}:{g[1]} <-> OUT {v[0]}:{v[1]} (loss {cfg.loss}, delay "
          f"{cfg.delay_s * 1e3:g} ms ± {cfg.jitter_s * 1e3:g} ms, duplicate {cfg.duplicate}, "
          f"reorder {cfg.reorder}, seed {args.seed})", flush=True)  # fmt: skip
    try:
        relay.run(args.duration)
    finally:
        for s, h in previous.items():
            signal.signal(s, h)
        relay.close()
        print(relay.summary(), flush=True)
    return 0
