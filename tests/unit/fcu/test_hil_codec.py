"""The fcu's lean HIL codec against pymavlink, byte for byte and field for field.

Encoding: HIL_ACTUATOR_CONTROLS from `actuator_frame` / `HilClientLink.send_actuator` equals
pymavlink's `msg.pack(mav)` bytes. Decoding: a byte stream of everything a sim may send (every
HIL message, NaN fields, trimmed payloads, parameters, MAVLink 1 frames, signed frames, bad
CRCs, garbage, truncated frames), cut into random chunks, gives through `HilClientLink.feed`
exactly what the plain pymavlink link parser gives: same frames in the same order, same raw
bytes, same field values (bit for bit, NaN included), same counters.
"""

from __future__ import annotations

import math
import socket
import struct

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from fcu.link.hil import actuator_message
from fcu.link.hil_codec import actuator_frame, decode_message, split_frames, x25_crc
from fcu.link.hil_transport import HilClientLink, actuator_controls
from fcu.link.transports import Link

NAN = float("nan")
REMOTE = ("127.0.0.1", 4560)


class _PymavlinkLink(Link):
    """The reference: the link parser as it was (pymavlink for every byte)."""

    def __init__(self) -> None:
        super().__init__("hil", 1, 1)

    def feed(self, data: bytes) -> list:
        out: list = []
        self._parse(REMOTE, data, out)
        return out


def _fields(msg) -> list:
    """Every field value of a decoded message, floats as their bits (NaN and -0.0 exact)."""
    names = getattr(msg, "fieldnames", mavlink2.MAVLink_hil_sensor_message.fieldnames)
    out = [msg.get_type(), msg.get_srcSystem(), msg.get_srcComponent()]
    for name in names:
        value = getattr(msg, name)
        values = value if isinstance(value, list) else [value]
        out.append([struct.pack("<d", v) if isinstance(v, float) else v for v in values])
    return out


def _sim_frames(rng: np.random.Generator, mav) -> list[bytes]:
    """One of each message a sim sends, with random (sometimes non-finite, often zero) values."""

    def f() -> float:
        r = rng.random()
        if r < 0.05:
            return NAN
        if r < 0.08:
            return math.inf
        if r < 0.3:
            return 0.0  # zero tails: MAVLink 2 trims them off the payload
        return float(rng.normal(0.0, 100.0))

    t = int(rng.integers(0, 2**40))
    msgs = [
        mavlink2.MAVLink_hil_sensor_message(
            t, *(f() for _ in range(13)), int(rng.integers(0, 2**13)), int(rng.integers(0, 2))
        ),
        mavlink2.MAVLink_hil_gps_message(
            t, 3, -353632610, 1491652300, 584000, 120, 200, 0, 150, -50, 10, 0, 12, 0, 0
        ),
        mavlink2.MAVLink_hil_state_quaternion_message(
            t, [f(), f(), f(), f()], f(), f(), f(), 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11
        ),
        mavlink2.MAVLink_battery_status_message(
            0, 0, 1, 32767, [16000, 65535] + [65535] * 8, 1200, 50, 7, 88
        ),
        mavlink2.MAVLink_esc_telemetry_1_to_4_message(
            [0] * 4, [1600] * 4, [100, 0, 3, 4], [0] * 4, [9000, 9100, 0, 0], [0] * 4
        ),
        mavlink2.MAVLink_debug_float_array_message(t, b"TRUTH", 1, [f() for _ in range(58)]),
        mavlink2.MAVLink_param_value_message(b"SIM_SPEEDUP", 1.0, 9, 40, 3),
        mavlink2.MAVLink_heartbeat_message(1, 2, 3, 4, 5, 3),
    ]
    out = []
    for msg in msgs:
        out.append(msg.pack(mav))
        mav.seq = (mav.seq + 1) % 256
    return out


def _stream(seed: int) -> list[bytes]:
    """Sixty sim steps of bytes, some of them damaged."""
    rng = np.random.default_rng(seed)
    mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=51)
    signed = mavlink2.MAVLink(None, srcSystem=1, srcComponent=51)
    signed.signing.secret_key = bytes(range(32))
    signed.signing.sign_outgoing = True
    signed.signing.link_id = 0
    signed.signing.timestamp = 1
    v1 = mavlink2.MAVLink(None, srcSystem=1, srcComponent=51)
    steps: list[bytes] = []
    for _ in range(60):
        parts: list[bytes] = []
        frames = _sim_frames(rng, mav)
        for raw in frames:
            r = rng.random()
            if r < 0.04:  # bad CRC
                b = bytearray(raw)
                b[-1] ^= 0x5A
                raw = bytes(b)
            elif r < 0.07:  # truncated, then the stream goes on
                raw = raw[: int(rng.integers(1, len(raw)))]
            elif r < 0.10:  # garbage before the frame
                raw = rng.integers(0, 256, int(rng.integers(1, 40)), dtype=np.uint8).tobytes() + raw
            elif r < 0.12:  # the same message signed
                raw = mavlink2.MAVLink_hil_sensor_message(
                    5, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 0
                ).pack(signed)
            elif r < 0.14:  # the same message as a MAVLink 1 frame
                raw = mavlink2.MAVLink_hil_sensor_message(
                    6, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 0
                ).pack(v1, force_mavlink1=True)
            elif r < 0.15:  # incompatible flags we do not know
                b = bytearray(raw)
                b[2] = 0x02
                raw = bytes(b)
            parts.append(raw)
        steps.append(b"".join(parts))
    return steps


