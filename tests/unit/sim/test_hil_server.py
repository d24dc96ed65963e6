"""The socket edge of the HIL server: loopback TCP (port 0) and a Unix socket, stand-in model."""

from __future__ import annotations

import errno
import io
import os
import socket
import threading
import time

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from sim.geo import DEFAULT_HOME
from sim.hil_server import HilServer, HilSession
from sim.sensors import SensorConfig, SensorSuite
from sim.world import SimWorld
from tests.unit.sim.standin_model import StandInModel
from tests.unit.sim.test_hil_messages import AUTOPILOT, actuator


class Client:
    """A minimal autopilot: a socket and a pymavlink parser."""

    def __init__(self, where: int | str) -> None:
        """`where`: a TCP port on loopback, or the path of the server's Unix socket."""
        if isinstance(where, int):
            self.sock = socket.create_connection(("127.0.0.1", where), timeout=10.0)
        else:
            self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
            self.sock.settimeout(10.0)
            self.sock.connect(where)
        self.mav = mavlink2.MAVLink(None)
        self.pending: list = []

    def next(self, kind: str):
        while True:
            while self.pending:
                msg = self.pending.pop(0)
                if msg.get_type() == kind:
                    return msg
            data = self.sock.recv(65536)
            if not data:
                raise ConnectionError("server closed the connection")
            self.pending.extend(self.mav.parse_buffer(data) or [])

    def send(self, data: bytes) -> None:
        self.sock.sendall(data)

    def close(self) -> None:
        self.sock.close()


@pytest.fixture
def served():
    model = StandInModel(spawn_alt_m=10.0)
    sensors = SensorSuite(SensorConfig.noiseless(), np.random.default_rng(0), DEFAULT_HOME)
    world = SimWorld(model, sensors, step_us=2500, spawn_alt_m=10.0)
    session = HilSession(world, warn=None)
    out = io.StringIO()
    servers = []

    def start(**kwargs) -> HilServer:
        server = HilServer(session, port=0, speed=None, out=out, log=io.StringIO(), **kwargs)
        server.announce()
        thread = threading.Thread(target=server.serve_forever, daemon=True)
        thread.start()
        servers.append((server, thread))
        return server

    yield start, world, model, out
    for server, thread in servers:
        server.stop()
        thread.join(timeout=5.0)
        assert not thread.is_alive()


def test_announces_the_picked_port(served):
    start, _, _, out = served
    server = start()
    _host, port = server.address
    assert port != 0
    assert out.getvalue() == f"sim: listening on tcp:127.0.0.1:{port}\n"


def test_sim_does_not_step_without_the_answer(served):
    start, world, _, _ = served
    client = Client(start().address[1])
    first = client.next("HIL_SENSOR")
    client.send(actuator(first.time_usec, [0.0] * 4, flags=1))
    second = client.next("HIL_SENSOR")
    assert second.time_usec == first.time_usec + 2500
    # no answer: a parameter round trip proves the server is alive and has not stepped
    client.send(
        mavlink2.MAVLink_param_request_read_message(1, 51, b"SIM_SPEEDUP", -1).pack(AUTOPILOT)
    )
    assert client.next("PARAM_VALUE").param_id == "SIM_SPEEDUP"
    assert world.steps == 2
    assert not [m for m in client.pending if m.get_type() == "HIL_SENSOR"]
    client.send(actuator(second.time_usec, [0.0] * 4, flags=1))
    assert client.next("HIL_SENSOR").time_usec == second.time_usec + 2500
    client.close()


def test_client_that_answers_after_the_handshake_expired_gets_full_speed_lockstep(served):
    """A client that connects, then boots for longer than the handshake (the fcu loading its
    kernels), gets sensors streamed in real time meanwhile; once it answers in lockstep the
    sim waits for every answer and steps unpaced (`--speed max`), not at the stream's 1x."""
    start, world, _, _ = served
    server = start(handshake_s=0.05)
    client = Client(server.address[1])
    deadline = time.monotonic() + 10.0  # the handshake runs out; sensors stream in real time
    while (server.session.handshake or world.steps < 40) and time.monotonic() < deadline:
        time.sleep(0.01)
    assert world.steps >= 40 and not server.session.handshake
    received = 0
    for _ in range(600):  # answer each sensor as it comes, backlog first, like the fcu
        msg = client.next("HIL_SENSOR")
        received += 1
        client.send(actuator(msg.time_usec, [0.0] * 4, flags=1))
    last = client.next("HIL_SENSOR")  # not answered: the sim must stop here
    received += 1
    client.send(
        mavlink2.MAVLink_param_request_read_message(1, 51, b"SIM_SPEEDUP", -1).pack(AUTOPILOT)
    )
    assert client.next("PARAM_VALUE").param_id == "SIM_SPEEDUP"
    assert not [m for m in client.pending if m.get_type() == "HIL_SENSOR"]
    assert world.steps == received  # every sensor sent was seen, none after the unanswered one
    assert server.session.lockstep and server.clock.speed is None  # unpaced
    client.send(actuator(last.time_usec, [0.0] * 4, flags=1))
    assert client.next("HIL_SENSOR").time_usec == last.time_usec + 2500
    client.close()


