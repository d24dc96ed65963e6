"""Fuzz both ends of the HIL link: the fcu's decoder (+ its control core) and the sim's session.

fcu side: mutated sim traffic goes through the fcu link parser and `fcu.link.hil.HilDecoder`;
every frame it lets through must be finite, and the real `Autopilot` stepped on those frames
never raises. sim side: mutated autopilot traffic into `HilSession.receive(bytes)` never raises,
motor commands stay finite in [0, 1], parameters stay finite, and lockstep survives: a clean
answer (re-asked with `resend_sensor()` when corrupt input may have swallowed it) always
releases the next step, and sim time only moves forward.
"""

from __future__ import annotations

import math
from collections import Counter

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from fcu.core import Autopilot, ParameterStore
from fcu.link.hil import HilDecoder as FcuHilDecoder
from fcu.link.transports import Link
from sim.geo import CMAC_HOME, GeoPoint
from sim.hil_server import HilSession
from sim.physics import VehicleModel, load_airframe
from sim.sensors import SensorConfig, SensorSuite
from sim.world import SimWorld
from tests.fuzz.mutators import FrameMutator, scaled

pytestmark = pytest.mark.filterwarnings("ignore:airframe")

SIM_TYPES = ["HIL_SENSOR", "HIL_GPS", "HIL_STATE_QUATERNION", "BATTERY_STATUS",
             "ESC_TELEMETRY_1_TO_4", "ESC_STATUS", "DEBUG_FLOAT_ARRAY", "PARAM_VALUE"]  # fmt: skip
AUTOPILOT_TYPES = ["HIL_ACTUATOR_CONTROLS", "PARAM_REQUEST_LIST", "PARAM_REQUEST_READ",
                   "PARAM_SET", "HEARTBEAT", "COMMAND_LONG", "HIL_CONTROLS"]  # fmt: skip
FCU_FRAMES = 15000
SIM_FRAMES = 10000


def _all_finite(values) -> bool:
    if values is None:
        return True
    if isinstance(values, int | float):
        return math.isfinite(values)
    return all(_all_finite(v) for v in values)


class _SimLink(Link):
    """The fcu's link parser with no socket: bytes in, `Received` out."""

    def __init__(self) -> None:
        super().__init__("hil", 1, 1)

    def feed(self, data: bytes) -> list:
        out: list = []
        self._parse(("127.0.0.1", 4560), data, out)
        return out


def test_fcu_hil_decoder_passes_only_finite_frames_and_the_core_never_raises():
    rng = np.random.default_rng(7)
    mut = FrameMutator(rng, types=SIM_TYPES, src_system=1, src_component=51)
    link, dec = _SimLink(), FcuHilDecoder()
    ap = Autopilot(ParameterStore(), frame="X")
    kinds: Counter[str] = Counter()
    frames = bad = 0
    n = scaled(FCU_FRAMES)
    for _ in range(n):
        m = mut.mutant()
        kinds[m.kind] += 1
        for rx in link.feed(m.data):
            frame = dec.feed(rx)
            if frame is None:
                continue
            frames += 1
            parts = {
                "imu": (frame.imu.accel_frd_m_s2, frame.imu.gyro_frd_rad_s),
                "baro": None if frame.baro is None else (frame.baro.pressure_pa,),
                "mag": None if frame.mag is None else frame.mag.field_frd_gauss,
                "gps": None if frame.gps is None else (frame.gps.lat_deg, frame.gps.lon_deg,
                                                      frame.gps.alt_amsl_m, frame.gps.vel_ned_m_s),
                "battery": None if frame.battery is None else (frame.battery.voltage_v,),
                "truth": None if frame.truth is None else (frame.truth.q_wxyz,
                                                          frame.truth.omega_frd_rad_s),
            }  # fmt: skip
            bad_parts = [k for k, v in parts.items() if not _all_finite(v)]
            bad += bool(bad_parts)
            assert not bad_parts, f"non-finite {bad_parts} passed to the core"
            out = ap.step(frame)
            assert _all_finite(out.motor_cmd_norm)
    print(f"\nfcu HIL fuzz: {n} inputs {dict(kinds)}: {frames} frames to the core, "
          f"rejected {dec.counters.rejected}, rx_bad {link.counters.rx_bad}")  # fmt: skip
    assert link.counters.rx_bad > 0 and dec.counters.rejected > 0
    # the decoder still decodes a clean frame, with its own time
    clean = mavlink2.MAVLink_hil_sensor_message(
        10**12, 0, 0, -9.8, 0, 0, 0, 0.2, 0, 0.4, 1013.25, 0, 0, 20, 0x1FFF, 0
    )
    raw = bytes(clean.pack(mavlink2.MAVLink(None, srcSystem=1, srcComponent=51)))
    got = []
    for _ in range(6):  # the sim keeps sending; a bogus signed 255-byte frame eats up to 280 B
        got += [dec.feed(rx) for rx in link.feed(raw)]
    assert any(f is not None and f.time_us == 10**12 for f in got)


def _session() -> HilSession:
    model = VehicleModel(load_airframe("kisilowski2020"), seed=1, spawn_alt_m=0.0)
    home = GeoPoint(*CMAC_HOME)
    sensors = SensorSuite(SensorConfig.noiseless(), np.random.default_rng(2), home)
    return HilSession(SimWorld(model, sensors, step_us=2500), warn=None)


