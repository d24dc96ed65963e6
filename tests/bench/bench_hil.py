"""Lockstep HIL step rate: the real `sim` process at --speed max vs a minimal pymavlink client.

Prints steps/s and the real-time factor (sim seconds per wall second) for the two-process
lockstep loop, and the in-process cost of one HilSession step (physics + sensors + encoding).
"""

from __future__ import annotations

import socket
import time

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from sim.geo import DEFAULT_HOME
from sim.hil_server import HilSession
from sim.physics import VehicleModel, load_airframe
from sim.sensors import SensorConfig, SensorSuite
from sim.world import SimWorld
from tests.e2e.conftest import start_sim

pytestmark = pytest.mark.bench

STEP_S = 0.0025


def _lockstep(sock: socket.socket, steps: int, hover: float) -> float:
    rx = mavlink2.MAVLink(None)
    tx = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    controls = [hover] * 4 + [0.0] * 12
    done = 0
    t0 = time.perf_counter()
    while done < steps:
        for msg in rx.parse_buffer(sock.recv(65536)) or []:
            if msg.get_type() == "HIL_SENSOR":
                sock.sendall(
                    mavlink2.MAVLink_hil_actuator_controls_message(
                        msg.time_usec, controls, 0, 1
                    ).pack(tx)
                )
                done += 1
    return time.perf_counter() - t0


def test_two_process_lockstep_step_rate():
    sim = start_sim("--airframe", "kisilowski2020", "--spawn-alt", "10")
    try:
        hover = VehicleModel(load_airframe("kisilowski2020")).hover_throttle()
        sock = socket.create_connection((sim.host, sim.port))
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        _lockstep(sock, 400, hover)  # warm-up (numba cache load, first sends)
        steps = 8000
        wall_s = _lockstep(sock, steps, hover)
        sock.close()
    finally:
        sim.stop()
    rate = steps / wall_s
    print(
        f"\nHIL lockstep (sim process + minimal pymavlink client, TCP loopback, 400 Hz steps, "
        f"3 RK4 sub-steps): {rate:,.0f} steps/s, real-time factor {rate * STEP_S:.1f}x, "
        f"{1e6 / rate:.0f} µs per round trip"
    )
    assert rate > 0


def test_in_process_session_step_cost():
    airframe = load_airframe("kisilowski2020")
    model = VehicleModel(airframe, spawn_alt_m=10.0, physics_rate_hz=1200.0)
    sensors = SensorSuite(SensorConfig(), np.random.default_rng(0), DEFAULT_HOME)
    session = HilSession(SimWorld(model, sensors, step_us=2500, spawn_alt_m=10.0), warn=None)
    hover = model.hover_throttle()
    session.motor_cmd_norm = (hover,) * 4
    for _ in range(400):
        session.step()
    n = 8000
    t0 = time.perf_counter()
    for _ in range(n):
        model.advance((hover,) * 4, STEP_S)
    physics_us = (time.perf_counter() - t0) / n * 1e6
    t0 = time.perf_counter()
    for _ in range(n):
        session.step()
    step_us = (time.perf_counter() - t0) / n * 1e6
    print(
        f"\nHilSession.step in process: {step_us:.1f} µs/step "
        f"(physics advance alone {physics_us:.1f} µs; "
        f"sensors + encoding {step_us - physics_us:.1f} µs)"
        f" -> {1e6 / step_us * STEP_S:.0f}x real time without sockets or client"
    )
    assert step_us > 0
