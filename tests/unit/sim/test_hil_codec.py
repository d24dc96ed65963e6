"""The sim's lean HIL codec against pymavlink, byte for byte and event for event.

Encoding: `hil_sensor_frame` (what `HilEncoder.hil_sensor` sends every step) equals pymavlink's
`MAVLink_hil_sensor_message(...).pack(mav)` bytes, NaN, infinities, zero tails and sequence
wrap included. Decoding: a byte stream of what an autopilot may send (actuator commands with
NaN / out-of-range / all-zero controls, parameter requests, heartbeats, MAVLink 1 frames,
signed frames, bad CRCs, garbage, truncated frames), cut into TCP-like chunks, gives through
the lean `HilDecoder.feed` exactly the events, counters and pending bytes of pymavlink alone.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from sim.geo import DEFAULT_HOME, LocalTangentFrame
from sim.hil_codec import decode_actuator_payload, hil_sensor_frame, split_frames, x25_crc
from sim.hil_messages import HilDecoder, HilEncoder, fields_updated
from sim.physics.view import VehicleView
from sim.sensors import (
    BaroReading,
    ImuReading,
    MagReading,
    SensorConfig,
    SensorReadings,
    SensorSuite,
)
from tests.unit.sim.test_sensors import make_state

NAN = float("nan")


class _PymavlinkDecoder(HilDecoder):
    """The reference: the decoder as it was (pymavlink for every byte)."""

    def feed(self, data: bytes):
        events: list = []
        self._feed_pymavlink(data, events)
        return events


def _value(rng: np.random.Generator) -> float:
    r = rng.random()
    if r < 0.05:
        return NAN
    if r < 0.08:
        return -math.inf
    if r < 0.35:
        return 0.0
    return float(rng.normal(0.0, 50.0))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_hil_sensor_frame_is_pymavlinks_bytes(seed):
    rng = np.random.default_rng(seed)
    mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=51)
    mav.seq = 250
    for _ in range(50):
        fields = (
            int(rng.integers(0, 2**50)),
            *(_value(rng) for _ in range(13)),
            int(rng.integers(0, 2**13)) if rng.random() < 0.8 else 0,
            int(rng.integers(0, 2)),
        )
        want = mavlink2.MAVLink_hil_sensor_message(*fields).pack(mav)
        assert hil_sensor_frame(fields, mav.seq, 1, 51) == want
        mav.seq = (mav.seq + 1) % 256


def test_encoder_hil_sensor_is_pymavlinks_frame_and_shares_the_sequence():
    suite = SensorSuite(SensorConfig(), np.random.default_rng(0), DEFAULT_HOME)
    state = make_state(pos=(0.0, 0.0, -10.0), omega=(0.1, 0.2, 0.3))
    enc = HilEncoder()
    ref = mavlink2.MAVLink(None, srcSystem=1, srcComponent=51)
    parser = mavlink2.MAVLink(None)
    seqs = []
    for i in range(300):
        if i % 3:
            r = suite.sample(state, 2500 * (i + 1))
            frame = enc.hil_sensor(r)  # lean
            want = mavlink2.MAVLink_hil_sensor_message(
                r.time_us, *r.imu.accel_frd_m_s2, *r.imu.gyro_frd_rad_s, *r.mag.field_frd_gauss,
                r.baro.pressure_pa * 0.01, 0.0, r.baro.pressure_alt_m, r.baro.temperature_c,
                fields_updated(r), 0,
            ).pack(ref)  # fmt: skip
            assert frame == want
        else:
            frame = enc.param_value("SIM_SPEEDUP", 1.0, 1, 0)  # pymavlink
        ref.seq = (ref.seq + 1) % 256
        seqs.append(parser.parse_buffer(frame)[0].get_seq())
    assert seqs == [i % 256 for i in range(300)]


def _actuator(rng, mav) -> bytes:
    controls = [_value(rng) if rng.random() < 0.5 else float(rng.random()) for _ in range(4)]
    controls += [0.0] * 12
    if rng.random() < 0.1:
        controls = [0.0] * 16  # trimmed to one byte of payload tail
    msg = mavlink2.MAVLink_hil_actuator_controls_message(
        int(rng.integers(0, 2**40)), controls, int(rng.choice([0, 128])), int(rng.integers(0, 2))
    )
    return msg.pack(mav)


def _steps(seed: int) -> list[bytes]:
    rng = np.random.default_rng(seed)
    mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    signed = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    signed.signing.secret_key = bytes(range(32))
    signed.signing.sign_outgoing = True
    signed.signing.timestamp = 1
    v1 = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    others = [
        mavlink2.MAVLink_param_request_list_message(1, 51),
        mavlink2.MAVLink_param_request_read_message(1, 51, b"SIM_SPEEDUP", -1),
        mavlink2.MAVLink_param_set_message(1, 51, b"SIM_WIND_SPD", 3.0, 9),
        mavlink2.MAVLink_heartbeat_message(2, 3, 0, 0, 0, 3),
        mavlink2.MAVLink_command_long_message(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0),
    ]
    steps = []
    for _ in range(150):
        raw = _actuator(rng, mav)
        r = rng.random()
        if r < 0.05:
            b = bytearray(raw)
            b[-2] ^= 0xFF
            raw = bytes(b)
        elif r < 0.08:
            raw = raw[: int(rng.integers(1, len(raw)))]
        elif r < 0.11:
            raw = rng.integers(0, 256, int(rng.integers(1, 30)), dtype=np.uint8).tobytes() + raw
        elif r < 0.13:
            raw = mavlink2.MAVLink_hil_actuator_controls_message(7, [0.5] * 16, 0, 1).pack(signed)
        elif r < 0.15:
            raw = mavlink2.MAVLink_hil_actuator_controls_message(8, [0.5] * 16, 0, 1).pack(
                v1, force_mavlink1=True
            )
        elif r < 0.25:
            raw = others[int(rng.integers(0, len(others)))].pack(mav) + raw
        mav.seq = (mav.seq + 1) % 256
        steps.append(raw)
    return steps


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_lean_decoder_gives_pymavlinks_events_counters_and_pending_bytes(seed):
    lean, ref = HilDecoder(), _PymavlinkDecoder()
    rng = np.random.default_rng(seed + 50)
    n_events = 0
    for step in _steps(seed):
        if rng.random() < 0.3:
            cut = int(rng.integers(0, len(step)))
            chunks = [step[:cut], step[cut:]]
        else:
            chunks = [step]
        for chunk in chunks:
            got, want = lean.feed(chunk), ref.feed(chunk)
            assert got == want
            assert lean.pending_bytes == ref.pending_bytes
            n_events += len(want)
    assert n_events > 100
    assert lean.counters == ref.counters
    assert lean.counters.dropped.get("bad_crc", 0) > 0


def test_actuator_payload_decodes_trimmed_payloads_as_zero_padded():
    mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    raw = mavlink2.MAVLink_hil_actuator_controls_message(0, [0.0] * 16, 0, 0).pack(mav)
    assert len(raw) == 10 + 1 + 2  # MAVLink 2 kept one payload byte
    (frame,), rest = split_frames(raw)
    assert rest == len(raw) and frame[0] == 93
    assert decode_actuator_payload(raw[10:-2]) == (0, (0.0,) * 16, 0, 0)


def test_x25_crc_is_mavlinks():
    data = bytes(range(100, 250))
    assert x25_crc(data, 108) == mavlink2.x25crc(data + bytes([108])).crc


@pytest.mark.parametrize("seed", [0, 1])
def test_lean_encoder_writes_pymavlinks_bytes_for_every_sim_message(seed):
    rng = np.random.default_rng(seed)
    lean, ref = HilEncoder(lean=True), HilEncoder(lean=False)
    frame = LocalTangentFrame(DEFAULT_HOME)
    suite = SensorSuite(SensorConfig(), np.random.default_rng(seed), DEFAULT_HOME)
    for i in range(40):
        state = make_state(
            pos=tuple(rng.normal(0.0, 30.0, 3)),
            vel=tuple(rng.normal(0.0, 5.0, 3)),
            omega=tuple(rng.normal(0.0, 1.0, 3)),
            motor_omega=tuple(rng.uniform(0.0, 900.0, 4)) if i % 3 else (0.0,) * 4,
        )
        t = 2500 * (i + 1)
        r = suite.sample(state, t)
        assert lean.hil_sensor(r) == ref.hil_sensor(r)
        assert lean.hil_state_quaternion(state, t, frame) == ref.hil_state_quaternion(
            state, t, frame
        )
        assert lean.truth_array(state, t) == ref.truth_array(state, t)
        assert lean.esc_telemetry(state) == ref.esc_telemetry(state)
        assert lean.battery_status(state, 10.0, 20.0) == ref.battery_status(state, 10.0, 20.0)


@pytest.mark.filterwarnings("ignore:overflow encountered in cast:RuntimeWarning")  # 1e39
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_in_place_sensor_and_state_frames_are_pymavlinks_bytes_for_any_values(seed):
    """`write_hil_sensor` (its trim computed from the updated bits) and the 100 Hz frames from
    one read of a live view (`gather`) against pymavlink, over readings with every
    combination of updated sensors (none too), NaN, infinities and zeros, and views holding
    the same; TRUTH packed from the gathered floats equals numpy's cast, beyond float32 too."""
    rng = np.random.default_rng(seed)
    lean, ref = HilEncoder(lean=True), HilEncoder(lean=False)
    frame = LocalTangentFrame(DEFAULT_HOME)
    buf = bytearray(512)
    out = memoryview(buf)
    for i in range(200):
        vec = [_value(rng) for _ in range(10)]
        r = SensorReadings(
            time_us=int(rng.integers(0, 2**50)),
            imu=ImuReading(tuple(vec[0:3]), tuple(vec[3:6])),
            baro=BaroReading(_value(rng), _value(rng), _value(rng)),
            mag=MagReading(tuple(vec[6:9])),
            gps=None,
            imu_updated=bool(i & 1),
            baro_updated=bool(i & 2),
            mag_updated=bool(i & 4),
            gps_updated=False,
        )
        end = lean.write_hil_sensor(r, buf, out, 7)
        assert bytes(buf[7:end]) == ref.hil_sensor(r)
        view = VehicleView()
        view.buf[:] = [_value(rng) if rng.random() < 0.3 else rng.normal(0, 40) for _ in view.buf]
        end = lean.write_state_quaternion(view, r.time_us, frame, buf, out, 3)
        assert bytes(buf[3:end]) == ref.hil_state_quaternion(view, r.time_us, frame)
        gathered = lean.gather(view)
        lean._mav.seq = ref._mav.seq  # from here on: several lean frames per reference frame
        end = lean.write_state_quaternion(view, r.time_us, frame, buf, out, 3, gathered)
        assert bytes(buf[3:end]) == ref.hil_state_quaternion(view, r.time_us, frame)
        lean._mav.seq = ref._mav.seq
        end = lean.write_esc_telemetry(view, buf, out, 5, gathered)
        assert bytes(buf[5:end]) == ref.esc_telemetry(view)
        if i % 5 == 0:
            view.buf[int(rng.integers(1, 41))] = 1e39  # beyond float32: TRUTH carries inf
        else:
            lean._mav.seq = ref._mav.seq
            end = lean.write_truth(view, r.time_us, buf, out, 0, lean.gather(view))
            assert bytes(buf[:end]) == ref.truth_array(view, r.time_us)
        lean._mav.seq = 0  # the two TRUTH frames below share one sequence number
        packed = bytes(buf[: lean.write_truth(view, r.time_us, buf, out, 0, lean.gather(view))])
        lean._mav.seq = 0
        assert packed == bytes(buf[: lean.write_truth(view, r.time_us, buf, out, 0)])  # numpy
        lean._mav.seq = ref._mav.seq
