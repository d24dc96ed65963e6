"""The recorder's cheap caller side: frames queued as packed records and shipped in batches
(`OP_CHANNEL` + `OP_FRAMES`), internals as one snapshot (`controllers`), and the fcu's
`RecordingTap` on top. Nothing may be lost, reordered or decoded differently by it."""

from __future__ import annotations

import threading

import orjson
import pytest
from mcap.reader import make_reader
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from fcu.app import RecordingTap, _internals_topics
from fcu.core.autopilot import Autopilot
from fcu.core.params import ParameterStore
from fcu.link.hil import TRUTH_GROUPS, HilDecoder, decode_truth_array
from logs.live import RecorderTee
from logs.reader import open_recording
from logs.recorder import FlightRecorder, batch_frames, shed_batch
from logs.sink import (
    FRAME_HEADER,
    OP_CHANNEL,
    OP_CONTROLLERS,
    OP_FRAMES,
    OP_TRUTH,
    RecordingSink,
)
from logs.truth_frames import TruthFromFrames

from .conftest import START_EPOCH_US, vehicle_frames

N_TRUTH = sum(n for _name, n in TRUTH_GROUPS)


def _record(t_us: int, cid: int, raw: bytes) -> bytes:
    return FRAME_HEADER.pack(t_us, cid, len(raw)) + raw


def test_batch_frames_joins_each_run_of_frame_records_and_keeps_operations_in_order():
    a, b, c = _record(1, 0, b"\xfd\x01"), _record(2, 0, b"\xfd\x02"), _record(5, 1, b"\xfe")
    truth = (OP_TRUTH, 3, b"{}")
    chan = (OP_CHANNEL, 1, "gcs", "tx", "p")
    assert batch_frames([a, b, truth, chan, c]) == [
        (OP_FRAMES, a + b),
        truth,
        chan,
        (OP_FRAMES, c),
    ]
    assert batch_frames([]) == []


