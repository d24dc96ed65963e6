"""The fcu loop's lockstep path over real sockets: the test plays the sim (TCP or Unix) and a GCS.

While sensor frames keep coming the loop blocks on the sim socket alone and looks at the GCS
sockets on a 10 ms grid of *sim* time; when no frame comes (the sim is held at SIM_STOP_AT)
it serves the GCS at once. Every sensor frame is answered with HIL_ACTUATOR_CONTROLS stamped
with its time. Assertions are on sim times and message contents, never on wall time.
"""

from __future__ import annotations

import socket

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from fcu.app import FcuConfig, build_fcu
from fcu.cli import _sim_address, build_parser
from fcu.link.hil_transport import HilClientLink
from fcu.runtime import GCS_POLL_PERIOD_US

_M = mavlink2
G = 9.80665
FRAME_US = 2_500


class FakeSim:
    """A listener the fcu connects to (TCP, or a Unix socket at `unix_path`); sends HIL_SENSOR,
    reads the answers."""

    def __init__(self, unix_path: str | None = None) -> None:
        if unix_path is None:
            self.server = socket.create_server(("127.0.0.1", 0))
            self.address: tuple[str, int] | str = self.server.getsockname()[:2]
        else:
            self.server = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
            self.server.bind(unix_path)
            self.server.listen(1)
            self.address = unix_path
        self.conn: socket.socket | None = None
        self.mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=51)
        self.rx = mavlink2.MAVLink(None)

    def accept(self) -> None:
        self.conn, _ = self.server.accept()
        self.conn.settimeout(5.0)

    def sensor(self, t_us: int) -> None:
        msg = mavlink2.MAVLink_hil_sensor_message(
            t_us, 0.0, 0.0, -G, 0.0, 0.0, 0.0, 0.25, 0.0, 0.4, 955.0, 0.0, 584.0, 15.0,
            0b1_1011_1111_1111, 0,
        )  # fmt: skip
        self.conn.sendall(msg.pack(self.mav))
        self.mav.seq = (self.mav.seq + 1) % 256

    def answer(self) -> mavlink2.MAVLink_hil_actuator_controls_message:
        while True:
            for msg in self.rx.parse_buffer(self.conn.recv(4096)) or []:
                if msg.get_type() == "HIL_ACTUATOR_CONTROLS":
                    return msg

    def close(self) -> None:
        if self.conn is not None:
            self.conn.close()
        self.server.close()


@pytest.fixture(params=["tcp", "unix"])
def stack(request, tmp_path):
    sim = FakeSim(str(tmp_path / "sim.sock") if request.param == "unix" else None)
    gcs = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    gcs.bind(("127.0.0.1", 0))
    gcs.setblocking(False)
    cfg = FcuConfig(
        sim=sim.address, outs=[gcs.getsockname()[:2]], tcp_port=None,
        params_path=tmp_path / "fcu.parm",
    )  # fmt: skip
    runtime, _recorder = build_fcu(cfg)
    assert isinstance(runtime.hil, HilClientLink)
    runtime.run_once(timeout_s=0.0)  # connects to the sim
    sim.accept()
    yield runtime, sim, gcs
    runtime.hil.close()
    for link in runtime.gcs.links:
        link.close()
    gcs.close()
    sim.close()


def _step(runtime, sim: FakeSim, t_us: int) -> None:
    sim.sensor(t_us)
    while runtime.sim_time_us < t_us:
        runtime.run_once(timeout_s=1.0)
    assert sim.answer().time_usec == t_us  # every frame answered, stamped with its time


def _param_values(gcs: socket.socket, name: str) -> int:
    rx = mavlink2.MAVLink(None)
    n = 0
    while True:
        try:
            data = gcs.recv(65536)
        except BlockingIOError:
            return n
        for msg in rx.parse_buffer(data) or []:
            if msg.get_type() == "PARAM_VALUE" and msg.param_id == name:
                n += 1