def test_lockstep_runs_many_steps_and_survives_garbage(served):
    """A bogus frame start swallows the next answer; the server re-asks after the timeout."""
    start, _world, _, _ = served
    server = start(lockstep_resend_s=0.05)
    client = Client(server.address[1])
    t = client.next("HIL_SENSOR").time_usec
    for k in range(200):
        if k == 50:
            client.send(b"\xfe\x00garbage\xfd\x01\x02")
        client.send(actuator(t, [0.1] * 4, flags=1))
        t_next = client.next("HIL_SENSOR").time_usec
        if t_next == t:  # the re-ask after the swallowed answer: answer it again
            client.send(actuator(t, [0.1] * 4, flags=1))
            t_next = client.next("HIL_SENSOR").time_usec
        assert t_next == t + 2500
        t = t_next
    assert t == 2500 * 201
    assert server.session.counters.total_dropped() >= 1
    assert server.session.resends == 1
    client.close()


def test_server_re_asks_when_a_long_bogus_frame_start_swallows_the_answer(served):
    """No drop is counted while the bogus frame is incomplete; the pending bytes still make the
    server re-send the sensor after `lockstep_resend_s`, and each re-answer is taken."""
    start, _world, _, _ = served
    server = start(lockstep_resend_s=0.05)
    client = Client(server.address[1])
    t = client.next("HIL_SENSOR").time_usec
    client.send(actuator(t, [0.1] * 4, flags=1))
    t = client.next("HIL_SENSOR").time_usec
    client.send(bytes([0xFD, 250, 0, 0, 0, 1, 1, 93, 0, 0]) + actuator(t, [0.1] * 4, flags=1))
    while True:
        got = client.next("HIL_SENSOR").time_usec
        if got != t:
            break
        client.send(actuator(t, [0.1] * 4, flags=1))  # the re-ask: answer it again
    assert got == t + 2500
    assert 5 <= server.session.resends <= 8
    client.close()


def test_reconnect_keeps_world_state_and_time_runs_forward(served):
    start, _world, model, _ = served
    server = start()
    client = Client(server.address[1])
    t = client.next("HIL_SENSOR").time_usec
    for _ in range(100):  # 0.25 s of free fall
        client.send(actuator(t, [0.0] * 4, flags=1))
        t = client.next("HIL_SENSOR").time_usec
    z_at_disconnect = model.z_m
    client.close()
    again = Client(server.address[1])
    t2 = again.next("HIL_SENSOR").time_usec
    assert t2 > t
    assert model.z_m == pytest.approx(z_at_disconnect, abs=0.02)  # one more step at most
    assert server.connections == 2
    again.close()


def test_reset_on_connect_puts_the_vehicle_back_at_spawn(served):
    start, _world, model, _ = served
    server = start(reset_on_connect=True)
    client = Client(server.address[1])
    t = client.next("HIL_SENSOR").time_usec
    for _ in range(200):
        client.send(actuator(t, [0.0] * 4, flags=1))
        t = client.next("HIL_SENSOR").time_usec
    assert model.z_m > -9.0
    client.close()
    again = Client(server.address[1])
    again.next("HIL_SENSOR")
    assert model.z_m == pytest.approx(-10.0, abs=0.01)
    again.close()


def test_second_client_is_refused_while_one_is_connected(served):
    start, _, _, _ = served
    server = start()
    first = Client(server.address[1])
    t = first.next("HIL_SENSOR").time_usec
    second = socket.create_connection(("127.0.0.1", server.address[1]), timeout=10.0)
    first.send(actuator(t, [0.0] * 4, flags=1))
    first.next("HIL_SENSOR")
    assert second.recv(100) == b""  # closed by the server
    assert server.refused == 1
    second.close()
    first.close()


