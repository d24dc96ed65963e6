"""The real `sim` process flown by a trivial pymavlink autopilot over TCP lockstep.

Every wait is in sim time (HIL_SENSOR time_usec); the sim runs at --speed max.
"""

from __future__ import annotations

import math
import os
import re
import socket

os.environ.setdefault("MAVLINK20", "1")  # before pymavlink picks its dialect

import pytest
from pymavlink import mavutil

from sim.physics import VehicleModel, load_airframe

pytestmark = pytest.mark.e2e

G = 9.80665
AIRFRAME = "kisilowski2020"
HOME_ALT_M = 584.0  # default home: ArduPilot CMAC


class TrivialAutopilot:
    """Answers every HIL_SENSOR with a fixed motor command; remembers the latest truth."""

    def __init__(self, address: str) -> None:
        self.link = mavutil.mavlink_connection(address, source_system=1, source_component=1)
        self.truth = None
        self.time_us = 0
        self.sensors = 0

    def run_until(self, sim_time_s: float, cmd, *, on_truth=None) -> None:
        """Lockstep until sim time reaches `sim_time_s`, commanding `cmd` (4 floats)."""
        while self.time_us < sim_time_s * 1e6:
            msg = self.link.recv_match(
                type=["HIL_SENSOR", "HIL_STATE_QUATERNION"], blocking=True, timeout=10.0
            )
            assert msg is not None, "sim stopped sending"
            if msg.get_type() == "HIL_STATE_QUATERNION":
                self.truth = msg
                if on_truth is not None:
                    on_truth(msg)
                continue
            self.time_us = msg.time_usec
            self.sensors += 1
            controls = list(cmd) + [0.0] * 12
            self.link.mav.hil_actuator_controls_send(self.time_us, controls, 0, 1)

    @property
    def alt_m(self) -> float:
        """Truth altitude above home, m."""
        return self.truth.alt * 1e-3 - HOME_ALT_M

    def close(self) -> None:
        self.link.close()


def hover_throttle() -> float:
    return VehicleModel(load_airframe(AIRFRAME), spawn_alt_m=10.0).hover_throttle()


def test_hover_command_holds_altitude_for_three_seconds(sim_process):
    sim = sim_process("--airframe", AIRFRAME, "--spawn-alt", "10", "--ideal-sensors")
    ap = TrivialAutopilot(sim.address)
    hover = hover_throttle()
    alts = []
    ap.run_until(3.0, [hover] * 4, on_truth=lambda m: alts.append(m.alt * 1e-3 - HOME_ALT_M))
    assert len(alts) >= 295  # 100 Hz truth
    assert min(alts) > 9.7 and max(alts) < 10.3, (min(alts), max(alts))
    assert ap.sensors == pytest.approx(1200, abs=2)  # 400 Hz lockstep steps
    ap.close()
    code, _ = sim.stop()
    assert code == 0


def test_zero_command_falls_as_free_fall_then_rests_on_the_ground(sim_process):
    sim = sim_process("--airframe", AIRFRAME, "--spawn-alt", "10", "--spawn-motors", "stopped")
    airframe = load_airframe(AIRFRAME)
    k = 0.5 * 1.225 * airframe.drag_coefficient * airframe.drag_area_m2  # body drag, N/(m/s)^2
    m = airframe.mass_kg
    ap = TrivialAutopilot(sim.address)
    samples = {}

    def record(msg):
        samples[msg.time_usec] = (msg.alt * 1e-3 - HOME_ALT_M, msg.vz * 0.01)

    ap.run_until(3.0, [0.0] * 4, on_truth=record)
    checked = 0
    for t_s in (0.3, 0.6, 0.9, 1.2):
        alt, vz = samples[round(t_s * 1e6)]
        drop_vacuum = 0.5 * G * t_s**2
        # body drag 1/2 rho C_d A v|v|: z = (m/k) ln cosh(t sqrt(g k / m)), exact for a drag-only
        # fall; it stays within 2.5 % of g t^2/2 down to 1.2 s (8.3 m fallen, 11.8 m/s)
        drop_drag = m / k * math.log(math.cosh(t_s * math.sqrt(G * k / m)))
        assert 10.0 - alt == pytest.approx(drop_drag, abs=0.01 + 0.005 * drop_drag), t_s
        assert 10.0 - alt == pytest.approx(drop_vacuum, rel=0.025), t_s
        assert vz == pytest.approx(
            math.sqrt(m * G / k) * math.tanh(t_s * math.sqrt(G * k / m)), abs=0.05
        )
        checked += 1
    assert checked == 4
    rest = [samples[t] for t in samples if t >= 2.5e6]
    assert all(abs(alt) < 0.01 and vz == 0.0 for alt, vz in rest), rest[:5]
    ap.close()
    assert sim.stop()[0] == 0


