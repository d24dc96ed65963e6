"""ArduPilot JSON SITL codec (servo packets, state lines) and the lockstep session rules."""

from __future__ import annotations

import json
import re
import struct
import warnings

import numpy as np
import pytest

from sim.ardupilot_json import (
    MAGIC_16,
    MAGIC_32,
    JsonSitlError,
    decode_state,
    encode_servo_packet,
    encode_state,
    motor_cmd_to_pwm,
    parse_servo_packet,
    pwm_to_motor_cmd,
)
from sim.json_server import JsonLockstep
from sim.physics import VehicleModel, load_airframe


def _model(spawn_alt_m=10.0):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return VehicleModel(load_airframe("x500"), spawn_alt_m=spawn_alt_m, seed=3)


def test_servo_packet_16_channels_decodes_the_documented_layout():
    raw = struct.pack("<HHI16H", 18458, 400, 123456, *range(1000, 1016))
    pkt = parse_servo_packet(raw)
    assert len(raw) == 40
    assert (pkt.magic, pkt.frame_rate_hz, pkt.frame_count) == (MAGIC_16, 400, 123456)
    assert pkt.pwm_us == tuple(range(1000, 1016)) and pkt.channels == 16
    assert encode_servo_packet(400, 123456, range(1000, 1016)) == raw


def test_servo_packet_32_channels_uses_magic_29569():
    raw = struct.pack("<HHI32H", 29569, 1200, 7, *([1500] * 32))
    pkt = parse_servo_packet(raw)
    assert len(raw) == 72 and pkt.magic == MAGIC_32 and pkt.channels == 32
    assert pkt.frame_rate_hz == 1200 and pkt.frame_count == 7
    assert encode_servo_packet(1200, 7, [1500] * 32, channels=32) == raw


@pytest.mark.parametrize(
    ("raw", "reason"),
    [
        (b"", "0 bytes"),
        (b"\x00" * 39, "39 bytes"),
        (struct.pack("<HHI16H", 29569, 400, 1, *([1000] * 16)), "magic 29569"),
        (struct.pack("<HHI32H", 18458, 400, 1, *([1000] * 32)), "magic 18458"),
        (struct.pack("<HHI16H", 18458, 0, 1, *([1000] * 16)), "frame_rate is 0"),
    ],
)
def test_bad_servo_packets_are_refused_with_the_reason(raw, reason):
    with pytest.raises(JsonSitlError, match=reason):
        parse_servo_packet(raw)


def test_pwm_maps_to_motor_commands_in_arducopter_order_and_clips():
    cmd = pwm_to_motor_cmd([1000, 1500, 2000, 1250, 1900])
    assert cmd.tolist() == [0.0, 0.5, 1.0, 0.25]
    assert pwm_to_motor_cmd([0, 900, 2100, 65535]).tolist() == [0.0, 0.0, 1.0, 1.0]
    out = np.zeros(4)
    assert pwm_to_motor_cmd([1100, 1200, 1300, 1400], out) is out
    assert out == pytest.approx([0.1, 0.2, 0.3, 0.4])
    assert motor_cmd_to_pwm([0.0, 0.5, 1.0, 0.6154]) == [1000, 1500, 2000, 1615]
    with pytest.raises(JsonSitlError, match="at least 4"):
        pwm_to_motor_cmd([1500, 1500])


def _ardupilot_vector(line: str, key: str) -> list[float]:
    """What ArduPilot's parser reads: first strstr match of the key, skip key + '":', sscanf."""
    text = line.strip("\n")
    at = text[1:].find(key) + 1
    assert at > 0, key
    rest = text[at + len(key) + 2 :]
    m = re.match(r"\[([^\]]*)\]", rest)
    assert m, (key, rest[:30])
    return [float(v) for v in m.group(1).split(",")]


def test_state_line_is_framed_compact_and_readable_by_ardupilots_parser():
    model = _model()
    state = model.advance([0.6] * 4, 0.0025)
    line = encode_state(state).decode("ascii")
    assert line.startswith("\n{") and line.endswith("}\n") and line.count("\n") == 2
    assert ": " not in line and ", " not in line
    doc = json.loads(line)
    assert doc["timestamp"] == state.time_s == pytest.approx(0.0025)
    assert _ardupilot_vector(line, "gyro") == state.omega_frd_rad_s.tolist()
    assert _ardupilot_vector(line, "accel_body") == state.specific_force_frd_m_s2.tolist()
    assert _ardupilot_vector(line, "position") == state.pos_ned_m.tolist()
    assert _ardupilot_vector(line, "velocity") == state.vel_ned_m_s.tolist()  # not _wind
    assert _ardupilot_vector(line, "quaternion") == state.q_wxyz.tolist()
    assert _ardupilot_vector(line, "velocity_wind") == state.wind_ned_m_s.tolist()
    assert doc["battery"]["voltage"] == state.battery_voltage_v > 10.0
    assert doc["imu"]["accel_body"][2] < -5.0  # hover-ish: specific force points up (FRD -z)
    assert "rng_1" not in doc and "airspeed" not in doc
    doc = decode_state(encode_state(state, rangefinder_m=9.8, airspeed_m_s=0.0, wind=False))
    assert doc["rng_1"] == 9.8 and doc["airspeed"] == 0.0 and "velocity_wind" not in doc


