"""The lockstep hot path against the reference: in-place step buffer and the fast answer decode.

`HilSession.step_frames` packs every frame of a step into one preallocated buffer; over 2 s of
a real (fast-path, `VehicleView`) world its bytes equal, step for step, a session whose encoder
packs everything with pymavlink. `HilSession.receive`'s clean-answer fast path leaves the
session (command, lockstep, armed, awaiting, counters) exactly where `HilDecoder.feed` alone
does, over a stream with corrupt, partial, signed, MAVLink 1 and other frames.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from sim.geo import DEFAULT_HOME
from sim.hil_messages import HilEncoder
from sim.hil_server import HilSession
from sim.physics import VehicleModel, load_airframe
from sim.physics.view import VehicleView
from sim.sensors import SensorConfig, SensorSuite
from sim.world import SimWorld
from tests.unit.sim.test_hil_codec import _steps
from tests.unit.sim.test_hil_lockstep import make_session
from tests.unit.sim.test_hil_messages import actuator, parse


def _real_session(encoder: HilEncoder) -> HilSession:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the paper airframe's idealised-rotor warning
        airframe = load_airframe("kisilowski2020")
    model = VehicleModel(airframe, spawn_alt_m=5.0, physics_rate_hz=1200.0, seed=3)
    sensors = SensorSuite(SensorConfig(), np.random.default_rng(3), DEFAULT_HOME)
    world = SimWorld(model, sensors, step_us=2500, spawn_alt_m=5.0)
    return HilSession(world, encoder=encoder, warn=None)


def test_step_buffer_bytes_equal_pymavlinks_frames_step_for_step():
    lean, ref = _real_session(HilEncoder()), _real_session(HilEncoder(lean=False))
    assert type(lean.world.state) is VehicleView  # the truth gather from the view is exercised
    rng = np.random.default_rng(7)
    kinds = set()
    for i in range(800):  # 2 s: GPS and battery (10 Hz) and every 100 Hz message several times
        cmd = tuple(float(x) for x in rng.uniform(0.3, 0.7, 4)) if i > 40 else (0.0,) * 4
        lean.motor_cmd_norm = ref.motor_cmd_norm = cmd
        got = lean.step_frames()
        want = ref.step()
        assert bytes(got) == want, f"step {i}"
        assert lean.last_sensor_frame == ref.last_sensor_frame and want.endswith(
            ref.last_sensor_frame
        )
        kinds.update(m.get_type() for m in parse(want))
    assert kinds == {
        "HIL_SENSOR", "HIL_GPS", "HIL_STATE_QUATERNION", "DEBUG_FLOAT_ARRAY", "BATTERY_STATUS",
        "ESC_TELEMETRY_1_TO_4",
    }  # fmt: skip


def test_truth_from_the_live_view_equals_truth_from_a_snapshot():
    session = _real_session(HilEncoder())
    session.motor_cmd_norm = (0.6, 0.5, 0.55, 0.45)
    for _ in range(200):
        session.step()
    view = session.world.state
    enc = HilEncoder()
    assert enc.truth_fields(view, 1234) == enc.truth_fields(view.snapshot(), 1234)


def _state(session: HilSession) -> tuple:
    c = session.counters
    return (
        session.motor_cmd_norm, session.lockstep, session.armed, session.awaiting_answer,
        session.handshake, c.frames, c.actuator, dict(c.dropped), c.drops,
        session.decoder.pending_bytes,
    )  # fmt: skip


@pytest.mark.parametrize("in_place", [False, True])
@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_fast_answer_path_leaves_the_session_where_the_parser_does(seed, in_place):
    """`receive` of a view of the server's buffer, or (in_place) `receive_from` the buffer
    itself (the answer decoded there by `sim.lockstep_kernel.clean_answer`)."""
    rbuf = bytearray(1 << 16)
    fast, _ = make_session()
    ref, _ = make_session()
    ref.decoder.clean_actuator = lambda data: None  # every byte through HilDecoder.feed
    rng = np.random.default_rng(seed + 90)
    fast_hits = 0
    for raw in _steps(seed):
        fast.step()
        ref.step()
        chunks = [raw]
        if rng.random() < 0.3:
            cut = int(rng.integers(0, len(raw)))
            chunks = [raw[:cut], raw[cut:]]
        for chunk in chunks:
            before = fast.counters.actuator
            if in_place:
                rbuf[: len(chunk)] = chunk
                got = fast.receive_from(rbuf, len(chunk))
            else:  # as the server hands it over: a view of its receive buffer
                got = fast.receive(memoryview(bytearray(chunk)))
            assert got == ref.receive(chunk)
            fast_hits += fast.counters.actuator - before
            assert _state(fast) == _state(ref)
    assert fast_hits > 50


def test_fast_answer_path_takes_trimmed_armed_and_zero_controls():
    session, _ = make_session()
    session.step()
    t = session.last_sensor_us
    for controls, mode, armed in (([0.0] * 4, 0, False), ([0.5, 0.0, 0.0, 0.0], 128, True)):
        assert session.receive(actuator(t, controls, mode=mode)) == b""
        assert session.motor_cmd_norm == tuple(controls) and session.armed is armed
        assert session.lockstep and not session.awaiting_answer
    assert session.counters.actuator == 2 and session.counters.drops == 0
