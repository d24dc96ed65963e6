"""Recorder cost per MAVLink frame and throughput (prints figures; run with ./dev bench)."""

from __future__ import annotations

import time

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from logs.reader import open_recording
from logs.recorder import FlightRecorder
from logs.sink import OP_MAVLINK, RecordingSink

N = 30_000


def _frames() -> list[bytes]:
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    sensor = mavlink.MAVLink_hil_sensor_message(
        1, 0.1, 0.2, -9.8, 0.01, 0.02, 0.03, 0.2, 0.0, 0.4, 1013.0, 0.0, 12.0, 25.0, 0x1FFF, 0
    )
    act = mavlink.MAVLink_hil_actuator_controls_message(1, [0.5] * 16, 0, 1)
    att = mavlink.MAVLink_attitude_message(1, 0.1, 0.2, 0.3, 0.01, 0.02, 0.03)
    return [bytes(m.pack(mav)) for m in (sensor, act, att)]


@pytest.mark.bench
@pytest.mark.parametrize("backend", ["process", "thread"])
def test_recorder_cost_per_frame(tmp_path, backend):
    raws = _frames()
    rec = FlightRecorder(tmp_path / f"{backend}.mcap", start_epoch_us=0, backend=backend)
    time.sleep(0.5)  # worker start-up is not part of the per-frame cost
    cpu0, wall0 = time.process_time(), time.perf_counter()
    for i in range(N):
        rec.mavlink(i * 833, "hil", "rx", "127.0.0.1:4560", raws[i % 3])
    wall_calls = time.perf_counter() - wall0
    rec.close()
    wall_total = time.perf_counter() - wall0
    cpu = time.process_time() - cpu0
    assert open_recording(rec.path).message_counts()["/mavlink/hil/rx"] == N
    print(
        f"\n[{backend}] mavlink() call: {wall_calls / N * 1e6:.2f} us/frame (wall, caller "
        f"thread incl. GIL contention); recording-process CPU {cpu / N * 1e6:.2f} us/frame; "
        f"end-to-end {N / wall_total:,.0f} frames/s "
        f"({wall_total / N * 1e6:.1f} us/frame incl. decode+JSON+zstd); "
        f"file {rec.stats['bytes'] / N:.0f} B/frame"
    )


@pytest.mark.bench
def test_sink_cost_breakdown(tmp_path):
    raws = _frames()
    sink = RecordingSink(tmp_path / "sink.mcap", start_epoch_us=0)
    ops = [(OP_MAVLINK, i * 833, "hil", "rx", "p", raws[i % 3]) for i in range(N)]
    t = time.perf_counter()
    sink.apply(ops)
    sink.flush()
    dt = time.perf_counter() - t
    sink.close()
    print(
        f"\n[sink] raw + pymavlink decode + JSON + MCAP + zstd: {dt / N * 1e6:.1f} us/frame "
        f"({N / dt:,.0f} frames/s on one core)"
    )


@pytest.mark.bench
def test_recorder_cost_per_fcu_cycle_on_the_flight_thread(tmp_path):
    """What one fcu cycle's recording costs the flight thread (issue 6): 4 frames + a sim
    truth record every cycle, controller internals every 8th (50 Hz of a 400 Hz loop)."""
    from fcu.app import _internals_topics
    from fcu.core.autopilot import Autopilot
    from fcu.core.params import ParameterStore
    from fcu.link.hil import TRUTH_GROUPS, decode_truth_array

    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    raws = [
        bytes(mavlink.MAVLink_attitude_message(i, 0.1, 0.2, 0.3, 0, 0, 0).pack(mav))
        for i in range(4)
    ]
    autopilot = Autopilot(ParameterStore(None), frame="X")
    truth_array = [0.0] * sum(size for _name, size in TRUTH_GROUPS)
    rec = FlightRecorder(tmp_path / "cycle.mcap", start_epoch_us=0)
    time.sleep(0.5)  # worker start-up
    n, worst_s = 4000, 0.0
    cpu0 = time.thread_time()
    for c in range(n):
        t0 = time.perf_counter()
        t_us = c * 2500
        for raw in raws:
            rec.mavlink(t_us, "hil", "rx", "127.0.0.1:4560", bytearray(raw))  # fresh objects
        rec.truth(t_us, decode_truth_array(truth_array))
        if c % 8 == 0:
            for name, values in _internals_topics(autopilot.internals()).items():
                rec.controller(t_us, name, values)
        worst_s = max(worst_s, time.perf_counter() - t0)
        time.sleep(0.0005)  # the rest of the cycle, GIL released (as in select())
    cpu_s = time.thread_time() - cpu0
    rec.close()
    assert rec.stats["messages"]["/mavlink/hil/rx"] == 4 * n
    print(
        f"\n[fcu cycle] recording on the flight thread: {cpu_s / n * 1e6:.0f} us CPU/cycle "
        f"(incl. internals() and truth decode), worst cycle {worst_s * 1e3:.2f} ms; "
        f"shed {rec.stats['shed']}"
    )


