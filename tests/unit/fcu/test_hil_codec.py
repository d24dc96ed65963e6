"""The fcu's lean HIL codec against pymavlink, byte for byte and field for field.

Encoding: HIL_ACTUATOR_CONTROLS from `actuator_frame` / `HilClientLink.send_actuator` equals
pymavlink's `msg.pack(mav)` bytes. Decoding: a byte stream of everything a sim may send (every
HIL message, NaN fields, trimmed payloads, parameters, MAVLink 1 frames, signed frames, bad
CRCs, garbage, truncated frames), cut into random chunks, gives through the lean receive path
(`HilClientLink.feed_bytes` + `next_frame`) exactly what the plain pymavlink link parser and
`HilDecoder.feed` give: the same sensor frames (bit for bit, NaN included) with the same
decoder state beside them, the same other messages in the same order, the same tapped bytes,
the same counters. Over real sockets (TCP and Unix) the same path is tapped and counted.
"""

from __future__ import annotations

import math
import socket
import struct

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from fcu.link.hil import WIRE_IDS, HilDecoder, actuator_message
from fcu.link.hil_codec import actuator_frame, pack_message, x25_crc
from fcu.link.hil_transport import HilClientLink, actuator_controls
from fcu.link.transports import Link
from tests.fuzz.mutators import FrameMutator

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
    lat_e7 = int(rng.integers(-2_000_000_000, 2_000_000_000))  # sometimes out of range
    eph_cm = int(rng.choice([120, 65535]))  # 65535: unknown
    cells_mv = [int(rng.choice([16000, 65535])), 65535] + [65535] * 8  # none valid sometimes
    current_ca = int(rng.choice([1200, -1]))  # -1: unknown
    msgs = [
        mavlink2.MAVLink_hil_sensor_message(
            t, *(f() for _ in range(13)), int(rng.integers(0, 2**13)), int(rng.integers(0, 2))
        ),
        mavlink2.MAVLink_hil_gps_message(
            t, 3, lat_e7, 1491652300, 584000, eph_cm, 200, 0, 150, -50, 10, 0, 12, 0, 0
        ),
        mavlink2.MAVLink_hil_state_quaternion_message(
            t, [f(), f(), f(), f()], f(), f(), f(), 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11
        ),
        mavlink2.MAVLink_battery_status_message(0, 0, 1, 32767, cells_mv, current_ca, 50, 7, 88),
        mavlink2.MAVLink_esc_telemetry_1_to_4_message(
            [0] * 4, [1600] * 4, [100, 0, 3, 4], [0] * 4, [9000, 9100, 0, 0], [0] * 4
        ),
        mavlink2.MAVLink_debug_float_array_message(
            t, b"TRUTH" if rng.random() < 0.8 else b"OTHER", 1, [f() for _ in range(58)]
        ),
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


def _bits(value):
    """A frame, sample or value as nested tuples with floats as their bits (NaN, -0.0 exact)."""
    if isinstance(value, float):
        return struct.pack("<d", value)
    if isinstance(value, list | tuple):
        return tuple(_bits(v) for v in value)
    fields = getattr(value, "__dataclass_fields__", None)
    if fields is not None:
        return (type(value).__name__, *(_bits(getattr(value, n)) for n in fields))
    return value


def _decoder_state(dec: HilDecoder):
    return _bits((dec.esc_rpm, dec.truth_array, dec.last_time_us, dec.counters))


class _Lean:
    """The lean receive path with no socket: chunks in, (frame, decoder state) and others out."""

    def __init__(self) -> None:
        self.link = HilClientLink("hil", REMOTE, 1, 1)
        self.dec = HilDecoder()
        self.tapped: list[bytes] = []
        self.link.tap = lambda link, direction, peer, raw: self.tapped.append(raw)
        self.events: list = []

    def feed(self, chunk: bytes) -> None:
        self.link.feed_bytes(chunk)
        while (frame := self.link.next_frame(self.dec, self._other)) is not None:
            self.events.append(("frame", _bits(frame), _decoder_state(self.dec)))

    def _other(self, rx) -> None:
        self.events.append(("other", rx.raw, _fields(rx.msg)))


class _Reference:
    """The reference: pymavlink for every byte, `HilDecoder.feed` on each message."""

    def __init__(self) -> None:
        self.link, self.dec = _PymavlinkLink(), HilDecoder()
        self.tapped: list[bytes] = []
        self.link.tap = lambda link, direction, peer, raw: self.tapped.append(raw)
        self.events: list = []

    def feed(self, chunk: bytes) -> None:
        for rx in self.link.feed(chunk):
            frame = self.dec.feed(rx)
            if frame is not None:
                self.events.append(("frame", _bits(frame), _decoder_state(self.dec)))
            elif rx.msg.get_msgId() not in WIRE_IDS:  # the others the runtime is handed
                self.events.append(("other", rx.raw, _fields(rx.msg)))


def _same(lean: _Lean, ref: _Reference) -> None:
    assert lean.events == ref.events
    assert lean.tapped == ref.tapped  # the recorder sees every frame, byte for byte
    for name in ("rx_frames", "rx_bad", "rx_bytes", "peers_seen"):
        assert getattr(lean.link.counters, name) == getattr(ref.link.counters, name), name
    assert _decoder_state(lean.dec) == _decoder_state(ref.dec)


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_lean_receive_gives_what_pymavlink_and_the_decoder_give(seed):
    lean, ref = _Lean(), _Reference()
    for chunk in _chunks(_stream(seed), np.random.default_rng(seed + 100)):
        lean.feed(chunk)
        ref.feed(chunk)
    frames = sum(1 for e in ref.events if e[0] == "frame")
    assert frames > 30 and len(ref.events) > 120
    _same(lean, ref)
    assert ref.dec.counters.rejected > 0 and ref.link.counters.rx_bad > 0
    assert lean.link.lean_frames > len(ref.tapped) // 3  # the fast path did much of the work


def test_lean_receive_matches_pymavlink_on_fuzzed_sim_traffic():
    rng = np.random.default_rng(21)
    types = ["HIL_SENSOR", "HIL_GPS", "HIL_STATE_QUATERNION", "BATTERY_STATUS",
             "ESC_TELEMETRY_1_TO_4", "DEBUG_FLOAT_ARRAY", "PARAM_VALUE"]  # fmt: skip
    mut = FrameMutator(rng, types=types, src_system=1, src_component=51)
    lean, ref = _Lean(), _Reference()
    for _ in range(3000):
        data = mut.mutant().data
        lean.feed(data)
        ref.feed(data)
    _same(lean, ref)
    assert sum(1 for e in ref.events if e[0] == "frame") > 40 and ref.link.counters.rx_bad > 0
    assert lean.link.lean_frames > 300, lean.link.lean_frames


def test_a_clean_step_is_decoded_without_pymavlink_and_a_bad_crc_goes_to_it():
    mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=51)
    frames = _sim_frames(np.random.default_rng(5), mav)
    lean, ref = _Lean(), _Reference()
    lean.feed(b"".join(frames))
    ref.feed(b"".join(frames))
    _same(lean, ref)
    param_and_heartbeat = 2  # clean, but not HIL messages: one whole frame each to pymavlink
    assert lean.link.lean_frames == len(frames) - param_and_heartbeat
    assert lean.link.counters.rx_frames == len(frames) and lean.link.counters.rx_bad == 0
    assert [e[0] for e in lean.events][-2:] == ["other", "other"]
    bad = bytearray(b"".join(frames))
    bad[len(frames[0]) + 12] ^= 1  # a payload byte of the second frame (HIL_GPS)
    lean, ref = _Lean(), _Reference()
    lean.feed(bytes(bad))
    ref.feed(bytes(bad))
    _same(lean, ref)
    assert lean.link.lean_frames == 1 and lean.link.counters.rx_bad >= 1
    assert lean.link.counters.rx_frames == len(frames) - 1


