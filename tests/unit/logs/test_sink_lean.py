"""The sink's lean frame path (`FrameJson` per message type, truth from the same unpack, the
Foxglove truth messages from %-templates) writes exactly what the reference path writes: the
`OP_MAVLINK` operation (pymavlink-backed `FrameDecoder`, `TruthFromFrames.feed`, the
`logs.foxglove_schemas` builders and orjson)."""

from __future__ import annotations

import math

import numpy as np
import orjson
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from fcu.link.hil import TRUTH_GROUPS
from logs import foxglove_schemas as fox
from logs import sink as sink_module
from logs.reader import open_recording
from logs.sink import (
    FRAME_HEADER,
    OP_CHANNEL,
    OP_FRAMES,
    OP_HOME,
    OP_MAVLINK,
    OP_TRUTH_LINK,
    RecordingSink,
)
from tests.fuzz.mutators import FrameMutator, flip_bits

from .conftest import START_EPOCH_US
from .test_truth_frames import _step

LINKS = [("hil", "rx", "127.0.0.1:4560"), ("hil", "tx", "127.0.0.1:4560"),
         ("gcs %d \"q\"", "tx", "127.0.0.1:14550")]  # fmt: skip


def _frames(n: int) -> list[tuple[int, int, bytes]]:
    """(time_us, link index, raw): the sim's HIL steps on hil/rx (truth included), and
    every message type (edge values, some damaged, MAVLink 1, an id the dialect lacks) on
    the other two links."""
    rng = np.random.default_rng(6)
    mutator = FrameMutator(rng)
    sim = mavlink.MAVLink(None, srcSystem=1, srcComponent=51)
    unknown = bytearray(mavlink.MAVLink_heartbeat_message(2, 3, 4, 5, 6, 3).pack(sim))
    unknown[7:10] = (436).to_bytes(3, "little")  # an id this dialect lacks: CRC irrelevant
    out = []
    for i in range(n):
        t_us = i * 2500
        out += [(t_us, 0, raw) for raw in _step(sim, i)]
        msg, _ = mutator.message(edge_prob=0.3)
        raw = mutator.pack(msg)
        if i % 4 == 1:
            raw = flip_bits(raw, rng, n=1)
        elif i % 4 == 2:
            raw = mutator.mavlink1(msg)
        out.append((t_us, 1 + i % 2, raw))
        if i % 9 == 0:
            out.append((t_us, 2, bytes(unknown)))
            out.append((t_us, 1, b""))  # not a frame at all
    return out


def _write(path, frames, *, lean: bool) -> RecordingSink:
    sink = RecordingSink(path, start_epoch_us=START_EPOCH_US)
    ops = [(OP_CHANNEL, k, *link) for k, link in enumerate(LINKS)]
    ops += [(OP_HOME, 47.39, 8.54, 500.0), (OP_TRUTH_LINK, "hil", "rx", "TRUTH", TRUTH_GROUPS)]
    sink.apply(ops)
    half = len(frames) // 2
    for part in (frames[:half], frames[half:]):
        if lean:
            records = b"".join(FRAME_HEADER.pack(t, k, len(raw)) + raw for t, k, raw in part)
            sink.apply([(OP_FRAMES, records)])
        else:
            sink.apply([(OP_MAVLINK, t, *LINKS[k], raw) for t, k, raw in part])
        sink.flush()
    sink.close()
    return sink


def test_frames_take_the_lean_path_and_write_what_the_reference_path_writes(tmp_path):
    frames = _frames(400)
    sinks, files = {}, {}
    for lean in (True, False):
        sinks[lean] = _write(tmp_path / f"{lean}.mcap", frames, lean=lean)
        files[lean] = open_recording(tmp_path / f"{lean}.mcap")
    lean, ref = files[True], files[False]
    assert [(c.topic, t, bytes(d)) for c, t, d in lean.messages()] == [
        (c.topic, t, bytes(d)) for c, t, d in ref.messages()
    ]
    assert {c.topic: (c.schema_name, c.schema_data) for c in lean.channels.values()} == {
        c.topic: (c.schema_name, c.schema_data) for c in ref.channels.values()
    }
    counts = lean.message_counts()
    assert counts == ref.message_counts()
    for key in ("decode_errors", "op_errors"):
        assert getattr(sinks[True], key) == getattr(sinks[False], key), key
    assert sinks[True].decode_errors > 100  # damaged, unknown id, empty: none got JSON
    steps_with_truth = sum(1 for i in range(400) if i % 3 == 0 and i % 5)  # see _step
    assert counts["/sim/truth"] == counts["/tf"] == counts["/sim/fix"] == steps_with_truth
    assert sum(n for t, n in counts.items() if t.startswith("/mavlink/decoded/")) > 800
    # the lean path took the frames: one route per message type seen whole
    assert len(sinks[True]._frame_kinds) > 100


def test_foxglove_truth_templates_write_what_the_builders_and_orjson_write():
    """`_TF_JSON`, `_POSE_JSON`, `_FIX_JSON` filled with one orjson call's numbers equal
    ``dumps(fox.frame_transform(...))`` etc. over random, signed-zero and non-finite values."""
    rng = np.random.default_rng(3)
    dumps = sink_module.dumps
    for i in range(3000):
        v = [float(x) for x in rng.normal(0.0, 10.0 ** rng.integers(-12, 12), 10)]
        if i % 7 == 0:
            v[i % 10] = -0.0
        if i % 11 == 0:
            v[(i + 3) % 10] = (math.nan, math.inf, -math.inf)[i % 3]
        log_ns = int(rng.integers(0, 2**62))
        sec, nsec = divmod(log_ns, 1_000_000_000)
        stamp = fox.time_ns_to_stamp(log_ns)
        pos, q = v[:3], (v[6], v[3], v[4], v[5])  # (w, x, y, z)
        parts = tuple(dumps((sec, nsec, *v[:7]))[1:-1].split(b","))
        assert sink_module._TF_JSON % parts == dumps(
            fox.frame_transform(stamp, sink_module.WORLD_FRAME, sink_module.BODY_FRAME, pos, q)
        )
        assert sink_module._POSE_JSON % parts == dumps(
            fox.pose_in_frame(stamp, sink_module.WORLD_FRAME, pos, q)
        )
        fix = (parts[0], parts[1], *dumps(tuple(v[7:10]))[1:-1].split(b","))
        assert sink_module._FIX_JSON % fix == dumps(
            fox.location_fix(stamp, sink_module.BODY_FRAME, *v[7:10])
        )
    assert (
        orjson.loads(sink_module._FIX_JSON % (b"1", b"2", b"3.5", b"4.5", b"null"))[
            "position_covariance"
        ]
        == [0.0] * 9
    )
