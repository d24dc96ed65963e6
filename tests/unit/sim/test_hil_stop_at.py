"""SIM_STOP_AT: the world holds at an exact sim time and resumes on PARAM_SET (sans-I/O)."""

from __future__ import annotations

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from sim.geo import DEFAULT_HOME
from sim.hil_server import HilSession
from sim.sensors import SensorConfig, SensorSuite
from sim.sim_params import STOP_AT_MAX_S, SimParams
from sim.world import SimWorld, stop_step_for
from tests.unit.sim.standin_model import StandInModel
from tests.unit.sim.test_hil_messages import AUTOPILOT, actuator, parse


def make_session(stop_at_s: float = 0.0) -> tuple[HilSession, StandInModel]:
    model = StandInModel(10.0)
    sensors = SensorSuite(SensorConfig.noiseless(), np.random.default_rng(0), DEFAULT_HOME)
    params = SimParams({"SIM_STOP_AT": stop_at_s})
    world = SimWorld(model, sensors, step_us=2500, params=params, spawn_alt_m=10.0)
    return HilSession(world, warn=None), model


def run_lockstep(session: HilSession, max_steps: int) -> list[int]:
    """Step while the session is ready, answering every sensor; the HIL_SENSOR times sent."""
    times = []
    for _ in range(max_steps):
        if not session.ready():
            break
        for m in parse(session.step()):
            if m.get_type() == "HIL_SENSOR":
                times.append(m.time_usec)
        session.receive(actuator(session.last_sensor_us, [0.2] * 4, flags=1))
    return times


def param_set(session: HilSession, name: str, value: float) -> float:
    msg = mavlink2.MAVLink_param_set_message(1, 51, name.encode(), value, 9)
    (reply,) = parse(session.receive(msg.pack(AUTOPILOT)))
    assert reply.get_type() == "PARAM_VALUE" and reply.param_id == name
    return reply.param_value


def test_the_last_sensor_sent_is_stamped_with_the_stop_time():
    session, model = make_session(0.25)
    times = run_lockstep(session, 1000)
    assert times == [2500 * (k + 1) for k in range(100)]
    assert session.world.held and not session.ready()
    assert len(model.advance_calls) == 100
    with pytest.raises(RuntimeError, match="SIM_STOP_AT"):
        session.step()


def test_a_held_world_answers_params_and_resumes_on_a_later_stop_time():
    session, model = make_session(0.25)
    run_lockstep(session, 1000)
    read = mavlink2.MAVLink_param_request_read_message(1, 51, b"SIM_STOP_AT", -1)
    (reply,) = parse(session.receive(read.pack(AUTOPILOT)))
    assert reply.param_value == pytest.approx(0.25)
    assert not session.ready()  # a read does not resume
    assert param_set(session, "SIM_STOP_AT", 0.5) == pytest.approx(0.5)
    times = run_lockstep(session, 1000)
    assert times == [250_000 + 2500 * (k + 1) for k in range(100)]
    assert session.world.held
    assert param_set(session, "SIM_STOP_AT", 0.0) == 0.0  # 0 = never stop again
    assert len(run_lockstep(session, 300)) == 300
    assert session.world.time_us == 500_000 + 300 * 2500
    assert len(model.advance_calls) == 500


def test_a_stop_time_already_passed_holds_at_once():
    session, _ = make_session()
    run_lockstep(session, 40)
    assert param_set(session, "SIM_STOP_AT", 0.05) == pytest.approx(0.05)
    assert session.world.held and not session.ready()
    assert session.world.time_us == 100_000


def test_stop_at_zero_never_holds():
    session, _ = make_session(0.0)
    assert len(run_lockstep(session, 500)) == 500
    assert not session.world.held


@pytest.mark.parametrize(
    ("stop_at_s", "step"),
    [
        (1.0, 400),
        (float(np.float32(1.1)), 440),  # 1.10000002 s on the wire: still the 1.1 s step
        (float(np.float32(0.3)), 120),
        (float(np.float32(600.0025)), 240_001),
        (float(np.float32(32767.5)), 13_107_000),
        (0.0025, 1),
        (0.001, 1),  # not on the grid: the next step after it
        (1.001, 401),
    ],
)
def test_stop_time_snaps_to_the_step_it_names_despite_float32(stop_at_s, step):
    assert stop_step_for(stop_at_s, 2500) == step


def test_stop_time_range_and_bad_values():
    assert stop_step_for(0.0, 2500) == 0
    with pytest.raises(ValueError, match="stop time"):
        stop_step_for(-1.0, 2500)
    with pytest.raises(ValueError, match="stop time"):
        stop_step_for(float("nan"), 2500)
    session, _ = make_session()
    assert param_set(session, "SIM_STOP_AT", 1e9) == STOP_AT_MAX_S  # clamped to its range
    assert param_set(session, "SIM_STOP_AT", -5.0) == 0.0
