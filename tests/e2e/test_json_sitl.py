"""`sim json` end to end: a client of our own speaking ArduPilot's documented JSON SITL format.

The client does what `arducopter --model JSON` does: binary servo packets (magic 18458 with 16
PWM channels, or 29569 with 32) to the sim's UDP port, one JSON state line back per frame.
"""

from __future__ import annotations

import itertools
import os
import re
import signal
import socket
import subprocess
import sys
import tempfile
import warnings
from pathlib import Path

import pytest

from sim.ardupilot_json import decode_state, encode_servo_packet, motor_cmd_to_pwm
from sim.physics import VehicleModel, load_airframe

pytestmark = pytest.mark.e2e

_LISTENING = re.compile(r"^sim: listening on udp:(?P<host>[0-9.]+):(?P<port>\d+)$")
RATE_HZ = 400
DT_S = 1.0 / RATE_HZ
REPLY_TIMEOUT_S = 10.0  # a failure bound only: a healthy sim answers in milliseconds


class JsonSim:
    """A running `python -m sim json --port 0 --speed max ...` and a UDP client bound to it."""

    def __init__(self, *args: str) -> None:
        self.stderr_file = tempfile.NamedTemporaryFile(  # noqa: SIM115 - lives with the process
            prefix="sim-json-", suffix=".stderr", delete=False
        )
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "sim", "json", "--port", "0", "--speed", "max", *args],
            stdout=subprocess.PIPE,
            stderr=self.stderr_file,
            stdin=subprocess.DEVNULL,
            text=True,
            env=dict(os.environ, PYTHONUNBUFFERED="1"),
            cwd=Path(__file__).resolve().parents[2],
        )
        line = self.proc.stdout.readline().strip()
        match = _LISTENING.match(line)
        if match is None:
            self.proc.kill()
            self.proc.wait()
            raise RuntimeError(f"sim json did not start: {line!r}\n{self.stderr()}")
        self.address = (match["host"], int(match["port"]))
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(REPLY_TIMEOUT_S)
        self._stopped: tuple[int, str] | None = None

    def stderr(self) -> str:
        return Path(self.stderr_file.name).read_text()

    def send(self, frame_count: int, pwm: list[int], *, channels: int = 16) -> None:
        self.sock.sendto(
            encode_servo_packet(RATE_HZ, frame_count, pwm, channels=channels), self.address
        )

    def send_raw(self, data: bytes) -> None:
        self.sock.sendto(data, self.address)

    def receive(self) -> dict:
        data, _ = self.sock.recvfrom(65535)
        return decode_state(data)

    def step(self, frame_count: int, pwm: list[int], **kw) -> dict:
        self.send(frame_count, pwm, **kw)
        return self.receive()

    def stop(self) -> tuple[int, str]:
        """SIGINT (idempotent) and return (exit status, stderr)."""
        if self._stopped is not None:
            return self._stopped
        self.sock.close()
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(timeout=10.0)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        err = self.stderr()
        Path(self.stderr_file.name).unlink(missing_ok=True)
        self._stopped = (self.proc.returncode, err)
        return self._stopped


@pytest.fixture
def json_sim():
    started: list[JsonSim] = []

    def factory(*args: str) -> JsonSim:
        sim = JsonSim(*args)
        started.append(sim)
        return sim

    yield factory
    for sim in started:
        sim.stop()


def _hover_pwm(airframe: str) -> list[int]:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        model = VehicleModel(load_airframe(airframe))
    return motor_cmd_to_pwm([model.hover_throttle()] * 4)


def test_hover_pwm_holds_altitude_one_reply_per_frame(json_sim):
    sim = json_sim("--airframe", "x500", "--spawn-alt", "10")
    pwm = _hover_pwm("x500")
    assert 1300 < pwm[0] < 1800
    timestamps = []
    for count in range(800):  # 2 s of 400 Hz lockstep
        doc = sim.step(count, pwm + [1500] * 4)
        timestamps.append(doc["timestamp"])
    # exactly one reply per frame: each reply is exactly one step later than the previous
    steps = [b - a for a, b in itertools.pairwise(timestamps)]
    assert min(steps) == pytest.approx(DT_S, abs=1e-9) and max(steps) == pytest.approx(DT_S)
    assert timestamps[-1] == pytest.approx(800 * DT_S, abs=1e-9)
    assert doc["position"][2] == pytest.approx(-10.0, abs=0.3)  # open-loop hover: held
    assert abs(doc["velocity"][2]) < 0.3
    assert doc["imu"]["accel_body"][2] == pytest.approx(-9.8, abs=0.3)  # FRD: 1 g up
    assert sum(q * q for q in doc["quaternion"]) == pytest.approx(1.0, abs=1e-9)
    assert doc["battery"]["voltage"] > 14.0 and doc["battery"]["current"] > 5.0
    status, err = sim.stop()
    assert status == 0
    assert "frames 800, duplicates 0, missed 0, resets 0, bad 0" in err


def test_zero_pwm_falls_and_32_channel_packets_work(json_sim):
    sim = json_sim("--airframe", "x500", "--spawn-alt", "20", "--spawn-motors", "stopped")
    for count in range(400):  # 1 s, motors at 1000 us (off)
        doc = sim.step(count, [1000] * 32, channels=32)
    assert doc["position"][2] > -20.0 + 4.0  # free fall ~4.9 m in 1 s (less body drag)
    assert doc["velocity"][2] > 8.0
    assert doc["imu"]["accel_body"][2] > -3.0  # falling: only drag, far from 1 g


def test_duplicates_and_bad_packets_are_ignored_gaps_and_restarts_handled(json_sim):
    sim = json_sim("--airframe", "x500", "--spawn-alt", "5")
    pwm = _hover_pwm("x500")
    t1 = sim.step(0, pwm)["timestamp"]
    sim.send(0, pwm)  # duplicate: no step, no reply
    sim.send_raw(b"\x1aH" + b"\x00" * 10)  # wrong size
    sim.send_raw(encode_servo_packet(RATE_HZ, 1, pwm)[:2] + b"\x00" * 70)  # 72 B, magic 18458
    t2 = sim.step(1, pwm)["timestamp"]  # the next reply is frame 1's: one step after frame 0
    assert t2 - t1 == pytest.approx(DT_S, abs=1e-9)
    t3 = sim.step(5, pwm)["timestamp"]  # frames 2..4 lost: counted, one step taken
    assert t3 - t2 == pytest.approx(DT_S, abs=1e-9)
    doc = sim.step(0, [1000] * 4)  # frame_count back to 0: ArduPilot restarted
    assert doc["timestamp"] == pytest.approx(DT_S, abs=1e-9)
    assert doc["position"][2] == pytest.approx(-5.0, abs=0.01)
    status, err = sim.stop()
    assert status == 0
    assert "frames 4, duplicates 1, missed 3, resets 1, bad 2" in err


def test_bad_arguments_exit_2_with_a_reason():
    proc = subprocess.run(
        [sys.executable, "-m", "sim", "json", "--airframe", "no-such-frame", "--port", "0"],
        capture_output=True,
        text=True,
        timeout=60,
        cwd=Path(__file__).resolve().parents[2],
    )
    assert proc.returncode == 2
    assert "airframe" in proc.stderr
