"""Load shedding: a recorder whose worker falls behind never blocks the flight, keeps every raw
MAVLink frame, sheds decoded JSON first and then truth/controller records, and counts it all."""

from __future__ import annotations

import os
import signal
import time

import pytest

from logs.reader import open_recording
from logs.recorder import FlightRecorder, shed_batch
from logs.sink import (
    OP_BACKLOG,
    OP_CONTROLLER,
    OP_EVENT,
    OP_GESTURE,
    OP_HOME,
    OP_IMAGE,
    OP_MAVLINK,
    OP_STATUSTEXT,
    OP_TRUTH,
    SHED_METADATA,
    RecordingSink,
)

from .conftest import START_EPOCH_US, vehicle_frames

TRUTH = {"pos_ned_m": [1.0, 2.0, -3.0], "q_wxyz": [1.0, 0.0, 0.0, 0.0], "vel_ned_m_s": [0, 0, 0]}


def test_shed_batch_drops_only_truth_controller_gesture_and_image_and_counts_each_kind():
    batch = [
        (OP_MAVLINK, 1, "hil", "rx", "p", b"\xfd"),
        (OP_TRUTH, 1, b"{}"),
        (OP_CONTROLLER, 1, "rate", b"{}"),
        (OP_EVENT, 1, "arm", b"{}"),
        (OP_TRUTH, 2, b"{}"),
        (OP_STATUSTEXT, 2, 4, "hello"),
        (OP_GESTURE, 2, b"{}"),
        (OP_IMAGE, 2, b"jpg", "camera", "jpeg"),
        (OP_HOME, 47.0, 8.0, 400.0),
        (OP_MAVLINK, 3, "gcs", "tx", "p", b"\xfe"),
    ]
    shed = {"truth": 5}
    kept = shed_batch(batch, shed)
    assert kept == [batch[0], batch[3], batch[5], batch[8], batch[9]]
    assert shed == {"truth": 7, "controller": 1, "gesture": 1, "image": 1}


def test_undecoded_batches_keep_every_raw_frame_and_are_counted_in_stats_and_metadata(tmp_path):
    frames = vehicle_frames(n_s=2.0)
    ops = [(OP_MAVLINK, t, link, d, "127.0.0.1:1", raw) for t, link, d, raw in frames]
    half = len(ops) // 2
    path = tmp_path / "shed.mcap"
    sink = RecordingSink(path, start_epoch_us=START_EPOCH_US)
    sink.apply(ops[:half], decode=False)
    sink.apply(ops[half:])
    assert sink.stats()["shed"] == {"decoded_frames": half}
    sink.close()
    rec = open_recording(path)
    counts = rec.message_counts()
    raw = sum(n for topic, n in counts.items() if not topic.startswith("/mavlink/decoded/"))
    decoded = sum(n for topic, n in counts.items() if topic.startswith("/mavlink/decoded/"))
    assert raw == len(ops)
    assert decoded == len(ops) - half
    assert rec.metadata[SHED_METADATA] == {"decoded_frames": str(half)}


def test_a_stalled_worker_never_blocks_recording_and_sheds_decoding_before_truth(tmp_path):
    raws = [raw for _t, _l, _d, raw in vehicle_frames(n_s=1.0)]
    path = tmp_path / "stalled.mcap"
    rec = FlightRecorder(
        path,
        start_epoch_us=START_EPOCH_US,
        ship_interval_s=0.01,
        decode_shed_bytes=64 * 1024,
        backlog_limit_bytes=256 * 1024,
    )
    n_frames = n_truth = 0
    os.kill(rec._proc.pid, signal.SIGSTOP)  # the worker takes nothing from the pipe
    try:
        for _burst in range(30):  # ~4.5 MB of frames: far more than the pipe holds
            for i in range(2000):
                # a fresh object per frame, as off the wire (pickle would share repeats)
                raw = bytearray(raws[i % len(raws)])
                rec.mavlink(n_frames, "hil", "rx", "127.0.0.1:4560", raw)
                n_frames += 1
            for _ in range(20):
                rec.truth(n_frames, TRUTH)
                n_truth += 1
            time.sleep(0.015)  # wall time passes: the recorder ships (and must not block)
        stalled = rec.stats
    finally:
        os.kill(rec._proc.pid, signal.SIGCONT)
    assert stalled["unsent_bytes"] > 256 * 1024  # waiting in memory, not blocking the caller
    assert stalled["shed"]["truth"] > 0
    rec.close()

    shed = rec.stats["shed"]
    r = open_recording(path)
    counts = r.message_counts()
    decoded = sum(n for topic, n in counts.items() if topic.startswith("/mavlink/decoded/"))
    assert counts["/mavlink/hil/rx"] == n_frames  # raw bytes are never shed
    assert shed["decoded_frames"] > 0
    assert decoded + shed["decoded_frames"] == n_frames
    assert counts.get("/sim/truth", 0) + shed["truth"] == n_truth
    assert 0 < shed["truth"] < n_truth  # truth went only while the backlog was over its limit
    assert r.metadata[SHED_METADATA] == {
        "decoded_frames": str(shed["decoded_frames"]),
        "truth": str(shed["truth"]),
    }
    raws_in_file = [bytes(m) for _c, _t, m in r.messages(topics=["/mavlink/hil/rx"])]
    assert raws_in_file[:6] == [raws[i % len(raws)] for i in range(6)]


def test_worker_counts_what_the_recording_process_still_holds_into_its_backlog(tmp_path):
    """A batch made while megabytes waited unsent in the recording process (`OP_BACKLOG`) is
    written raw only: a starved worker catches up instead of leaving that much to be lost when
    the recording process is killed. Batches without a backlog are decoded as before."""
    raws = [raw for _t, _l, _d, raw in vehicle_frames(n_s=0.2)]
    path = tmp_path / "upstream.mcap"
    rec = FlightRecorder(path, start_epoch_us=START_EPOCH_US, decode_shed_bytes=64 * 1024)
    for backlog in (0, 1 << 20, 0):
        with rec._lock:
            for i, raw in enumerate(raws):
                rec.mavlink(i, "hil", "rx", "127.0.0.1:4560", raw)
            batch = rec._drain()
            rec._frame(([(OP_BACKLOG, backlog)] if backlog else []) + batch)
            rec._write_all()
    rec.close()
    counts = open_recording(path).message_counts()
    decoded = sum(n for topic, n in counts.items() if topic.startswith("/mavlink/decoded/"))
    assert counts["/mavlink/hil/rx"] == 3 * len(raws)
    assert rec.stats["shed"]["decoded_frames"] == len(raws)  # the middle batch only
    assert decoded == 2 * len(raws)
    assert rec.stats["op_errors"] == 0


def test_shedding_limits_must_be_positive_byte_counts(tmp_path):
    for kw in ({"decode_shed_bytes": 0}, {"backlog_limit_bytes": -1}, {"decode_shed_bytes": 1.5}):
        with pytest.raises(ValueError, match="positive number of bytes"):
            FlightRecorder(tmp_path / "x.mcap", start_epoch_us=0, backend="thread", **kw)
