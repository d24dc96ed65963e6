"""Replay a recording's outgoing vehicle traffic to a UDP address with the recorded timing.

Split as the rest of quadsitl: `build_schedule` is pure (frames + speed -> send offsets),
`run_schedule` sends through an injected `send` with an injected clock and sleep, and
`replay_to_udp` wires a real socket. A GCS pointed at the address sees the flight again.
"""

from __future__ import annotations

import math
import socket
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from logs.reader import Recording
from logs.sink import RAW_ENCODING


class ReplayError(ValueError):
    """Bad replay request (no traffic, bad target, bad speed or window)."""


@dataclass(frozen=True, slots=True)
class ScheduledFrame:
    """One frame to send `offset_s` seconds (wall) after replay start."""

    offset_s: float
    log_time_ns: int
    raw: bytes


@dataclass(frozen=True)
class ReplayStats:
    """What a replay sent and how late it was (wall seconds)."""

    frames: int
    duration_s: float
    max_late_s: float


def tx_links(rec: Recording) -> dict[str, int]:
    """Links with outgoing (tx) raw traffic -> frame count."""
    counts = rec.message_counts()
    out: dict[str, int] = {}
    for ch in rec.channels.values():
        if ch.message_encoding == RAW_ENCODING and ch.metadata.get("direction") == "tx":
            link = ch.metadata.get("link", "")
            out[link] = counts.get(ch.topic, 0)
    return out


def choose_link(rec: Recording, link: str | None = None) -> str:
    """The link to replay: `link` if given, else the busiest tx link that carries HEARTBEAT
    to a GCS (not the HIL link to the simulator)."""
    links = tx_links(rec)
    if not links:
        raise ReplayError(f"{rec.path}: no outgoing MAVLink traffic recorded")
    if link is not None:
        if link not in links:
            raise ReplayError(f"link {link!r} has no tx traffic; recorded: {sorted(links)}")
        return link
    with_hb: dict[str, int] = {}
    for _ch, _t, msg in rec.json_messages(topics=["/mavlink/decoded/HEARTBEAT"]):
        head = msg.get("header", {})
        if head.get("direction") == "tx":
            with_hb[head.get("link", "")] = links.get(head.get("link", ""), 0)
    pool = {k: v for k, v in with_hb.items() if k in links} or links
    return max(sorted(pool), key=lambda k: pool[k])


def tx_frames(rec: Recording, link: str) -> list[tuple[int, bytes]]:
    """(log_time_ns, raw) of every frame sent on `link`, in time order."""
    topic = f"/mavlink/{link}/tx"
    return [
        (t, data)
        for ch, t, data in rec.messages(topics=[topic])
        if ch.message_encoding == RAW_ENCODING
    ]


def build_schedule(
    frames: Sequence[tuple[int, bytes]],
    *,
    speed: float = 1.0,
    start_s: float | None = None,
    end_s: float | None = None,
    origin_ns: int | None = None,
) -> list[ScheduledFrame]:
    """Frames (log_time_ns, raw) -> send offsets in wall seconds. Pure.

    `start_s`/`end_s` select a window in seconds after `origin_ns` (default: first frame);
    offsets start at 0 for the first selected frame and are (t - t_first) / speed.
    `speed` = inf sends everything as fast as possible.
    """
    if not (isinstance(speed, int | float) and speed > 0 and not math.isnan(speed)):
        raise ReplayError(f"speed must be > 0, got {speed!r}")
    if not frames:
        return []
    origin = frames[0][0] if origin_ns is None else origin_ns
    lo = -math.inf if start_s is None else origin + start_s * 1e9
    hi = math.inf if end_s is None else origin + end_s * 1e9
    if hi <= lo:
        raise ReplayError(f"empty replay window: start {start_s} s >= end {end_s} s")
    chosen = [(t, raw) for t, raw in frames if lo <= t < hi]
    if not chosen:
        return []
    t_first = chosen[0][0]
    if math.isinf(speed):
        return [ScheduledFrame(0.0, t, raw) for t, raw in chosen]
    return [ScheduledFrame((t - t_first) / 1e9 / speed, t, raw) for t, raw in chosen]


def run_schedule(
    schedule: Sequence[ScheduledFrame],
    send: Callable[[bytes], object],
    *,
    clock: Callable[[], float] = time.monotonic,
    sleep: Callable[[float], object] = time.sleep,
) -> ReplayStats:
    """Send each frame at its offset on `clock` (seconds), sleeping in between."""
    t0 = clock()
    max_late = 0.0
    for item in schedule:
        delay = item.offset_s - (clock() - t0)
        if delay > 0:
            sleep(delay)
        max_late = max(max_late, (clock() - t0) - item.offset_s)
        send(item.raw)
    return ReplayStats(frames=len(schedule), duration_s=clock() - t0, max_late_s=max_late)


def parse_target(target: str) -> tuple[str, int]:
    """ "udpout:HOST:PORT" (or "udp:HOST:PORT", "HOST:PORT") -> (host, port)."""
    text = target
    for prefix in ("udpout:", "udp:"):
        if text.startswith(prefix):
            text = text[len(prefix) :]
            break
    else:
        if ":" in text and text.split(":", 1)[0] in ("tcp", "tcpin", "udpin", "serial"):
            raise ReplayError(f"only UDP output is supported, got {target!r}")
    host, sep, port_s = text.rpartition(":")
    if not sep or not host:
        raise ReplayError(f"target must look like udpout:127.0.0.1:14550, got {target!r}")
    try:
        port = int(port_s)
    except ValueError:
        raise ReplayError(f"bad port in {target!r}") from None
    if not 0 < port < 65536:
        raise ReplayError(f"port out of range in {target!r}")
    return host, port


def replay_to_udp(
    schedule: Sequence[ScheduledFrame],
    target: str,
    *,
    clock: Callable[[], float] = time.monotonic,
    sleep: Callable[[float], object] = time.sleep,
) -> ReplayStats:
    """Send a schedule to a UDP `target` ("udpout:HOST:PORT")."""
    host, port = parse_target(target)
    try:
        addr = socket.getaddrinfo(host, port, type=socket.SOCK_DGRAM)[0]
    except socket.gaierror as exc:
        raise ReplayError(f"cannot resolve {host!r}: {exc}") from exc
    with socket.socket(addr[0], socket.SOCK_DGRAM) as sock:
        return run_schedule(
            schedule, lambda raw: sock.sendto(raw, addr[4]), clock=clock, sleep=sleep
        )