def test_garbage_bad_crc_and_nan_commands_are_survived_and_counted(sim_process):
    sim = sim_process("--airframe", AIRFRAME, "--spawn-alt", "10")
    ap = TrivialAutopilot(sim.address)
    hover = hover_throttle()
    ap.run_until(0.5, [hover] * 4)
    ap.link.write(b"\x00\x01 this is not mavlink \x55\xaa")
    frame = bytearray(
        ap.link.mav.hil_actuator_controls_encode(ap.time_us, [hover] * 16, 0, 1).pack(ap.link.mav)
    )
    frame[-2] ^= 0xFF  # bad CRC
    ap.link.write(bytes(frame))
    ap.run_until(0.6, [math.nan] * 4)  # 40 steps of NaN motors: treated as zero
    ap.run_until(1.0, [hover] * 4)
    assert ap.time_us >= 1_000_000
    ap.close()
    code, err = sim.stop()
    assert code == 0
    assert "sim: warning: garbage" in err
    assert "sim: warning: bad_crc" in err
    assert "sim: warning: nonfinite_actuator" in err
    summary = re.search(r"dropped: (.*)$", err, re.MULTILINE)
    assert summary is not None, err
    counts = dict(kv.split("=") for kv in summary.group(1).split())
    assert int(counts["bad_crc"]) == 1
    assert int(counts["garbage"]) >= 1
    assert int(counts["nonfinite_actuator"]) == 4 * 40


def test_autopilot_can_reconnect_and_the_world_keeps_its_state(sim_process):
    sim = sim_process("--airframe", AIRFRAME, "--spawn-alt", "10")
    hover = hover_throttle()
    first = TrivialAutopilot(sim.address)
    first.run_until(1.0, [hover] * 4)
    alt_before = first.alt_m
    t_before = first.time_us
    first.close()
    second = TrivialAutopilot(sim.address)
    second.run_until(t_before / 1e6 + 0.5, [hover] * 4)
    assert second.sensors >= 150  # it flew on
    assert second.time_us > t_before
    # zero command only until the new client's first answer: altitude barely moved
    assert second.alt_m == pytest.approx(alt_before, abs=0.2)
    second.close()
    assert sim.stop()[0] == 0


def test_same_seed_and_commands_give_bit_identical_sensor_streams(sim_process):
    """Lockstep from the first HIL_SENSOR (handshake) makes a run independent of wall time."""
    streams = []
    for _ in range(2):
        sim = sim_process("--airframe", AIRFRAME, "--spawn-alt", "10", "--seed", "3")
        ap = TrivialAutopilot(sim.address)
        frames = []
        hover = hover_throttle()

        def keep(msg, frames=frames):
            frames.append(msg.get_msgbuf()[10:])  # payload+CRC, without the sequence header

        ap.link.mav.set_callback(
            lambda m, frames=frames: keep(m) if m.get_type() == "HIL_SENSOR" else None
        )
        ap.run_until(1.0, [hover * 1.02, hover, hover * 0.98, hover])
        ap.close()
        assert sim.stop()[0] == 0
        streams.append(frames)
    assert len(streams[0]) >= 400
    n = min(len(streams[0]), len(streams[1]))
    assert streams[0][:n] == streams[1][:n]


def test_sim_exits_zero_on_sigint(sim_process):
    sim = sim_process()
    sock = socket.create_connection((sim.host, sim.port), timeout=5.0)
    sock.recv(100)  # it streams sensors in real time before lockstep
    sim.proc.send_signal(2)
    assert sim.proc.wait(timeout=10.0) == 0
    sock.close()


def test_sim_exits_zero_without_a_traceback_on_sigint_then_sigterm(sim_process):
    """Ctrl-C reaches the whole process group and the launcher then sends SIGTERM: the second
    signal must not interrupt the orderly close."""
    sim = sim_process()
    sock = socket.create_connection((sim.host, sim.port), timeout=5.0)
    sock.recv(100)
    sim.proc.send_signal(2)
    sim.proc.send_signal(15)
    rc, stderr = sim.stop()
    sock.close()
    assert rc == 0
    assert "Traceback" not in stderr