@pytest.mark.parametrize("backend", ["thread", "process"])
def test_frames_from_four_threads_are_all_in_the_file_byte_for_byte_in_order(tmp_path, backend):
    raws = [raw for _t, _l, _d, raw in vehicle_frames(n_s=1.0)]
    path = tmp_path / "threads.mcap"
    rec = FlightRecorder(path, start_epoch_us=START_EPOCH_US, backend=backend,
                         ship_interval_s=0.002)  # fmt: skip
    n = 3000

    def feed(k: int) -> None:
        for i in range(n):
            # a new peer now and then: channels are numbered while other threads record
            rec.mavlink(i * 10, f"link{k}", "tx", f"127.0.0.1:{1000 + i // 1000}",
                        raws[(i + k) % len(raws)])  # fmt: skip
            if i % 100 == 0:
                rec.truth(i * 10, {"pos_ned_m": [float(k), 0.0, 0.0], "q_wxyz": [1, 0, 0, 0]})

    threads = [threading.Thread(target=feed, args=(k,)) for k in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    rec.close()
    assert rec.stats["op_errors"] == 0
    r = open_recording(path)
    counts = r.message_counts()
    assert counts["/sim/truth"] == 4 * n // 100
    for k in range(4):
        got = [(t, ch.metadata["peer"], bytes(d)) for ch, t, d in r.messages(
            topics=[f"/mavlink/link{k}/tx"])]  # fmt: skip
        want = [((START_EPOCH_US + i * 10) * 1000, f"127.0.0.1:{1000 + i // 1000}",
                 raws[(i + k) % len(raws)]) for i in range(n)]  # fmt: skip
        assert got == want


def test_times_are_checked_and_integral_floats_accepted_as_before(tmp_path):
    path = tmp_path / "times.mcap"
    raw = vehicle_frames(n_s=0.1)[0][3]
    with FlightRecorder(path, start_epoch_us=START_EPOCH_US, backend="thread") as rec:
        rec.mavlink(3.0, "hil", "rx", "p", raw)  # an integral float is a time
        with pytest.raises(ValueError, match="non-negative integer"):
            rec.mavlink(2.5, "hil", "rx", "p", raw)
        with pytest.raises(TypeError, match="integer number of microseconds"):
            rec.mavlink("soon", "hil", "rx", "p", raw)
        with pytest.raises(ValueError, match="one MAVLink frame"):
            rec.mavlink(4, "hil", "rx", "p", b"\xfd" * 70_000)
        with pytest.raises(TypeError, match="peer"):
            rec.mavlink(4, "hil", "rx", ("127.0.0.1", 4560), raw)
        rec.mavlink(5, "hil", "rx", "p", memoryview(raw))
    r = open_recording(path)
    got = [(t, bytes(d)) for _c, t, d in r.messages(topics=["/mavlink/hil/rx"])]
    assert got == [((START_EPOCH_US + 3) * 1000, raw), ((START_EPOCH_US + 5) * 1000, raw)]


def test_sink_skips_frames_on_unannounced_channels_and_a_truncated_tail_as_op_errors(tmp_path):
    raws = [raw for _t, _l, _d, raw in vehicle_frames(n_s=0.1)]
    path = tmp_path / "bad_frames.mcap"
    sink = RecordingSink(path, start_epoch_us=START_EPOCH_US)
    good = _record(1, 0, raws[0]) + _record(2, 7, raws[1]) + _record(3, 0, raws[2])
    sink.apply([
        (OP_CHANNEL, 0, "hil", "rx", "p"),
        (OP_FRAMES, good),
        (OP_FRAMES, _record(4, 0, raws[0]) + _record(5, 0, raws[1])[:-3]),
    ])  # fmt: skip
    assert sink.op_errors == 2  # channel 7 never named; the cut-off last record
    assert "truncated" in sink.last_op_error
    sink.close()
    got = [bytes(d) for _c, _t, d in open_recording(path).messages(topics=["/mavlink/hil/rx"])]
    assert got == [raws[0], raws[2], raws[0]]


def test_controllers_snapshot_writes_what_one_controller_call_per_topic_writes(tmp_path):
    topics = {
        "rate": {"p": [1.0, 2.0, 3.0], "saturated": False, "sp": (0.1, 0.0, -0.2)},
        "state": {"mode": "GUIDED", "armed": True, "thrust": 0.51},
    }
    paths = {}
    for how in ("each", "snapshot"):
        paths[how] = tmp_path / f"{how}.mcap"
        with FlightRecorder(paths[how], start_epoch_us=START_EPOCH_US) as rec:
            for i in range(5):
                if how == "each":
                    for name, values in topics.items():
                        rec.controller(i * 20_000, name, values)
                else:
                    rec.controllers(i * 20_000, topics)
    each, snap = open_recording(paths["each"]), open_recording(paths["snapshot"])
    assert snap.message_counts() == each.message_counts() == {"/fcu/rate": 5, "/fcu/state": 5}
    for topic in ("/fcu/rate", "/fcu/state"):
        assert [(t, bytes(d)) for _c, t, d in snap.messages(topics=[topic])] == [
            (t, bytes(d)) for _c, t, d in each.messages(topics=[topic])
        ]
    schemas = {c.topic: c.schema_data for c in snap.channels.values()}
    assert schemas == {c.topic: c.schema_data for c in each.channels.values()}
    with FlightRecorder(tmp_path / "bad.mcap", start_epoch_us=0, backend="thread") as rec:
        with pytest.raises(TypeError, match="must be a mapping"):
            rec.controllers(0, {"rate": 3.0})
        with pytest.raises(ValueError, match="topic name"):
            rec.controllers(0, {"bad name": {}})


def test_shed_batch_counts_every_topic_of_a_controllers_snapshot():
    shed: dict[str, int] = {}
    kept = shed_batch([(OP_CONTROLLERS, 0, 8, b"{}"), (OP_FRAMES, b"")], shed)
    assert kept == [(OP_FRAMES, b"")]
    assert shed == {"controller": 8}


def test_tap_truth_split_is_decode_truth_array():
    tap = RecordingTap(RecorderTee(None, None), lambda: 0)  # the tap's own truth path
    data = [0.5 + i for i in range(N_TRUTH)] + [0.0] * (58 - N_TRUTH)
    data[N_TRUTH - 1] = 1.0  # on_ground
    fast = tap._truth_values(data)
    slow = decode_truth_array(data)
    assert list(fast) == list(slow)
    for key, value in slow.items():
        got = fast[key]
        assert (tuple(got) if isinstance(got, list) else got) == value, key
        assert type(got) is type(value) or isinstance(got, list)
    assert fast["on_ground"] is True
    # something other than pymavlink's list goes the general way
    assert tap._truth_values(tuple(data)) == slow


def _sim_step_frames(i: int) -> list[bytes]:
    """The sim's frames of step `i` (2.5 ms), as it sends them: every 4th step
    HIL_STATE_QUATERNION and DEBUG_FLOAT_ARRAY "TRUTH" (100 Hz), then HIL_SENSOR."""
    sim = mavlink.MAVLink(None, srcSystem=1, srcComponent=51)
    sim.seq = i % 256
    t_us = i * 2500
    out = []
    if i % 4 == 0:
        out.append(
            mavlink.MAVLink_hil_state_quaternion_message(
                t_us,
                [0.9998, 0.01, -0.02, 0.001 * i],
                0.1,
                -0.2,
                0.003 * i,
                473977418 + i,
                85455938 - i,
                500_000 + 10 * i,
                1,
                -2,
                3,
                0,
                0,
                4,
                -5,
                -1000,
            ).pack(sim)
        )
        data = [0.1 * k + 0.001 * i for k in range(N_TRUTH)] + [7.0] * (58 - N_TRUTH)
        data[N_TRUTH - 1] = float(i % 8 == 0)  # on_ground
        out.append(mavlink.MAVLink_debug_float_array_message(t_us, b"TRUTH", 1, data).pack(sim))
    out.append(mavlink.MAVLink_hil_sensor_message(
        t_us, 0.1, 0.2, -9.8, 0.01, 0.02, 0.03, 0.2, 0.0, 0.4, 1013.0, 0.0, 12.0, 25.0, 0x1FFF,
        0).pack(sim))  # fmt: skip
    return [bytes(f) for f in out]


def _fly_tap(recorder, n_cycles: int = 200) -> RecordingTap:
    """The fcu's recording path for `n_cycles`: the sim's frames through the tap and the
    real HilDecoder, one `cycle` per sensor frame with the decoder's truth array."""
    autopilot = Autopilot(ParameterStore(None), frame="X")
    clock = [0]
    tap = RecordingTap(recorder, lambda: clock[0])
    decoder = HilDecoder()
    for i in range(n_cycles):
        frame = None
        for raw in _sim_step_frames(i):
            tap.frame("hil", "rx", "127.0.0.1:4560", raw)
            msg_id = raw[7] | raw[8] << 8 | raw[9] << 16
            frame = decoder.feed_payload(msg_id, raw[10 : 10 + raw[1]]) or frame
        assert frame is not None
        clock[0] = frame.time_us
        tap.cycle(frame, autopilot, (9000.0,) * 4, decoder.truth_array)
        decoder.truth_array = None
    return tap


def test_tap_records_the_same_through_a_recorder_tee_as_straight(tmp_path):
    """Through a RecorderTee (--foxglove), which has no `controllers`, `internals` or
    `truth_from_link`, internals go per topic and truth from the tap: the same records, byte
    for byte, as the recorder's worker makes from the HIL frames and the one snapshot."""
    counts, data = [], []
    for tee in (False, True):
        rec = FlightRecorder(tmp_path / f"tee{tee}.mcap", start_epoch_us=START_EPOCH_US)
        tap = _fly_tap(RecorderTee(rec, None) if tee else rec)
        rec.close()
        assert tap.errors == 0, tap.last_error
        assert tap.truth_by_recorder is not tee
        r = open_recording(rec.path)
        counts.append(r.message_counts())
        data.append({
            topic: [(t, bytes(d)) for _c, t, d in r.messages(topics=[topic])]
            for topic in counts[-1] if not topic.startswith("/mavlink/")
        })  # fmt: skip
    assert counts[0] == counts[1]
    assert counts[0]["/mavlink/hil/rx"] == 200 + 2 * 50
    assert counts[0]["/sim/truth"] == 50
    assert counts[0]["/fcu/state"] == 200 * 2500 // 20_000
    assert sum(1 for t in counts[0] if t.startswith("/fcu/")) >= 5
    assert data[0] == data[1]  # /sim/truth, /tf, /sim/pose, /sim/fix, /fcu/*, /events
    first = orjson.loads(data[0]["/sim/truth"][0][1])
    assert first["lat_deg"] == 473977418 * 1e-7 and first["on_ground"] is True


def test_truth_from_frames_follows_the_fcu_decoder_step_by_step():
    """`TruthFromFrames` gives at each HIL_SENSOR what the tap made from the HilDecoder:
    the array's time, its groups, lat/lon/alt of the step's HIL_STATE_QUATERNION (absent
    when the step had none or it was rejected); nothing for a step without a TRUTH array,
    another array name or a frame with a bad CRC."""
    reader = TruthFromFrames(TRUTH_GROUPS, "TRUTH")
    tap = RecordingTap(RecorderTee(None, None), lambda: 0)
    decoder = HilDecoder()
    got = []
    for i in range(12):
        frames = _sim_step_frames(i)
        if i == 4:
            frames = frames[1:]  # no HIL_STATE_QUATERNION this step: no lat/lon
        for raw in frames:
            sample = reader.feed(raw)
            msg_id = raw[7] | raw[8] << 8 | raw[9] << 16
            frame = decoder.feed_payload(msg_id, raw[10 : 10 + raw[1]])
            if sample is not None:
                assert frame is not None  # only at the HIL_SENSOR
                t, array = frame.time_us, decoder.truth_array
                want = tap._truth_values(array[1])
                if frame.truth is not None:
                    want.update(lat_deg=frame.truth.lat_deg, lon_deg=frame.truth.lon_deg,
                                alt_amsl_m=frame.truth.alt_amsl_m)  # fmt: skip
                assert sample == (array[0], want)
                assert orjson.dumps(sample[1]) == orjson.dumps(want)
                decoder.truth_array = None
                got.append((t, "lat_deg" in sample[1]))
    assert got == [(0, True), (10_000, False), (20_000, True)]
    bad = bytearray(_sim_step_frames(0)[1])
    bad[-1] ^= 0xFF  # the TRUTH array with a bad CRC is ignored
    other = mavlink.MAVLink_debug_float_array_message(0, b"OTHER", 1, [1.0] * 58).pack(
        mavlink.MAVLink(None)
    )
    for raw in (bytes(bad), bytes(other), _sim_step_frames(1)[0]):
        assert reader.feed(raw) is None
    with pytest.raises(ValueError, match=r"1\.\.58 floats"):
        TruthFromFrames([("x", 59)])
    with pytest.raises(ValueError, match="bad truth group"):
        TruthFromFrames([("x", 0)])
    with pytest.raises(ValueError, match="ASCII"):
        TruthFromFrames([("x", 1)], "A_VERY_LONG_NAME")


def test_internals_snapshot_writes_what_the_split_into_controllers_writes(tmp_path):
    """`internals` (one JSON object, split in the worker) writes the records of
    `controllers(_internals_topics(...))`: same topics, order, bytes and schemas, from a
    real Autopilot's dataclasses."""
    autopilot = Autopilot(ParameterStore(None), frame="X")
    snapshot = autopilot.internals()
    paths = {}
    for how in ("split", "snapshot", "plain"):  # plain: the tap's internals_plain() form
        paths[how] = tmp_path / f"{how}.mcap"
        with FlightRecorder(paths[how], start_epoch_us=START_EPOCH_US) as rec:
            for i in range(3):
                if how == "split":
                    rec.controllers(i * 20_000, _internals_topics(snapshot))
                elif how == "snapshot":
                    rec.internals(i * 20_000, snapshot)
                else:
                    rec.internals(i * 20_000, autopilot.internals_plain())
    split = open_recording(paths["split"])
    for how in ("snapshot", "plain"):
        snap = open_recording(paths[how])
        assert snap.message_counts() == split.message_counts()
        assert len(snap.message_counts()) >= 8
        assert [(c.topic, t, bytes(d)) for c, t, d in snap.messages()] == [
            (c.topic, t, bytes(d)) for c, t, d in split.messages()
        ]
        assert {c.topic: c.schema_data for c in snap.channels.values()} == {
            c.topic: c.schema_data for c in split.channels.values()
        }
    with FlightRecorder(tmp_path / "bad.mcap", start_epoch_us=0, backend="thread") as rec:
        with pytest.raises(TypeError, match="must be a mapping"):
            rec.internals(0, [1.0])
        rec.internals(0, {"bad name": {"x": 1.0}, "ok": {"y": 2.0}})
        rec.flush()
        assert rec.stats["op_errors"] == 1  # the bad topic only
        assert rec.stats["messages"] == {"/fcu/ok": 1, "/fcu/state": 1}


def test_frame_writer_records_what_mavlink_records_and_reports_errors(tmp_path):
    """The tap's fast frame path: same records as `mavlink` (new channels, non-bytes frames
    and out-of-range values take the checked path), never raises, and refuses once closed."""
    raws = [raw for _t, _l, _d, raw in vehicle_frames(n_s=0.2)]
    errors: list[Exception] = []
    clock = [0]
    paths = {}
    for how in ("mavlink", "writer"):
        paths[how] = tmp_path / f"{how}.mcap"
        rec = FlightRecorder(paths[how], start_epoch_us=START_EPOCH_US)
        frame = rec.frame_writer(lambda: clock[0], errors.append)
        for i, raw in enumerate(raws):
            clock[0] = i * 2500
            link, peer = ("hil", "p") if i % 3 else ("udp0", f"q{i // 7}")
            value = memoryview(raw) if i % 5 == 0 else raw
            if how == "mavlink":
                rec.mavlink(clock[0], link, "rx" if i % 2 else "tx", peer, value)
            else:
                frame(link, "rx" if i % 2 else "tx", peer, value)
            rec.tick()
        rec.close()
        if how == "writer":
            frame("hil", "rx", "p", raws[0])
    assert [type(e).__name__ for e in errors] == ["RecorderError"]
    a, b = open_recording(paths["mavlink"]), open_recording(paths["writer"])
    assert [(c.topic, c.metadata.get("peer"), t, bytes(d)) for c, t, d in a.messages()] == [
        (c.topic, c.metadata.get("peer"), t, bytes(d)) for c, t, d in b.messages()
    ]
    errors.clear()
    rec = FlightRecorder(tmp_path / "bad.mcap", start_epoch_us=0, backend="thread")
    frame = rec.frame_writer(lambda: clock[0], errors.append)
    frame("hil", "rx", "p", raws[0])
    clock[0] = -1
    frame("hil", "rx", "p", raws[0])  # known channel, bad time: the checked path says why
    clock[0] = 0
    frame("hil", "sideways", "p", raws[0])
    frame("hil", "rx", "p", b"\xfd" * 70_000)
    rec.close()
    assert [str(e).split(",")[0] for e in errors] == [
        "time_us must be a non-negative integer",
        "direction must be 'rx' or 'tx'",
        "raw must be one MAVLink frame (<= 65535 bytes)",
    ]
    assert open_recording(rec.path).message_counts() == {
        "/mavlink/hil/rx": 1,
        "/mavlink/decoded/HIL_SENSOR": 1,
    }


def _write_sink_file(path, frames, *, fast: bool) -> None:
    ops = [(OP_CHANNEL, 0, "hil", "rx", "p"), (OP_CHANNEL, 1, "gcs", "tx", "q")]
    records = [_record(t, 0 if link == "hil" else 1, raw) for t, link, _d, raw in frames]
    truth = [(OP_TRUTH, i * 10_000, {"pos_ned_m": [i, 0.0, -1.0], "q_wxyz": [1, 0, 0, 0]})
             for i in range(40)]  # fmt: skip
    sink = RecordingSink(path, start_epoch_us=START_EPOCH_US, fast_messages=fast)
    assert sink._appender.fast is fast
    sink.apply(ops + truth[:20])
    sink.apply([(OP_FRAMES, b"".join(records[: len(records) // 2]))])
    sink.flush()
    sink.apply([(OP_FRAMES, b"".join(records[len(records) // 2 :])), *truth[20:]])
    sink.close()


def test_fast_message_records_are_byte_identical_to_mcap_add_message(tmp_path, frames, monkeypatch):
    """The sink's MessageAppender writes what mcap's own Writer.add_message writes, byte for
    byte, chunk indexes and statistics included (here across many chunks: chunks closed by
    size and by flush), when it compresses at mcap's zstd level (3)."""
    monkeypatch.setattr("logs.sink.MCAP_CHUNK_SIZE", 4096)
    monkeypatch.setattr("logs.sink.ZSTD_LEVEL", 3)
    files = {}
    for fast in (True, False):
        path = tmp_path / f"fast{fast}.mcap"
        _write_sink_file(path, frames, fast=fast)
        files[fast] = path.read_bytes()
    assert files[True] == files[False]
    r = open_recording(tmp_path / "fastTrue.mcap")
    assert r.complete and r.indexed
    with open(tmp_path / "fastTrue.mcap", "rb") as f:
        assert len(make_reader(f).get_summary().chunk_indexes) > 5
    assert r.message_counts()["/mavlink/hil/rx"] == sum(1 for f in frames if f[1] == "hil")


def test_level_1_chunks_hold_the_same_records_and_indexes_as_mcap_writes(
    tmp_path, frames, monkeypatch
):
    """At the recorder's own zstd level the chunks differ only in their compressed bytes:
    every message (channel, times, data), every chunk index and the statistics are the same."""
    monkeypatch.setattr("logs.sink.MCAP_CHUNK_SIZE", 4096)
    summaries, messages = {}, {}
    for fast in (True, False):
        path = tmp_path / f"fast{fast}.mcap"
        _write_sink_file(path, frames, fast=fast)
        with open(path, "rb") as f:
            reader = make_reader(f)
            summary = reader.get_summary()
            summaries[fast] = (
                summary.statistics,
                [(c.message_start_time, c.message_end_time, c.uncompressed_size,
                  c.message_index_length, sorted(c.message_index_offsets))
                 for c in summary.chunk_indexes],
            )  # fmt: skip
            messages[fast] = [(ch.topic, m.log_time, m.data) for _s, ch, m in
                              reader.iter_messages(log_time_order=False)]  # fmt: skip
    assert summaries[True] == summaries[False]
    assert messages[True] == messages[False]
    assert len(messages[True]) > 2 * len(frames)