class _ChunkSocket:
    """Stands in for the sim socket: each `recv_into` hands over one queued chunk (the
    blocking receive's one read), nothing queued is a timed-out receive."""

    def __init__(self) -> None:
        self.chunks: list[bytes] = []

    def recv_into(self, view, nbytes: int = 0, flags: int = 0) -> int:
        if not self.chunks:
            raise BlockingIOError
        chunk = self.chunks.pop(0)
        view[: len(chunk)] = chunk
        return len(chunk)


class _LeanAwait(_Lean):
    """The lockstep loop's receive path: `await_frame` (its short path for a receive that holds
    exactly one HIL_SENSOR) over a socket that gives one chunk per read."""

    def __init__(self) -> None:
        super().__init__()
        self.sock = _ChunkSocket()
        self.link._sock = self.sock  # type: ignore[assignment]
        self.walks = 0
        next_frame = self.link.next_frame

        def counted(dec, on_other):
            self.walks += 1
            return next_frame(dec, on_other)

        self.link.next_frame = counted  # type: ignore[method-assign]

    def feed(self, chunk: bytes) -> None:
        self.sock.chunks.append(chunk)
        for _ in range(len(chunk)):  # at most a frame per byte: whole chunks leave nothing
            if not (self.sock.chunks or self.link._start != self.link._end):
                break
            frame = self.link.await_frame(self.dec, self._other)
            if frame is not None:
                self.events.append(("frame", _bits(frame), _decoder_state(self.dec)))