def test_gcs_is_served_on_a_sim_time_grid_while_frames_come_and_at_once_when_held(stack):
    runtime, sim, gcs = stack
    fcu_port = runtime.gcs.links[0].local_address
    ask = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)
    t = 0
    for _ in range(8):  # lockstep running: 20 ms of sim time
        t += FRAME_US
        _step(runtime, sim, t)
    assert runtime.sim_time_us == 20_000 and runtime._sim_streaming
    _param_values(gcs, "ATC_RAT_RLL_P")  # drain the telemetry so far
    gcs.sendto(
        _M.MAVLink_param_request_read_message(1, 1, b"ATC_RAT_RLL_P", -1).pack(ask), fcu_port
    )
    # not looked at before the next grid point (20 ms -> 30 ms of sim time) ...
    while t + FRAME_US < 20_000 + GCS_POLL_PERIOD_US:
        t += FRAME_US
        _step(runtime, sim, t)
        assert _param_values(gcs, "ATC_RAT_RLL_P") == 0, t
    # ... and answered on the cycle that reaches it
    t += FRAME_US
    _step(runtime, sim, t)
    assert t == 30_000 and _param_values(gcs, "ATC_RAT_RLL_P") == 1
    # the sim holds (no frame): the loop gives up waiting on it and serves the GCS at once
    runtime.run_once(timeout_s=0.0)
    assert not runtime._sim_streaming
    gcs.sendto(
        _M.MAVLink_param_request_read_message(1, 1, b"ATC_RAT_RLL_P", -1).pack(ask), fcu_port
    )
    for _ in range(50):
        runtime.run_once(timeout_s=0.05)
        if _param_values(gcs, "ATC_RAT_RLL_P"):
            break
    else:
        pytest.fail("no PARAM_VALUE while the sim was held")
    assert runtime.sim_time_us == 30_000  # sim time did not move meanwhile
    t += FRAME_US
    _step(runtime, sim, t)  # resumes; back on the fast path
    assert runtime._sim_streaming and runtime.cycles == 13


def test_gcs_is_served_at_once_when_sim_time_goes_back_on_the_same_link(stack):
    """A sim that starts its clock again without reconnecting: the poll grid belongs to the old
    clock, so the GCS is looked at on the first frame of the new one, not 60 ms later."""
    runtime, sim, gcs = stack
    fcu_port = runtime.gcs.links[0].local_address
    ask = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)
    t = 0
    for _ in range(24):  # 60 ms of sim time: the next grid point is 70 ms
        t += FRAME_US
        _step(runtime, sim, t)
    _param_values(gcs, "ATC_RAT_RLL_P")  # drain the telemetry so far
    gcs.sendto(
        _M.MAVLink_param_request_read_message(1, 1, b"ATC_RAT_RLL_P", -1).pack(ask), fcu_port
    )
    sim.sensor(FRAME_US)  # the sim's clock starts again at 2.5 ms
    cycles = runtime.cycles
    while runtime.cycles == cycles:
        runtime.run_once(timeout_s=1.0)
    assert sim.answer().time_usec == FRAME_US and runtime.sim_time_us == FRAME_US
    assert _param_values(gcs, "ATC_RAT_RLL_P") == 1


def test_sim_closing_the_link_drops_to_the_reconnect_path(stack):
    runtime, sim, _gcs = stack
    _step(runtime, sim, FRAME_US)
    _step(runtime, sim, 2 * FRAME_US)
    sim.conn.close()
    sim.conn = None
    for _ in range(5):
        runtime.run_once(timeout_s=0.01)
        if not runtime.hil.connected:
            break
    assert not runtime.hil.connected and not runtime._sim_streaming


def test_sim_parameter_values_reach_the_gcs_side_between_sensor_frames(stack):
    runtime, sim, _gcs = stack
    seen = []
    runtime.gcs.on_sim_param_value(seen.append)
    param = _M.MAVLink_param_value_message(b"SIM_STOP_AT", 0.0, 9, 40, 3).pack(sim.mav)
    sim.mav.seq = (sim.mav.seq + 1) % 256
    sim.conn.sendall(param)
    _step(runtime, sim, FRAME_US)  # the sensor frame after it runs its cycle as usual
    assert [m.param_id for m in seen] == ["SIM_STOP_AT"]
    assert runtime.decoder.counters.other == 1 and runtime.cycles == 1


def test_sim_address_option_takes_tcp_and_unix_forms():
    parser = build_parser()
    assert _sim_address("tcp:127.0.0.1:4561", parser) == ("127.0.0.1", 4561)
    assert _sim_address("10.0.0.2:4560", parser) == ("10.0.0.2", 4560)
    assert _sim_address("unix:/tmp/q/sim.sock", parser) == "/tmp/q/sim.sock"
    for bad in ("unix:", "tcp:nohost", "tcp:127.0.0.1:99999"):
        with pytest.raises(SystemExit):
            _sim_address(bad, parser)