def _lockstep(client: Client, steps: int) -> int:
    """Answer `steps` sensors in lockstep; returns the last sensor time (µs)."""
    t = client.next("HIL_SENSOR").time_usec
    for _ in range(steps):
        client.send(actuator(t, [0.2] * 4, flags=1))
        t_next = client.next("HIL_SENSOR").time_usec
        assert t_next == t + 2500
        t = t_next
    return t


def test_unix_socket_serves_the_same_lockstep_stream_and_is_removed_at_exit(served, tmp_path):
    start, world, _, out = served
    path = str(tmp_path / "hil.sock")
    server = start(unix_path=path)
    assert out.getvalue().splitlines()[-1] == f"sim: listening on unix:{path}"
    client = Client(path)
    assert _lockstep(client, 300) == 2500 * 301
    assert world.steps == 301  # one step per answer, none ahead
    client.send(
        mavlink2.MAVLink_param_request_read_message(1, 51, b"SIM_SPEEDUP", -1).pack(AUTOPILOT)
    )
    assert client.next("PARAM_VALUE").param_id == "SIM_SPEEDUP"
    client.close()
    server.stop()
    for _ in range(50):  # the serve loop notices the stop within 0.2 s, then closes
        if not os.path.exists(path):
            break
        threading.Event().wait(0.1)
    assert not os.path.exists(path)


def test_first_client_on_either_socket_is_served_and_the_other_refused(served, tmp_path):
    start, _, _, _ = served
    path = str(tmp_path / "hil.sock")
    server = start(unix_path=path)
    first = Client(path)
    t = first.next("HIL_SENSOR").time_usec
    second = socket.create_connection(("127.0.0.1", server.address[1]), timeout=10.0)
    first.send(actuator(t, [0.0] * 4, flags=1))
    t = first.next("HIL_SENSOR").time_usec
    assert second.recv(100) == b""  # TCP refused while the Unix client is served
    third = Client(path)
    first.send(actuator(t, [0.0] * 4, flags=1))
    first.next("HIL_SENSOR")
    assert third.sock.recv(100) == b""  # and a second Unix client too
    assert server.refused == 2
    for sock in (second, third.sock, first.sock):
        sock.close()


def test_reconnect_over_the_other_socket_keeps_the_world(served, tmp_path):
    start, _world, model, _ = served
    path = str(tmp_path / "hil.sock")
    server = start(unix_path=path)
    tcp = Client(server.address[1])
    t = _lockstep(tcp, 100)
    z_at_disconnect = model.z_m
    tcp.close()
    unix = Client(path)
    assert unix.next("HIL_SENSOR").time_usec > t
    assert model.z_m == pytest.approx(z_at_disconnect, abs=0.02)
    assert server.connections == 2
    unix.close()


def _session() -> HilSession:
    model = StandInModel(spawn_alt_m=10.0)
    sensors = SensorSuite(SensorConfig.noiseless(), np.random.default_rng(0), DEFAULT_HOME)
    return HilSession(SimWorld(model, sensors, step_us=2500), warn=None)


def test_unix_path_that_is_not_a_socket_is_refused_and_left_alone(tmp_path):
    path = tmp_path / "notes.txt"
    path.write_text("keep me")
    with pytest.raises(ValueError, match="exists and is not a socket"):
        HilServer(_session(), port=0, unix_path=str(path), log=io.StringIO())
    assert path.read_text() == "keep me"


def test_unix_path_of_a_live_server_is_refused_and_a_stale_one_replaced(tmp_path):
    path = str(tmp_path / "hil.sock")
    live = HilServer(_session(), port=0, unix_path=path, log=io.StringIO())
    with pytest.raises(OSError) as exc:
        HilServer(_session(), port=0, unix_path=path, log=io.StringIO())
    assert exc.value.errno == errno.EADDRINUSE
    live._unix_listener.close()  # the process died without cleaning up: a stale socket file
    assert os.path.exists(path)
    again = HilServer(_session(), port=0, unix_path=path, log=io.StringIO())
    client = Client(path)  # the new server listens there
    live.close()  # the old server's close leaves the new server's socket alone
    assert os.path.exists(path)
    again.close()
    client.close()
    assert not os.path.exists(path)