def _sensor_frames(rng: np.random.Generator, mav) -> list[bytes]:
    """HIL_SENSOR frames of every trimmed payload length: flags of 1..4 bytes (61..64), the id
    byte set (65), zero tails cutting into the floats (< 61), non-finite values (rejected)."""
    out = []
    for i in range(120):
        values = [float(rng.normal(0.0, 50.0)) for _ in range(13)]
        if i % 7 == 3:
            values[int(rng.integers(0, 6))] = NAN  # a rejected IMU sample
        if i % 11 == 5:
            values[9] = math.inf  # a rejected baro sample
        flags = int(rng.choice([0x3F, 0x1FF, 0x1FFF, 0x10000, 1 << 24, 1 << 31, 0]))
        sensor_id = int(i % 9 == 0)
        if i % 13 == 6:
            values[-3:] = [0.0, 0.0, 0.0]
            flags, sensor_id = 0, 0  # trimmed into the floats
        msg = mavlink2.MAVLink_hil_sensor_message(2500 * (i + 1), *values, flags, sensor_id)
        out.append(msg.pack(mav))
        mav.seq = (mav.seq + 1) % 256
    return out


def test_await_frame_gives_what_pymavlink_gives_one_sensor_frame_per_receive_or_more():
    rng = np.random.default_rng(12)
    mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=51)
    chunks = []
    for i, sensor in enumerate(_sensor_frames(rng, mav)):
        if i % 10 == 0:  # a whole step (GPS, truth, ...) now and then, the first one included
            chunks.append(b"".join(_sim_frames(rng, mav)))
        if i % 17 == 8:
            bad = bytearray(sensor)
            bad[-2] ^= 0x11  # a bad CRC: pymavlink's
            sensor = bytes(bad)
        if i % 5 == 2:  # what the in-place reads take: full-length ESC rpm, names near "TRUTH"
            rpm = [int(v) for v in rng.integers(0, 65536, 4)]
            name = [b"TRUTH", b"TRUTHS", b"TRUT", b"TRUTH\x00ab", b"XTRUTH"][i % 25 // 5]
            extra = [
                mavlink2.MAVLink_esc_telemetry_1_to_4_message(
                    [1, 2, 3, 4], [5, 6, 7, 8], [9, 9, 9, 9], rpm, [1, 1, 1, 1], [30] * 4
                ),
                mavlink2.MAVLink_debug_float_array_message(
                    2500 * i, name, 1, [float(v) for v in rng.normal(0, 1, 58)]
                ),
            ]
            for msg in extra:
                chunks.append(msg.pack(mav))
                mav.seq = (mav.seq + 1) % 256
        chunks.append(sensor)
    lengths = {c[1] for c in chunks if c[0] == 0xFD and c[7] == 107 and len(c) == c[1] + 12}
    assert {61, 62, 63, 64, 65} <= lengths and min(lengths) < 60
    lean, ref = _LeanAwait(), _Reference()
    for chunk in chunks:
        lean.feed(chunk)
        ref.feed(chunk)
    _same(lean, ref)
    frames = sum(1 for e in ref.events if e[0] == "frame")
    assert frames > 100 and ref.dec.counters.rejected > 10 and ref.link.counters.rx_bad > 0
    assert lean.walks < len(chunks) // 2  # most receives took the short path
    assert ref.dec.counters.other >= 8  # arrays of other names, told apart in place


def test_a_partial_frame_waits_in_the_buffer_for_its_rest():
    mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=51)
    frames = _sim_frames(np.random.default_rng(8), mav)
    data = b"".join(frames)
    lean, ref = _Lean(), _Reference()
    for i in range(len(data)):  # one byte at a time
        lean.feed(data[i : i + 1])
        ref.feed(data[i : i + 1])
    _same(lean, ref)
    assert lean.link.lean_frames == len(frames) - 2 and lean.link.counters.rx_bad == 0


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