@pytest.mark.bench
def test_frame_decode_lean_vs_pymavlink():
    """The recorder worker decodes every frame to JSON: lean path vs pymavlink's decode, µs per
    frame over the per-step HIL traffic and typical telemetry, interleaved, best of 5."""
    from logs.mavlink_json import FrameDecoder

    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    frames = [
        bytes(m.pack(mav))
        for m in (
            mavlink.MAVLink_hil_sensor_message(
                1,
                0.1,
                0.2,
                -9.8,
                0.01,
                0.02,
                0.03,
                0.2,
                0.0,
                0.4,
                1013.0,
                0.0,
                12.0,
                25.0,
                0x1FFF,
                0,
            ),
            mavlink.MAVLink_hil_actuator_controls_message(123, [0.5] * 4 + [0.0] * 12, 1, 1),
            mavlink.MAVLink_attitude_message(1, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6),
            mavlink.MAVLink_global_position_int_message(1, 1, 2, 3, 4, 5, 6, 7, 8),
            mavlink.MAVLink_statustext_message(6, b"EKF3 IMU0 is using GPS", 0, 0),
        )
    ]
    from logs.mavlink_json import FrameJson
    from logs.sink import dumps

    decoder = FrameDecoder()
    kinds = {raw[7] | raw[8] << 8 | raw[9] << 16: None for raw in frames}
    kinds = {msgid: FrameJson.build(msgid) for msgid in kinds}
    pairs = [(kinds[raw[7] | raw[8] << 8 | raw[9] << 16].encode, raw) for raw in frames]

    def dict_then_dumps(raw: bytes) -> bytes:  # what the sink wrote before FrameJson
        _name, fields = decoder.decode(raw)
        fields["header"]["link"] = "hil"
        fields["header"]["direction"] = "rx"
        return dumps(fields)

    best = {"pymavlink": float("inf"), "lean": float("inf"), "json": float("inf"),
            "frame_json": float("inf")}  # fmt: skip
    reps = 4000
    for _ in range(5):
        for name, decode in (("pymavlink", decoder.decode_pymavlink), ("lean", decoder.decode),
                             ("json", dict_then_dumps)):  # fmt: skip
            t0 = time.thread_time()
            for _ in range(reps):
                for raw in frames:
                    decode(raw)
            best[name] = min(best[name], (time.thread_time() - t0) / (reps * len(frames)) * 1e6)
        t0 = time.thread_time()
        for _ in range(reps):
            for encode, raw in pairs:
                encode(raw, "hil", "rx")
        best["frame_json"] = min(
            best["frame_json"], (time.thread_time() - t0) / (reps * len(frames)) * 1e6
        )
    assert all(encode(raw, "hil", "rx") == dict_then_dumps(raw) for encode, raw in pairs)
    print(
        f"\nframe -> JSON-ready dict: pymavlink {best['pymavlink']:.2f} µs, lean "
        f"{best['lean']:.2f} µs per frame ({best['pymavlink'] / best['lean']:.1f}x)"
    )
    print(
        f"frame -> decoded JSON bytes (CPU per frame): lean dict + orjson {best['json']:.2f} µs, "
        f"FrameJson.encode {best['frame_json']:.2f} µs ({best['json'] / best['frame_json']:.1f}x)"
    )


@pytest.mark.bench
def test_chunk_compression_zstd_level_1_vs_mcap_default_3(tmp_path, monkeypatch):
    """The recorder's chunks (raw frames + decoded JSON of the per-step HIL traffic): CPU time
    to compress one 4 MiB chunk at zstd level 1 (the sink's `ZSTD_LEVEL`) vs mcap's default 3,
    interleaved, best of 5, and the ratio each reaches."""
    import zstandard

    from logs import sink as sink_module

    captured: list[bytes] = []
    compressor = zstandard.ZstdCompressor

    class _Capture:
        def __init__(self, level: int) -> None:
            self._zstd = compressor(level=level)

        def compress(self, data: bytes) -> bytes:
            captured.append(data)
            return self._zstd.compress(data)

    monkeypatch.setattr(sink_module.zstandard, "ZstdCompressor", _Capture)
    rng = np.random.default_rng(6)  # noisy sensor values, as in flight (repeats compress 30:1)
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=51)
    ops = []
    for i in range(N):
        imu = rng.normal(0.0, 0.05, 9) + np.array((0.0, 0.0, -9.81, 0.0, 0.0, 0.0, 0.2, 0.0, 0.4))
        sensor = mavlink.MAVLink_hil_sensor_message(
            i * 2500, *imu.tolist(), 1013.0 + rng.normal(0, 0.1), 0.0, 12.0, 25.0, 0x1FFF, 0
        )
        act = mavlink.MAVLink_hil_actuator_controls_message(
            i * 2500, (0.5 + rng.normal(0, 0.01, 4)).tolist() + [0.0] * 12, 1, 1
        )
        ops.append((OP_MAVLINK, i * 2500, "hil", "rx", "p", bytes(sensor.pack(mav))))
        ops.append((OP_MAVLINK, i * 2500, "hil", "tx", "p", bytes(act.pack(mav))))
    sink = RecordingSink(tmp_path / "chunks.mcap", start_epoch_us=0)
    sink.apply(ops)
    sink.close()
    monkeypatch.undo()
    data = max(captured, key=len)
    best = {1: float("inf"), 3: float("inf")}
    sizes = {}
    for _ in range(5):
        for level in best:
            zstd = zstandard.ZstdCompressor(level=level)
            t0 = time.process_time()
            sizes[level] = len(zstd.compress(data))
            best[level] = min(best[level], time.process_time() - t0)
    mb = len(data) / 1e6
    print(
        f"\nzstd on a {mb:.1f} MB recorder chunk: level 1 {mb / best[1]:.0f} MB/s "
        f"(ratio {len(data) / sizes[1]:.1f}), level 3 {mb / best[3]:.0f} MB/s "
        f"(ratio {len(data) / sizes[3]:.1f}): level 1 takes {best[1] / best[3]:.2f}x the CPU"
    )
    assert sizes[1] < len(data) and sizes[3] < len(data)