_FCU_ENCODER = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)


def _answer(t_us: int, motors: float = 0.1) -> bytes:
    """The fcu's lockstep answer; the sequence number runs on, as the real fcu's does."""
    msg = mavlink2.MAVLink_hil_actuator_controls_message(t_us, [motors] * 16, 0, 1)
    raw = bytes(msg.pack(_FCU_ENCODER))
    _FCU_ENCODER.seq = (_FCU_ENCODER.seq + 1) % 256
    return raw


def _sim_fuzz() -> dict[str, int]:
    rng = np.random.default_rng(11)
    session = _session()
    session.connect()
    names = list(session.world.params.names())
    mut = FrameMutator(rng, types=AUTOPILOT_TYPES, param_names=names, src_system=1,
                       src_component=1)  # fmt: skip
    kinds: Counter[str] = Counter()
    resends = steps = silent_stalls = wedges = 0
    last_t = -1
    session.step()
    session.receive(_answer(session.last_sensor_us))  # lockstep declared
    n = scaled(SIM_FRAMES)
    for i in range(n):
        m = mut.mutant()
        kinds[m.kind] += 1
        session.receive(m.data)
        cmd = session.motor_cmd_norm
        assert all(math.isfinite(c) and 0.0 <= c <= 1.0 for c in cmd), cmd
        if i % 4 == 3:  # a lockstep step: garbage before the answer must not stall it
            if not session.ready():
                session.receive(_answer(session.last_sensor_us))
            for _ in range(12):  # a bogus length byte can swallow several answers
                if session.ready() or session.world.held:  # held at SIM_STOP_AT: no stall
                    break
                if session.answer_may_be_lost():
                    session.resend_sensor()  # the server re-asks; the autopilot answers again
                    resends += 1
                else:  # answer swallowed and the server would not know to re-ask
                    silent_stalls += 1
                session.receive(_answer(session.last_sensor_us))
            if not (session.ready() or session.world.held):  # a parser wedge: must not happen
                wedges += 1
                session.decoder.reset_stream()
                session.receive(_answer(session.last_sensor_us))
            assert session.ready() or session.world.held
            if session.world.held:
                session.world.set_param("SIM_STOP_AT", 0.0)
            session.step()
            steps += 1
            assert session.last_sensor_us > last_t
            last_t = session.last_sensor_us
    for name in names:
        assert math.isfinite(session.world.params.get(name)), name
    print(
        f"\nsim HIL fuzz: {n} inputs {dict(kinds)}: {steps} lockstep steps, {resends} resends, "
        f"drops {session.counters.dropped}, silent stalls {silent_stalls}, wedges {wedges}"
    )
    assert session.counters.total_dropped() > n // 10
    state = session.world.step((0.0,) * 4)[0]
    assert _all_finite(tuple(state.pos_ned_m)) and _all_finite(tuple(state.q_wxyz))
    return {"silent_stalls": silent_stalls, "wedges": wedges, "resends": resends}


def test_sim_hil_session_survives_garbage_and_keeps_lockstep():
    """No exception, finite commands/params/state, time forward; a lost answer is always noticed
    (`answer_may_be_lost()`) and recovered by re-sending the sensor (as HilServer does), never
    by resetting the parser (a wedge)."""
    got = _sim_fuzz()
    assert got["wedges"] == 0 and got["silent_stalls"] == 0, got
    assert got["resends"] > 0, got  # the fuzz does swallow answers


def test_sim_survives_diverged_physics_at_the_disturbance_parameter_limits():
    """A PARAM_SET far past the documented range is clamped to it, and a moment that still spins
    the vehicle past the physical rate limit resets it to spawn: lockstep keeps serving, time
    runs on, every frame encodes (no NaN reaches BATTERY_STATUS)."""
    session = _session()
    session.world.on_divergence = None
    assert session.world.set_param("SIM_DIST_MZ", 100.0) == 5.0  # clamped to the rig's limit
    session.world.set_param("SIM_DIST_MX", 5.0)
    last_t = -1
    for _ in range(800):  # 2 s of sim time
        session.step()
        assert session.last_sensor_us > last_t
        last_t = session.last_sensor_us
        session.receive(_answer(session.last_sensor_us))
    assert session.world.divergences >= 1
    assert session.world.time_us == 800 * 2500
    state = session.world.state
    assert _all_finite(tuple(state.q_wxyz)) and _all_finite(float(state.battery_voltage_v))


def test_sim_hil_session_notices_an_answer_swallowed_by_a_corrupt_frame_start():
    """Regression: a bogus length byte holds the answer as payload with no drop counted yet;
    the pending partial frame must still flag the answer as maybe lost (was a silent stall)."""
    session = _session()
    session.connect()
    session.step()
    session.receive(_answer(session.last_sensor_us))  # lockstep declared
    session.step()
    # a MAVLink 2 header declaring a 250-byte payload, then the real answer: swallowed
    session.receive(bytes([0xFD, 250, 0, 0, 0, 1, 1, 93, 0, 0]) + _answer(session.last_sensor_us))
    assert not session.ready()
    assert session.answer_may_be_lost(), "the server must know to re-send the sensor"