class _CapturingSocket:
    """Stands in for the sim socket: keeps every `sendall` as bytes."""

    def __init__(self) -> None:
        self.sent: list[bytes] = []

    def sendall(self, data) -> None:
        self.sent.append(bytes(data))


def test_send_actuator_packed_in_place_is_pymavlinks_bytes_over_many_frames():
    """2000 cycles through the real `send_actuator` (one reused frame buffer): every frame equals
    pymavlink's, whatever came before it in the buffer (armed/disarmed, trimmed or full payloads,
    zero, negative, -0.0 and non-finite commands, 4 or 1..20 motors, sequence wrap-around)."""
    rng = np.random.default_rng(20261215)
    link = HilClientLink("hil", REMOTE, 7, 1)
    sock = _CapturingSocket()
    link._sock = sock  # type: ignore[assignment]
    tapped: list[bytes] = []
    link.tap = lambda name, direction, peer, raw: tapped.append(raw)
    mav = mavlink2.MAVLink(None, srcSystem=7, srcComponent=1)
    specials = [0.0, -0.0, 1.0, -1.0, 1e-40, NAN, math.inf, -math.inf, 3.4e38]
    want = []
    for i in range(2000):
        count = 4 if rng.random() < 0.7 else int(rng.integers(1, 21))
        kind = rng.random()
        if kind < 0.25:
            motors = (0.0,) * count  # disarmed idle: the payload trims into the flags
        elif kind < 0.4:
            motors = tuple(float(rng.choice(specials)) for _ in range(count))
        else:
            motors = tuple(float(v) for v in rng.uniform(-0.2, 1.2, count))
        armed = bool(rng.random() < 0.6)
        time_us = int(rng.integers(0, 2**63 - 1)) if i % 7 == 0 else 2500 * i
        mav.seq = i % 256
        want.append(actuator_message(time_us, motors, armed).pack(mav))
        link.send_actuator(time_us, motors, armed)
    assert sock.sent == want
    assert tapped == want and all(type(raw) is bytes for raw in tapped)
    assert link.counters.tx_frames == 2000 and link.lean_frames == 2000
    assert {len(raw) for raw in want} >= {12 + 81, 12 + 9}  # full and trimmed payloads both seen


def _random_message(cls, rng: np.random.Generator, zeros: bool):
    """An instance of any pymavlink message class with random (or all-zero) field values."""
    args = []
    lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths, strict=True))  # wire order
    for name, ftype in zip(cls.fieldnames, cls.fieldtypes, strict=True):
        length = lengths[name]

        def one(ftype=ftype):
            if zeros:
                return 0.0 if ftype in ("float", "double") else 0
            if ftype in ("float", "double"):
                return float(rng.choice([0.0, -0.0, 1.5, -3.25e5, float(rng.normal())]))
            bits = int(ftype.removeprefix("u").removeprefix("int").removesuffix("_t") or 8)
            if ftype.startswith("u") or ftype == "char":
                return int(rng.integers(0, 2 ** min(bits, 63)))
            return int(rng.integers(-(2 ** (bits - 1)), 2 ** (bits - 1)))

        if ftype == "char" and not length:  # one character
            args.append(b"\x00" if zeros else bytes([int(rng.integers(32, 127))]))
        elif ftype == "char":
            text = bytes(int(c) for c in rng.integers(32, 127, int(rng.integers(0, length + 1))))
            args.append(b"" if zeros else text)
        elif length:
            args.append([one() for _ in range(length)])
        else:
            args.append(one())
    return cls(*args)


def test_gcs_links_pack_every_message_as_pymavlink_does():
    """`pack_message` (the GCS links' unsigned framing) equals pymavlink's `msg.pack(mav)` for
    every message of both dialects the fcu sends from (ardupilotmega, all), random and all-zero
    fields (trimmed payloads), any seq."""
    from pymavlink.dialects.v20 import all as mavlink_all

    rng = np.random.default_rng(7)
    checked = 0
    classes = {**mavlink2.mavlink_map, **mavlink_all.mavlink_map}.values()
    for cls in classes:
        for k in range(4):
            msg = _random_message(cls, rng, zeros=k == 0)
            seq, sysid, compid = (int(v) for v in rng.integers(0, 256, 3))
            mav = mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=compid)
            mav.seq = seq
            got = pack_message(msg, seq, sysid, compid)
            assert got == msg.pack(mav), cls.__name__
            assert got == pack_message(msg, seq, sysid, compid)  # the message is left as it was
            checked += 1
    assert checked == 4 * len(classes) > 1000


