"""The one-call lockstep step (`sim.lockstep_kernel`) against the Python path it replaces.

Its conversions must give the Python ones' numbers bit for bit (geodetic, round-and-clip, the
X.25 CRC), and a session stepping through it must send the bytes of a session that packs
every step in Python, through the rare turns too: GPS and battery steps, noise refills, a
diverged state, a refused command, a model last stepped with another duration.
"""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
from fastcrc.crc16 import mcrf4xx

from sim import lockstep_kernel as K
from sim.geo import CMAC_HOME, DEFAULT_HOME, GeoPoint, LocalTangentFrame
from sim.hil_messages import HilEncoder, _clip_int, _u16_cm
from sim.hil_server import HilSession
from sim.physics import VehicleModel, load_airframe
from sim.sensors import SensorConfig, SensorSuite
from sim.world import SimWorld
from tests.unit.sim.test_hil_messages import parse


@pytest.mark.parametrize(
    "home", [GeoPoint(*CMAC_HOME), GeoPoint(51.5, -0.12, 30.0), GeoPoint(-89.9, 179.9, 3000.0)]
)
def test_geodetic_conversion_equals_the_python_one_bit_for_bit(home):
    frame = LocalTangentFrame(home)
    geo = K.geo_vector(frame)
    rng = np.random.default_rng(1)
    points = np.concatenate(
        [rng.normal(0.0, 50.0, (3000, 3)), rng.uniform(-1e5, 1e5, (1000, 3))]
    ).tolist()
    for n, e, d in points:
        want = frame.ned_to_geodetic((n, e, d))
        got = K.ned_to_geodetic(n, e, d, geo)
        assert got == (want.lat_deg, want.lon_deg, want.alt_amsl_m), (n, e, d)


def test_round_and_clip_equal_the_python_ones():
    rng = np.random.default_rng(2)
    values = np.concatenate(
        [
            rng.normal(0.0, 1e5, 2000),
            np.arange(-50.5, 50.5, 0.5),  # ties go to even, as round()
            [math.nan, math.inf, -math.inf, 1e300, -1e300, 2.0**31 + 0.5, -0.0],
        ]
    ).tolist()
    for v in values:
        for lo, hi in ((-32767, 32767), (0, 65535), (-(2**31), 2**31 - 1)):
            assert K.clip_int(v, lo, hi) == _clip_int(v, lo, hi), (v, lo, hi)
        assert K.u16_cm(v / 1e3) == _u16_cm(v / 1e3), v


def test_x25_crc_equals_fastcrcs():
    rng = np.random.default_rng(3)
    for n in (0, 1, 9, 64, 255):
        data = rng.integers(0, 256, n + 1, dtype=np.uint8)
        extra = int(data[-1])
        want = mcrf4xx(bytes((extra,)), mcrf4xx(data[:n].tobytes()))
        assert K._x25(data, 0, n, extra) == want


def _session(*, kernel: bool, seed: int = 3, airframe: str = "kisilowski2020") -> HilSession:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the paper airframe's idealised-rotor warning
        frame = load_airframe(airframe)
    model = VehicleModel(frame, spawn_alt_m=5.0, physics_rate_hz=1200.0, seed=seed)
    sensors = SensorSuite(SensorConfig(), np.random.default_rng(seed), DEFAULT_HOME)
    world = SimWorld(model, sensors, step_us=2500, spawn_alt_m=5.0, on_divergence=None)
    session = HilSession(world, encoder=HilEncoder(), warn=None)
    if not kernel:
        session._kernel_args = None  # every step through the Python packing
    return session


