"""Recorder cost per MAVLink frame and throughput (prints figures; run with ./dev bench)."""

from __future__ import annotations

import time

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
