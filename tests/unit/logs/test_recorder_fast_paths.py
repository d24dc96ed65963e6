"""FlightRecorder's cheap paths write what its checked paths write: internals encoded by
orjson without options (falling back to the options for numpy and non-str keys), and the
worker pipe fed by `writev` of length and pickle buffers, partial writes included."""

from __future__ import annotations

import os
import signal

import numpy as np
import orjson
import pytest

from logs.reader import open_recording
from logs.recorder import _JSON_OPTS, FlightRecorder
from logs.sink import OP_INTERNALS

from .conftest import START_EPOCH_US, vehicle_frames


def _queued_internals(values) -> bytes:
    """The JSON `internals` queues for `values` (thread backend: nothing ships inline)."""
    rec = FlightRecorder.__new__(FlightRecorder)  # only the queue: no sink, no worker
    rec._queue, rec._closed, rec._next_ship = [], False, float("inf")
    rec.internals(40_000, values)
    ((op, t, blob),) = rec._queue
    assert (op, t) == (OP_INTERNALS, 40_000)
    return blob


@pytest.mark.parametrize(
    "values",
    [
        {"state": 1.5, "rate": {"roll": {"p": 0.25, "limited": False}}, "q": (1.0, 0.0)},
        {"nav": {"pos_ned_m": np.array([1.0, -2.5, 3.25])}, "x": np.float64(0.1)},
        {"n": {1: 2.0, 3: 4.0}},  # non-str keys: orjson needs OPT_NON_STR_KEYS
        {"mode": "GUIDED", "armed": True, "none": None, "big": 1e300, "tiny": -5e-324},
    ],
)
def test_internals_json_is_what_the_options_encoding_gives(values):
    assert _queued_internals(values) == orjson.dumps(values, option=_JSON_OPTS)


def test_internals_refuses_bad_time_and_non_mappings_as_before():
    with pytest.raises(TypeError, match="must be a mapping"):
        _queued_internals([1.0])
    rec = FlightRecorder.__new__(FlightRecorder)
    rec._queue, rec._closed, rec._next_ship = [], False, float("inf")
    with pytest.raises(ValueError, match="non-negative"):
        rec.internals(-1, {"x": 1.0})
    with pytest.raises(TypeError, match="integer number of microseconds"):
        rec.internals("soon", {"x": 1.0})
    rec.internals(np.int64(20_000), {"x": 1.0})  # integral non-int times are taken
    rec.internals(40_000.0, {"x": 1.0})
    assert [(op[1], type(op[1])) for op in rec._queue] == [(20_000, int), (40_000, int)]


def test_a_worker_stopped_mid_write_gets_every_frame_once_it_resumes(tmp_path, monkeypatch):
    """With the worker stopped, the (one-page) pipe fills and `writev` writes part of a
    batch; what is left waits as buffers (no copy) and follows in order: every frame in the
    file, byte for byte, none twice."""
    frames = vehicle_frames(n_s=6.0)
    path = tmp_path / "stopped.mcap"
    monkeypatch.setattr("logs.recorder._PIPE_BYTES", 4096)
    rec = FlightRecorder(path, start_epoch_us=START_EPOCH_US, ship_interval_s=0.001)
    rec.flush()
    os.kill(rec._proc.pid, signal.SIGSTOP)
    try:
        want = []
        for k in range(12):  # ~360 kB of frames against a 4 kB pipe
            for t_us, link, direction, raw in frames:
                t = k * 6_000_000 + t_us
                rec.mavlink(t, link, direction, "p", raw)
                want.append((t, link, direction, raw))
            with rec._lock:
                rec._pump(0.0)
        assert rec.stats["unsent_bytes"] > 0  # the pipe took part of it: a partial writev
        assert isinstance(rec._out[0], bytes | memoryview)
    finally:
        os.kill(rec._proc.pid, signal.SIGCONT)
    rec.close()
    r = open_recording(path)
    got = [
        (t // 1000 - START_EPOCH_US, ch.metadata["link"], ch.metadata["direction"], bytes(d))
        for ch, t, d in r.messages()
        if ch.message_encoding == "mavlink"
    ]
    assert sorted(got) == sorted(want)
    assert len(got) == len(want)
