"""`sim serve --stop-at S` / SIM_STOP_AT: the real sim process pauses at an exact sim time.

A trivial pymavlink autopilot answers every HIL_SENSOR (lockstep). Holding is proven without
wall-clock waits: TCP keeps order, so after our answer to the stop-time sensor, two PARAM_READ
round trips with no HIL_SENSOR in between mean the sim took no step after the stop time.
"""

from __future__ import annotations

import os

os.environ.setdefault("MAVLINK20", "1")  # before pymavlink picks its dialect

import numpy as np
import pytest
from pymavlink import mavutil

from sim.hil_messages import TRUTH_FIELDS
from sim.physics import VehicleModel, load_airframe

pytestmark = pytest.mark.e2e

AIRFRAME = "kisilowski2020"
STEP_US = 2500


class LockstepAutopilot:
    """Answers every HIL_SENSOR with a fixed command; records sensor times and TRUTH arrays."""

    def __init__(self, address: str, cmd) -> None:
        self.link = mavutil.mavlink_connection(address, source_system=1, source_component=1)
        self.controls = list(cmd) + [0.0] * 12
        self.sensor_times_us: list[int] = []
        self.truth: list[tuple[int, tuple[float, ...]]] = []

    def _recv(self, types: list[str]):
        msg = self.link.recv_match(type=types, blocking=True, timeout=10.0)
        assert msg is not None, f"nothing from the sim while waiting for {types}"
        return msg

    def run_until(self, time_us: int) -> None:
        """Lockstep until the HIL_SENSOR stamped `time_us` has been answered."""
        last = self.sensor_times_us[-1] if self.sensor_times_us else 0
        while last < time_us:
            msg = self._recv(["HIL_SENSOR", "DEBUG_FLOAT_ARRAY"])
            if msg.get_type() == "DEBUG_FLOAT_ARRAY":
                if msg.name == "TRUTH":
                    self.truth.append((msg.time_usec, tuple(msg.data)))
                continue
            last = msg.time_usec
            self.sensor_times_us.append(last)
            self.link.mav.hil_actuator_controls_send(last, self.controls, 0, 1)

    def read_param(self, name: str) -> tuple[float, list[str]]:
        """PARAM_REQUEST_READ round trip; returns the value and what arrived before the reply."""
        self.link.mav.param_request_read_send(1, 51, name.encode(), -1)
        before = []
        while True:
            msg = self._recv(["PARAM_VALUE", "HIL_SENSOR", "HIL_STATE_QUATERNION", "HIL_GPS"])
            if msg.get_type() == "PARAM_VALUE" and msg.param_id == name:
                return msg.param_value, before
            before.append(msg.get_type())

    def set_param(self, name: str, value: float) -> float:
        self.link.mav.param_set_send(1, 51, name.encode(), value, 9)
        while True:
            msg = self._recv(["PARAM_VALUE"])
            if msg.param_id == name:
                return msg.param_value

    def assert_held(self) -> None:
        """Two read round trips after the last answer, and no sensor among them."""
        for _ in range(2):
            _, before = self.read_param("SIM_STOP_AT")
            assert before == [], f"the sim kept stepping: {before}"

    def close(self) -> None:
        self.link.close()


def hover_cmd() -> list[float]:
    return [VehicleModel(load_airframe(AIRFRAME), spawn_alt_m=10.0).hover_throttle()] * 4


def test_sim_stops_exactly_at_the_stop_time_and_resumes_on_param_set(sim_process):
    sim = sim_process("--airframe", AIRFRAME, "--spawn-alt", "10", "--stop-at", "0.5")
    ap = LockstepAutopilot(sim.address, hover_cmd())
    ap.run_until(500_000)
    ap.assert_held()
    assert ap.sensor_times_us == [STEP_US * (k + 1) for k in range(200)]
    assert ap.read_param("SIM_STOP_AT")[0] == pytest.approx(0.5)

    # 1.1 s is not exact in float32 (1.10000002): the sim still holds at the 1.1 s step
    assert ap.set_param("SIM_STOP_AT", 1.1) == pytest.approx(1.1)
    ap.run_until(1_100_000)
    ap.assert_held()
    assert ap.sensor_times_us[-1] == 1_100_000
    assert ap.sensor_times_us[200:] == [500_000 + STEP_US * (k + 1) for k in range(240)]

    assert ap.set_param("SIM_STOP_AT", 0.0) == 0.0  # never stop again
    ap.run_until(1_500_000)
    assert ap.sensor_times_us[-1] == 1_500_000
    assert np.all(np.diff(ap.sensor_times_us) == STEP_US)
    ap.close()
    code, err = sim.stop()
    assert code == 0
    assert "holding at t=0.500000 s" in err and "holding at t=1.100000 s" in err
    assert "resumed at t=1.100000 s (no stop time)" in err


def _flight_with_a_disturbance_set_while_held(sim_process) -> list[tuple[int, tuple]]:
    sim = sim_process("--airframe", AIRFRAME, "--spawn-alt", "10", "--stop-at", "0.3")
    ap = LockstepAutopilot(sim.address, hover_cmd())
    ap.run_until(300_000)
    ap.assert_held()
    assert ap.set_param("SIM_DIST_FX", 2.0) == 2.0  # arrives at exactly t = 0.3 s
    assert ap.set_param("SIM_STOP_AT", 0.8) == pytest.approx(0.8)
    ap.run_until(800_000)
    ap.assert_held()
    ap.close()
    sim.stop()
    return ap.truth


def test_an_input_delivered_while_held_gives_a_bit_identical_flight(sim_process):
    first = _flight_with_a_disturbance_set_while_held(sim_process)
    second = _flight_with_a_disturbance_set_while_held(sim_process)
    assert [t for t, _ in first] == [2500] + [10_000 * (k + 1) for k in range(80)]  # 100 Hz
    assert first == second  # every float32 of the truth, bit for bit
    i_vel_n = TRUTH_FIELDS.index("vel_ned_m_s[0]")
    vel_n = {t: data[i_vel_n] for t, data in first}
    assert vel_n[300_000] == pytest.approx(0.0, abs=1e-6)  # level hover until the push
    # 2 N forward on 2.5 kg for 0.5 s: 0.4 m/s less drag (the vehicle stays level: no torque)
    assert 0.3 < vel_n[800_000] < 0.4 + 1e-3