def test_kernel_steps_send_the_bytes_of_python_packed_steps_through_the_rare_turns():
    fast, ref = _session(kernel=True), _session(kernel=False)
    assert fast._kernel_args is not None
    rng = np.random.default_rng(4)
    for i in range(1200):  # 3 s: GPS, battery, noise refills, then a divergence
        cmd = tuple(float(x) for x in rng.uniform(0.3, 0.7, 4)) if i > 40 else (0.0,) * 4
        if i == 600:  # a torque past any range (forced here): the world resets to spawn
            for s in (fast, ref):
                s.world.model.set_disturbance((0.0, 0.0, 0.0), (0.0, 0.0, 1.0e4))
        if i == 900:  # someone stepped the model with another duration: the kernel steps aside
            for s in (fast, ref):
                s.world.model.advance_fast(cmd, 0.001, s.world.state.buf)
        fast.motor_cmd_norm = ref.motor_cmd_norm = cmd
        got = bytes(fast.step_frames())
        assert got == ref.step(), f"step {i}"
        assert fast.last_sensor_frame == ref.last_sensor_frame and got.endswith(
            fast.last_sensor_frame
        )
        assert fast.encoder.seq == ref.encoder.seq and fast.last_sensor_us == ref.last_sensor_us
    assert fast.world.divergences == ref.world.divergences >= 1
    assert (fast.world.consumed_mah, fast.world.consumed_j) == (
        ref.world.consumed_mah,
        ref.world.consumed_j,
    )
    assert np.array_equal(fast.world.model.state_vector(), ref.world.model.state_vector())
    kinds = {m.get_type() for m in parse(got)}
    assert "HIL_SENSOR" in kinds


def test_readings_after_kernel_steps_are_the_latest_values():
    fast, ref = _session(kernel=True), _session(kernel=False)
    for s in (fast, ref):
        s.motor_cmd_norm = (0.5, 0.5, 0.5, 0.5)
        for _ in range(37):  # stop between GPS steps, mag and baro not due on the last
            s.step_frames()
    # a sample outside the session (e.g. an in-process caller) sees the kernel's latest readings
    t_us = fast.world.time_us + 1  # nothing due: every reading is the latest kept one
    got = fast.world.sensors.sample(fast.world.state, t_us)
    want = ref.world.sensors.sample(ref.world.state, t_us)
    assert (got.imu, got.baro, got.mag, got.gps) == (want.imu, want.baro, want.mag, want.gps)
    assert got.imu_updated is want.imu_updated is False


def test_a_bad_command_is_refused_with_the_general_message():
    session = _session(kernel=True)
    session.motor_cmd_norm = (0.5, math.nan, 0.5, 0.5)
    with pytest.raises(ValueError, match="finite"):
        session.step_frames()
    session.motor_cmd_norm = ("a", 0.5, 0.5, 0.5)
    with pytest.raises(ValueError, match="4 numbers"):
        session.step_frames()
    assert session.world.steps == 0
    session.motor_cmd_norm = (0.5, 0.5, 0.5, 0.5)
    assert parse(bytes(session.step_frames()))[-1].get_type() == "HIL_SENSOR"


def test_the_reference_encoder_and_signing_take_the_python_path():
    ref = HilSession(_session(kernel=True).world, encoder=HilEncoder(lean=False), warn=None)
    assert ref._kernel_args is None


def test_the_answer_decoded_in_place_equals_the_python_decode():
    from pymavlink.dialects.v20 import ardupilotmega as mavlink2

    from sim.hil_codec import clean_actuator_frame

    mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    buf = bytearray(1 << 16)
    addresses = K.rx_addresses(buf, np.zeros(16, dtype=np.float32))
    frames = []
    for time_us, controls, mode, flags in (
        (2500, [0.5, 0.25, 1.0, 0.0], 128, 1),  # armed: the whole payload
        (5000, [0.0] * 4, 0, 1),  # disarmed: controls trimmed away
        (7500, [0.3, 0.0, 0.0, 0.0], 0, 0),  # trimmed mid-controls, no lockstep flag
        (0, [1.5, 0.2, 0.2, 0.2], 0, 1),  # out of range: the general path clamps and counts
        (2**63 + 5, [0.1] * 4, 0, 1),  # beyond int64: the general path decodes it
    ):
        msg = mavlink2.MAVLink_hil_actuator_controls_message(
            time_us, controls + [0.0] * 12, mode, flags
        )
        frames.append(msg.pack(mav))
    good = frames[0]
    frames += [good[:-1] + bytes([good[-1] ^ 1]), good[:-3], good + good[:5], b"\xfe" + good[1:]]
    decoded = 0
    for frame in frames:
        buf[: len(frame)] = frame
        time_us, c0, c1, c2, c3, lockstep, mode = K.clean_answer_entry(addresses, len(frame))
        want = clean_actuator_frame(frame)
        in_range = want is not None and all(0.0 <= c <= 1.0 for c in want[2:6])
        if want is None or not in_range or want[0] >= 2**63:
            assert time_us == -1, frame
            continue
        decoded += 1
        assert (time_us, lockstep, c0, c1, c2, c3, mode) == (want[0], want[1] & 1, *want[2:])
    assert decoded == 3