def _chunks(steps: list[bytes], rng: np.random.Generator) -> list[bytes]:
    """TCP reads: mostly one step each, some steps cut anywhere (down to single bytes)."""
    out = []
    for step in steps:
        if rng.random() < 0.3:
            cuts = sorted(int(c) for c in rng.integers(0, len(step), int(rng.integers(1, 4))))
            out += [step[a:b] for a, b in zip([0, *cuts], [*cuts, len(step)], strict=True)]
        else:
            out.append(step)
    return out


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_lean_feed_gives_what_pymavlink_gives_frame_for_frame(seed):
    steps = _stream(seed)
    lean, ref = HilClientLink("hil", REMOTE, 1, 1), _PymavlinkLink()
    tapped: list[bytes] = []
    lean.tap = lambda link, direction, peer, raw: tapped.append(raw)
    got, want = [], []
    for chunk in _chunks(steps, np.random.default_rng(seed + 100)):
        got += lean.feed(chunk)
        want += ref.feed(chunk)
    assert len(got) == len(want) > 300
    for g, w in zip(got, want, strict=True):
        assert g.raw == w.raw
        assert _fields(g.msg) == _fields(w.msg)
    assert tapped == [w.raw for w in want]  # the recorder sees every frame, byte for byte
    for name in ("rx_frames", "rx_bad", "rx_bytes"):
        assert getattr(lean.counters, name) == getattr(ref.counters, name), name
    assert lean.lean_frames > len(want) // 3  # the fast path did much of the work


def test_clean_step_is_split_and_crc_checked_without_pymavlink():
    mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=51)
    frames = _sim_frames(np.random.default_rng(5), mav)
    data = b"".join(frames)
    found, rest = split_frames(data)
    assert rest == len(data)
    assert [data[s:e] for _, s, e in found] == frames
    bad = bytearray(data)
    bad[len(frames[0]) + 12] ^= 1  # a payload byte of the second frame
    found, rest = split_frames(bytes(bad))
    assert len(found) == 1 and rest == len(frames[0])


def test_decode_message_builds_the_message_pymavlink_builds():
    mav = mavlink2.MAVLink(None, srcSystem=7, srcComponent=51)
    msg = mavlink2.MAVLink_debug_float_array_message(99, b"TRUTH", 1, [NAN] + [0.0] * 57)
    raw = msg.pack(mav)
    want = mavlink2.MAVLink(None).parse_buffer(raw)[0]
    got = decode_message(raw)
    assert _fields(got) == _fields(want)
    assert got.name == "TRUTH" and bytes(got.get_msgbuf()) == raw
    assert got.get_seq() == want.get_seq() and got.get_crc() == want.get_crc()


@pytest.mark.parametrize(
    ("motors", "armed", "seq"),
    [
        ((0.5, 0.5, 0.5, 0.5), True, 0),
        ((0.0, 0.0, 0.0, 0.0), False, 255),  # all-zero controls: trimmed payload
        ((NAN, math.inf, 0.25, 1.0), True, 17),  # non-finite -> 0
        ((0.1,) * 16 + (0.9,), False, 3),  # more than 16: the first 16
    ],
)
def test_actuator_frame_is_pymavlinks_bytes(motors, armed, seq):
    mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    mav.seq = seq
    want = actuator_message(123456789, motors, armed).pack(mav)
    got = actuator_frame(123456789, actuator_controls(motors), 128 if armed else 0, 1, seq, 1, 1)
    assert got == want


def test_x25_crc_is_mavlinks():
    data = bytes(range(200))
    assert x25_crc(data, 47) == mavlink2.x25crc(data + bytes([47])).crc


def test_send_actuator_and_poll_over_tcp_are_tapped_and_counted():
    server = socket.create_server(("127.0.0.1", 0))
    link = HilClientLink("hil", server.getsockname()[:2], 1, 1)
    taps: list[tuple[str, bytes]] = []
    link.tap = lambda name, direction, peer, raw: taps.append((direction, raw))
    try:
        assert link.connect(1.0)
        conn, _ = server.accept()
        ref = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
        link.send_actuator(2500, (0.4, 0.4, 0.4, 0.4), True)
        link.send_actuator(5000, (0.5, 0.5, 0.5, 0.5), False)
        first = actuator_message(2500, (0.4,) * 4, True).pack(ref)
        ref.seq += 1
        second = actuator_message(5000, (0.5,) * 4, False).pack(ref)
        want = first + second
        got = b""
        while len(got) < len(want):
            got += conn.recv(4096)
        assert got == want
        sim = mavlink2.MAVLink(None, srcSystem=1, srcComponent=51)
        frames = _sim_frames(np.random.default_rng(9), sim)
        conn.sendall(b"".join(frames))
        assert link.wait_readable(2.0)
        received = []
        while len(received) < len(frames):
            assert link.wait_readable(2.0)
            received += link.poll()
        assert [r.raw for r in received] == frames
        assert [raw for d, raw in taps if d == "tx"] == [first, second]
        assert [raw for d, raw in taps if d == "rx"] == frames
        assert link.counters.tx_frames == 2 and link.counters.rx_frames == len(frames)
        conn.close()
        assert link.wait_readable(2.0)
        link.poll()
        assert not link.connected  # the sim went away: the runtime reconnects
        assert not link.wait_readable(0.0)
    finally:
        link.close()
        server.close()
