"""Lockstep protocol logic (sans-I/O HilSession): no step without the answer, params, schedule."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from sim.geo import DEFAULT_HOME
from sim.hil_server import BAD_PARAM, HilSession
from sim.sensors import SensorConfig, SensorSuite
from sim.sim_params import SIM_PARAM_SPECS
from sim.world import SimWorld, substeps_per_step
from tests.unit.sim.standin_model import StandInModel
from tests.unit.sim.test_hil_messages import AUTOPILOT, actuator, parse


def make_session(spawn_alt_m: float = 10.0, **kwargs) -> tuple[HilSession, StandInModel]:
    model = StandInModel(spawn_alt_m)
    sensors = SensorSuite(SensorConfig.noiseless(), np.random.default_rng(0), DEFAULT_HOME)
    world = SimWorld(model, sensors, step_us=2500, spawn_alt_m=spawn_alt_m)
    return HilSession(world, warn=None, **kwargs), model


def sensor_times(data: bytes) -> list[int]:
    return [m.time_usec for m in parse(data) if m.get_type() == "HIL_SENSOR"]


def test_without_lockstep_flag_the_session_never_waits():
    session, _ = make_session()
    for _ in range(5):
        assert session.ready()
        session.step()
        session.receive(actuator(0, [0.1] * 4, flags=0))
    assert session.ready() and not session.lockstep


def test_lockstep_blocks_until_the_answer_to_the_last_sensor_arrives():
    session, model = make_session()
    assert sensor_times(session.step()) == [2500]
    session.receive(actuator(2500, [0.2] * 4, flags=1))  # declares lockstep, answers 2500
    assert session.lockstep and session.ready()
    assert sensor_times(session.step()) == [5000]
    assert not session.ready()
    session.receive(actuator(2500, [0.7] * 4, flags=1))  # stale: answers an older sensor
    assert not session.ready()
    assert session.motor_cmd_norm == pytest.approx((0.7,) * 4)  # still applied
    session.receive(actuator(5000, [0.3] * 4, flags=1))
    assert session.ready()
    session.step()
    assert model.advance_calls[-1] == (pytest.approx((0.3,) * 4), pytest.approx(0.0025))
    assert len(model.advance_calls) == 3


def test_answer_with_zero_time_releases_the_step():
    session, _ = make_session()
    session.step()
    session.receive(actuator(2500, [0.0] * 4))
    session.step()
    session.receive(actuator(0, [0.0] * 4))
    assert session.ready()


def test_zero_command_until_the_first_actuator_message():
    session, model = make_session()
    session.step()
    session.step()
    assert [c for c, _ in model.advance_calls] == [(0.0,) * 4, (0.0,) * 4]


def test_each_step_ends_with_hil_sensor_and_streams_run_at_their_rates():
    session, _ = make_session()
    counts: dict[str, int] = {}
    for _ in range(399):  # t = 2.5 ms .. 997.5 ms: one second of slots
        msgs = parse(session.step())
        assert msgs[-1].get_type() == "HIL_SENSOR"
        for m in msgs:
            counts[m.get_type()] = counts.get(m.get_type(), 0) + 1
        session.receive(actuator(session.last_sensor_us, [0.0] * 4))
    assert counts == {
        "HIL_SENSOR": 399,
        "HIL_GPS": 10,
        "HIL_STATE_QUATERNION": 100,
        "DEBUG_FLOAT_ARRAY": 100,  # "TRUTH", beside every HIL_STATE_QUATERNION
        "BATTERY_STATUS": 10,
        "ESC_TELEMETRY_1_TO_4": 100,
    }


def test_sim_time_is_exact_integer_microseconds():
    session, _ = make_session()
    times = []
    for _ in range(4000):
        times.extend(sensor_times(session.step()))
    assert times == [2500 * (k + 1) for k in range(4000)]


def test_reconnect_forgets_lockstep_and_command_but_keeps_the_world():
    session, model = make_session()
    session.step()
    session.receive(actuator(2500, [0.9] * 4))
    session.step()
    z_before = model.z_m
    session.connect()
    assert session.ready() and not session.lockstep
    assert session.motor_cmd_norm == (0.0,) * 4
    assert model.z_m == z_before and session.world.time_us == 5000


def test_param_request_list_answers_every_sim_param_in_index_order():
    session, _ = make_session()
    msgs = parse(
        session.receive(mavlink2.MAVLink_param_request_list_message(1, 51).pack(AUTOPILOT))
    )
    assert [m.param_id for m in msgs] == [s.name for s in SIM_PARAM_SPECS]
    assert [m.param_index for m in msgs] == list(range(len(SIM_PARAM_SPECS)))
    assert {m.param_count for m in msgs} == {len(SIM_PARAM_SPECS)}


def test_param_set_applies_disturbance_w_at_run_time_and_replies():
    session, model = make_session()
    data = mavlink2.MAVLink_param_set_message(1, 51, b"SIM_DIST_FZ", -4.0, 9).pack(AUTOPILOT)
    (reply,) = parse(session.receive(data))
    assert (reply.param_id, reply.param_value) == ("SIM_DIST_FZ", -4.0)
    assert model.disturbance[0] == pytest.approx([0.0, 0.0, -4.0])


def test_param_set_clamps_refuses_nan_and_counts_unknown_names():
    session, _ = make_session()
    set_ = lambda name, v: parse(  # noqa: E731
        session.receive(mavlink2.MAVLink_param_set_message(1, 51, name, v, 9).pack(AUTOPILOT))
    )
    (clamped,) = set_(b"SIM_WIND_SPD", 500.0)
    assert clamped.param_value == 50.0
    (unchanged,) = set_(b"SIM_WIND_SPD", math.nan)
    assert unchanged.param_value == 50.0
    assert set_(b"SIM_NO_SUCH", 1.0) == []
    assert session.counters.dropped[BAD_PARAM] == 2


def test_param_read_by_name_and_index():
    session, _ = make_session()
    by_name = mavlink2.MAVLink_param_request_read_message(1, 51, b"SIM_GPS_LAG_MS", -1)
    (reply,) = parse(session.receive(by_name.pack(AUTOPILOT)))
    assert reply.param_value == 120.0 and reply.param_id == "SIM_GPS_LAG_MS"
    by_index = mavlink2.MAVLink_param_request_read_message(1, 51, b"", 0)
    (reply,) = parse(session.receive(by_index.pack(AUTOPILOT)))
    assert reply.param_id == "SIM_WIND_SPD"


def test_gps_disable_param_loses_the_fix():
    session, _ = make_session()
    session.receive(
        mavlink2.MAVLink_param_set_message(1, 51, b"SIM_GPS_DISABLE", 1, 9).pack(AUTOPILOT)
    )
    fixes = []
    for _ in range(80):
        fixes += [m.fix_type for m in parse(session.step()) if m.get_type() == "HIL_GPS"]
    assert fixes == [1, 1, 1]  # t = 2.5, 100, 200 ms


def test_speedup_param_calls_the_pacing_hook():
    speeds = []
    session, _ = make_session(on_speed=speeds.append)
    session.receive(
        mavlink2.MAVLink_param_set_message(1, 51, b"SIM_SPEEDUP", 0.0, 9).pack(AUTOPILOT)
    )
    assert speeds == [0.0]


def test_physics_rate_rounds_up_to_whole_substeps():
    assert substeps_per_step(1000.0, 2500) == 3
    assert substeps_per_step(1200.0, 2500) == 3
    assert substeps_per_step(400.0, 2500) == 1
    assert substeps_per_step(1000.0, 1000) == 1
    with pytest.raises(ValueError):
        substeps_per_step(0.0, 2500)


def test_first_sensor_of_a_new_client_waits_for_its_answer_then_streams_if_silent():
    session, _ = make_session()
    session.step()
    assert not session.ready()  # handshake: waiting for the first answer
    session.end_handshake()  # the server gave up (PX4-style client that needs a stream first)
    assert session.ready()
    session.step()
    assert session.ready()  # real-time streaming, no lockstep yet
    session.connect()
    session.step()
    assert not session.ready()
    session.receive(actuator(0, [0.0] * 4, flags=0))  # a non-lockstep answer ends it too
    session.step()
    assert session.ready()


def _in_lockstep() -> HilSession:
    session, _ = make_session()
    session.step()
    session.receive(actuator(2500, [0.1] * 4, flags=1))  # declares lockstep, answers 2500
    session.step()  # sensor 5000, awaiting its answer
    assert session.lockstep and not session.ready()
    return session


# a MAVLink 2 header declaring a 250-byte payload: pymavlink holds what follows as its payload
BOGUS_LONG_FRAME_START = bytes([0xFD, 250, 0, 0, 0, 1, 1, 93, 0, 0])


def test_answer_swallowed_by_a_long_bogus_frame_is_flagged_before_any_drop_is_counted():
    session = _in_lockstep()
    session.receive(BOGUS_LONG_FRAME_START + actuator(5000, [0.4] * 4, flags=1))
    assert session.counters.total_dropped() == 0  # the bogus frame has not completed yet
    assert session.decoder.pending_bytes > 0
    assert not session.ready()
    assert session.answer_may_be_lost()
    # the server re-asks; each re-answer feeds the bogus frame until it completes (bad CRC),
    # after which an answer parses and releases the step
    answers = 0
    while not session.ready():
        assert session.answer_may_be_lost()
        assert sensor_times(session.resend_sensor()) == [5000]
        session.receive(actuator(5000, [0.4] * 4, flags=1))
        answers += 1
        assert answers <= 8
    assert answers >= 5  # the 262-byte bogus frame eats 6 44-byte answers; a drop only at the end
    assert session.counters.total_dropped() >= 1 and session.resends == answers
    assert session.motor_cmd_norm == pytest.approx((0.4,) * 4)
    assert not session.answer_may_be_lost()
    assert sensor_times(session.step()) == [7500]


def test_clean_link_never_flags_the_answer_as_lost():
    session = _in_lockstep()
    assert not session.answer_may_be_lost()  # waiting, nothing received: just a slow autopilot
    session.receive(mavlink2.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3).pack(AUTOPILOT))
    assert not session.answer_may_be_lost() and not session.ready()
    answer = actuator(5000, [0.2] * 4, flags=1)
    session.receive(answer[:40])  # a TCP read boundary inside the answer: pending, transient
    assert session.decoder.pending_bytes == 40
    session.receive(answer[40:])
    assert session.decoder.pending_bytes == 0
    assert session.ready() and not session.answer_may_be_lost()
    session.step()
    session.receive(actuator(7500, [0.2] * 4, flags=1))
    assert session.ready() and not session.answer_may_be_lost()
    assert session.resends == 0 and session.counters.total_dropped() == 0


def test_pending_partial_frame_is_not_flagged_outside_lockstep():
    session, _ = make_session()
    session.step()
    session.end_handshake()  # a silent client: real-time streaming, no lockstep
    session.receive(BOGUS_LONG_FRAME_START)
    assert session.decoder.pending_bytes > 0
    assert session.ready() and not session.answer_may_be_lost()
