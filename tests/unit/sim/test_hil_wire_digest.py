"""The sim's lockstep output pinned bit for bit: a digest of every byte a `HilSession` sends
over 10 s of sim time for a scripted answer sequence, plus the final physics state.

Why: the lockstep hot path is hand-tuned (fused kernels, in-place packing); any change to it
must leave the wire bytes and the trajectory exactly as they were for the same seed and
inputs (determinism: same seed + same inputs -> the same flight, bit for bit). The sessions
are built the way `sim serve` builds them (`sim.cli.cmd_serve`: seeds, home, sensor rates,
wind binding); the answers go in through `HilSession.receive` as wire frames, with PARAM_SETs
(GPS loss and back, noise and disturbance changes) mixed into some reads. Each scenario's
digest was taken from the code before the fused step kernel (session 5); a mismatch means the
HIL bytes or the physics changed.
"""

from __future__ import annotations

import hashlib
import warnings

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from sim.geo import CMAC_HOME, GeoPoint
from sim.hil_messages import HilEncoder
from sim.hil_server import HilSession, StreamRates
from sim.physics import VehicleModel, load_airframe
from sim.sensors import SensorConfig, SensorSuite
from sim.sim_params import SimParams
from sim.wind_params import WindBinding
from sim.world import SimWorld, sensor_param_values

STEP_US = 2500
STEPS = 4000  # 10 s: GPS, battery, truth, ESC, baro and mag frames hundreds of times
AUTOPILOT = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
ARMED = mavlink2.MAV_MODE_FLAG_SAFETY_ARMED


def _session(airframe: str, seed: int, spawn_alt_m: float, wind_m_s: float, turb_m_s: float):
    """A session as `sim serve --airframe A --seed S --spawn-alt H --wind-speed W
    --turbulence T --gust 3,1.5,4` builds it (1200 Hz physics, 400 Hz sensors)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the paper airframe's idealised-rotor warning
        frame = load_airframe(airframe)
    wind = WindBinding(gusts=((3.0, 1.5, 4.0),))
    params = SimParams(
        {"SIM_WIND_SPD": wind_m_s, "SIM_WIND_DIR": 30.0, "SIM_WIND_TURB": turb_m_s,
         "SIM_SPEEDUP": 0.0, "SIM_STOP_AT": 0.0}
    )  # fmt: skip
    model = VehicleModel(
        frame, wind=wind.config(params), seed=seed, spawn_alt_m=spawn_alt_m, physics_rate_hz=1200.0
    )
    wind.model = model
    home = GeoPoint(*CMAC_HOME)
    sensors = SensorSuite(SensorConfig(), np.random.default_rng([seed, 0x5E45]), home)
    for name, value in sensor_param_values(sensors).items():
        params.set(name, value)
    world = SimWorld(
        model, sensors, step_us=STEP_US, params=params, spawn_alt_m=spawn_alt_m,
        apply_wind=wind.apply,
    )  # fmt: skip
    return HilSession(world, encoder=HilEncoder(1, 51), rates=StreamRates(), warn=None)


def _answer(time_us: int, cmd, armed: bool) -> bytes:
    controls = list(cmd) + [0.0] * 12
    mode = ARMED if armed else 0
    return mavlink2.MAVLink_hil_actuator_controls_message(time_us, controls, mode, 1).pack(
        AUTOPILOT
    )


def _param_set(name: str, value: float) -> bytes:
    return mavlink2.MAVLink_param_set_message(
        1, 51, name.encode(), value, mavlink2.MAV_PARAM_TYPE_REAL32
    ).pack(AUTOPILOT)


#: PARAM_SETs sent with the answer to the step of this index.
_PARAMS = {
    1200: [("SIM_GPS_DISABLE", 1.0)],
    1600: [("SIM_GPS_DISABLE", 0.0), ("SIM_ACC_RND", 0.2)],
    2400: [("SIM_DIST_FX", 1.5), ("SIM_MAG_RND", 10.0)],
    3200: [("SIM_DIST_FX", 0.0), ("SIM_BARO_RND", 0.5), ("SIM_GPS_LAG_MS", 60.0)],
}


def _run_digest(session: HilSession, hover: float, seed: int) -> str:
    rng = np.random.default_rng(seed + 100)
    h = hashlib.sha256()
    for i in range(STEPS):
        frames = session.step_frames()
        h.update(frames)
        t_us = session.last_sensor_us
        if i < 200:  # disarmed on the ground / idle
            cmd, armed = (0.0, 0.0, 0.0, 0.0), False
        else:
            base = min(1.0, hover * (1.08 if i < 1400 else 0.99))
            cmd = tuple(float(min(1.0, max(0.0, base + d))) for d in rng.normal(0.0, 0.02, 4))
            armed = True
        data = _answer(t_us, cmd, armed)
        for name, value in _PARAMS.get(i, ()):
            data += _param_set(name, value)
        reply = session.receive(data)
        h.update(reply)
        assert not session.awaiting_answer
    world = session.world
    h.update(world.state.buf.tobytes())
    h.update(world.model.state_vector().tobytes())
    h.update(np.array([world.consumed_mah, world.consumed_j]).tobytes())
    return h.hexdigest()


@pytest.mark.parametrize(
    ("airframe", "seed", "spawn_alt_m", "wind_m_s", "turb_m_s", "digest"),
    [
        (
            "kisilowski2020",
            0,
            0.0,
            0.0,
            0.0,
            "7c4a1309389be625781661de3ddb9db185dd7de0b43440e766212d8eca118fb6",
        ),
        (
            "iris",
            7,
            10.0,
            5.0,
            1.5,
            "31fd2f2913a67114e8916a73785226d3e47b16e2b211c82d0e44d5149281cd5c",
        ),
    ],
)
def test_lockstep_wire_bytes_and_trajectory_match_the_pinned_digest(
    airframe, seed, spawn_alt_m, wind_m_s, turb_m_s, digest
):
    session = _session(airframe, seed, spawn_alt_m, wind_m_s, turb_m_s)
    hover = session.world.model.hover_throttle()
    assert _run_digest(session, hover, seed) == digest