def test_state_line_refuses_non_finite_numbers_and_decode_checks_mandatory_fields():
    model = _model()
    state = model.state()
    bad = type("S", (), {f: getattr(state, f) for f in state.__dataclass_fields__})()
    bad.pos_ned_m = np.array([0.0, np.nan, 0.0])
    with pytest.raises(JsonSitlError, match="non-finite"):
        encode_state(bad)
    with pytest.raises(JsonSitlError, match="position"):
        decode_state(b'{"timestamp":1,"imu":{},"velocity":[0,0,0],"quaternion":[1,0,0,0]}')
    with pytest.raises(JsonSitlError, match="not a JSON"):
        decode_state(b"{oops")


def _pkt(count, pwm=1500, rate=400):
    return encode_servo_packet(rate, count, [pwm] * 4)


def test_lockstep_steps_once_per_new_frame_and_ignores_duplicates():
    session = JsonLockstep(_model())
    t = []
    for count in (0, 1, 1, 2, 2, 2, 3):
        reply = session.handle(_pkt(count))
        if reply is not None:
            t.append(decode_state(reply)["timestamp"])
    assert t == pytest.approx([0.0025, 0.005, 0.0075, 0.01], abs=1e-12)
    assert session.stats.frames == 4 and session.stats.duplicates == 3


def test_lockstep_counts_a_frame_gap_and_still_takes_one_step():
    session = JsonLockstep(_model())
    session.handle(_pkt(10))
    doc = decode_state(session.handle(_pkt(15)))
    assert doc["timestamp"] == pytest.approx(0.005)
    assert session.stats.missed == 4 and session.stats.frames == 2


def test_lockstep_resets_the_vehicle_when_frame_count_goes_back():
    session = JsonLockstep(_model(), spawn_alt_m=10.0)
    for count in range(400):
        session.handle(_pkt(count, pwm=1000))  # motors off: falls
    assert session.view.pos_ned_m[2] > -9.0
    doc = decode_state(session.handle(_pkt(0, pwm=1000)))
    assert session.stats.resets == 1
    assert doc["timestamp"] == pytest.approx(0.0025)
    assert doc["position"][2] == pytest.approx(-10.0, abs=0.01)


def test_lockstep_frame_rate_sets_the_step_and_bad_packets_are_counted():
    session = JsonLockstep(_model())
    assert session.handle(b"garbage") is None
    assert session.last_event == "bad" and "bytes" in session.last_error
    doc = decode_state(session.handle(_pkt(0, rate=1200)))
    assert doc["timestamp"] == pytest.approx(1 / 1200)
    doc = decode_state(session.handle(_pkt(1, rate=50)))
    assert doc["timestamp"] == pytest.approx(1 / 1200 + 0.02)
    assert session.stats.bad == 1 and session.stats.frames == 2


def test_lockstep_matches_the_physics_stepped_directly():
    model = _model()
    reference = _model()
    session = JsonLockstep(model, spawn_alt_m=10.0)
    pwm = [1000, 1600, 1550, 1700]
    for count in range(50):
        doc = decode_state(session.handle(encode_servo_packet(400, count, pwm)))
        state = reference.advance(pwm_to_motor_cmd(pwm), 0.0025)
    assert doc["position"] == state.pos_ned_m.tolist()
    assert doc["quaternion"] == state.q_wxyz.tolist()


def test_a_diverging_json_vehicle_resets_to_spawn_and_the_stream_stays_finite(capsys):
    session = JsonLockstep(_model(), spawn_alt_m=10.0)
    session.model.set_disturbance((0.0, 0.0, 0.0), (0.0, 0.0, 1.0e6))  # forced past any range
    stamps, events = [], []
    for count in range(40):
        reply = session.handle(_pkt(count))  # encode_state raises on NaN: every line is finite
        doc = decode_state(reply)
        stamps.append(doc["timestamp"])
        events.append(session.last_event)
        if session.last_event == "diverged":
            assert doc["position"][2] == pytest.approx(-10.0, abs=1e-9)  # back at spawn
            assert doc["imu"]["gyro"] == [0.0, 0.0, 0.0]
            session.model.set_disturbance((0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    assert session.stats.diverged == 1 == events.count("diverged")
    assert session.stats.frames == 40 and session.stats.resets == 0
    # time runs on through the reset: one 2.5 ms step per frame, no jump back to 0
    assert stamps == pytest.approx([0.0025 * (i + 1) for i in range(40)], abs=1e-9)
    assert "diverged 1" in session.stats.summary()
    err = capsys.readouterr().err
    assert err.count("sim: physics diverged at t=") == 1 and "vehicle reset to spawn" in err


def test_repeated_json_divergence_is_counted_every_time_but_reported_once(capsys):
    seen = []
    session = JsonLockstep(
        _model(), spawn_alt_m=10.0, on_divergence=lambda t_us, n: seen.append((t_us, n))
    )
    session.model.set_disturbance((0.0, 0.0, 0.0), (1.0e6, 0.0, 0.0))  # survives each reset
    for count in range(30):
        session.handle(_pkt(count))
    assert session.stats.diverged >= 5
    assert [n for _, n in seen] == list(range(1, session.stats.diverged + 1))
    assert all(t_us % 2500 == 0 and 0 < t_us <= 30 * 2500 for t_us, _ in seen)
    assert capsys.readouterr().err == ""  # the callback replaced the stderr line
    # an ArduPilot restart after a divergence still starts the clock from 0
    doc = decode_state(session.handle(_pkt(0)))
    assert session.stats.resets == 1 and doc["timestamp"] == pytest.approx(0.0025)