def test_x25_crc_is_mavlinks():
    data = bytes(range(200))
    assert x25_crc(data, 47) == mavlink2.x25crc(data + bytes([47])).crc


def _server(kind: str, tmp_path) -> tuple[socket.socket, object]:
    """A listening sim end: TCP on an ephemeral loopback port, or a Unix socket in tmp_path."""
    if kind == "tcp":
        server = socket.create_server(("127.0.0.1", 0))
        return server, server.getsockname()[:2]
    path = str(tmp_path / "sim.sock")
    server = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    server.bind(path)
    server.listen(1)
    return server, path


def _sim_step(rng: np.random.Generator, mav, t_us: int) -> list[bytes]:
    """One step as the sim orders it: the other messages, then a finite HIL_SENSOR last."""
    others = _sim_frames(rng, mav)[1:]
    sensor = mavlink2.MAVLink_hil_sensor_message(
        t_us, 0.0, 0.0, -9.8, 0.0, 0.0, 0.0, 0.2, 0.0, 0.4, 1013.0, 0.0, 0.0, 20.0, 0x1FFF, 0
    )
    return [*others, sensor.pack(mav)]


@pytest.mark.parametrize("kind", ["tcp", "unix"])
def test_send_actuator_and_receive_over_a_socket_are_tapped_and_counted(kind, tmp_path):
    server, address = _server(kind, tmp_path)
    link = HilClientLink("hil", address, 1, 1, recv_timeout_s=2.0)
    taps: list[tuple[str, str, bytes]] = []
    link.tap = lambda name, direction, peer, raw: taps.append((direction, peer, raw))
    dec, others = HilDecoder(), []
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
        steps = [_sim_step(np.random.default_rng(9 + i), sim, 2500 * (i + 1)) for i in range(3)]
        sensor_times = []
        for frames in steps:
            conn.sendall(b"".join(frames))
            frame = None
            while frame is None:
                assert link.receive(wait=True)  # blocks until bytes come (2 s at most)
                frame = link.next_frame(dec, others.append)
            sensor_times.append(frame.time_us)
            assert link.next_frame(dec, others.append) is None  # the rest: no other frame
        all_frames = [f for frames in steps for f in frames]
        assert sensor_times == [2500, 5000, 7500]
        assert [rx.msg.get_type() for rx in others] == ["PARAM_VALUE", "HEARTBEAT"] * 3
        peer = f"unix:{address}" if kind == "unix" else f"127.0.0.1:{address[1]}"
        assert link.describe() == (peer if kind == "unix" else f"tcp:{peer}")
        assert [raw for d, _, raw in taps if d == "tx"] == [first, second]
        assert [raw for d, _, raw in taps if d == "rx"] == all_frames
        assert {p for _, p, _ in taps} == {peer}  # the recorded peer of the HIL link
        assert link.counters.tx_frames == 2 and link.counters.rx_frames == len(all_frames)
        assert link.lean_frames == 2 + 3 * (len(steps[0]) - 2)
        assert not link.receive(wait=False)  # nothing more there: no blocking
        conn.close()
        assert not link.receive(wait=True)
        assert not link.connected  # the sim went away: the runtime reconnects
        assert link.next_frame(dec, others.append) is None
    finally:
        link.close()
        server.close()


def test_a_silent_sim_times_the_blocking_receive_out():
    server = socket.create_server(("127.0.0.1", 0))
    link = HilClientLink("hil", server.getsockname()[:2], 1, 1, recv_timeout_s=0.01)
    try:
        assert link.connect(1.0)
        conn, _ = server.accept()
        assert not link.receive(wait=True)  # SO_RCVTIMEO ran out: nothing, still connected
        assert link.connected
        conn.close()
    finally:
        link.close()
        server.close()


def test_a_missing_unix_socket_is_a_failed_connect_not_an_error(tmp_path):
    link = HilClientLink("hil", str(tmp_path / "nobody.sock"), 1, 1)
    assert not link.connect(0.1) and not link.connected
