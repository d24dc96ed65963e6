"""RecordingTap.cycle: ships through the recorder's `tick` once per `TICK_EVERY_CYCLES`
control cycles (the first cycle included), and records internals at 50 Hz of sim time."""

from __future__ import annotations

from fcu.app import INTERNALS_PERIOD_US, RecordingTap
from fcu.core.autopilot import Autopilot
from fcu.core.params import ParameterStore
from fcu.core.sensors import ImuSample, SensorFrame
from logs.reader import open_recording
from logs.recorder import FlightRecorder


def test_cycle_ticks_the_recorder_every_tick_every_cycles_and_records_internals(tmp_path):
    rec = FlightRecorder(tmp_path / "tap.mcap", start_epoch_us=0, backend="thread")
    ticks = []
    real_tick = rec.tick

    def counting_tick() -> None:
        ticks.append(clock[0])
        real_tick()

    rec.tick = counting_tick  # the tap takes the recorder's tick when it is made
    clock = [0]
    tap = RecordingTap(rec, lambda: clock[0])
    autopilot = Autopilot(ParameterStore(None), frame="X")
    imu = ImuSample(0, (0.0, 0.0, -9.81), (0.0, 0.0, 0.0))
    n = 10 * RecordingTap.TICK_EVERY_CYCLES + 3
    for i in range(n):
        clock[0] = i * 2500
        tap.cycle(SensorFrame(clock[0], imu), autopilot, None, None)
    rec.close()
    assert tap.errors == 0, tap.last_error
    every = RecordingTap.TICK_EVERY_CYCLES
    assert ticks == [k * every * 2500 for k in range(11)]
    counts = open_recording(rec.path).message_counts()
    assert counts["/fcu/state"] == -(-n * 2500 // INTERNALS_PERIOD_US)  # t = 0, 20 ms, ...
