"""The real fcu (`fcu.app.build_fcu`) flying the real physics in one process, for fuzz tests.

Sensor frames come from `sim.physics` + `sim.sensors` (the integration `Loop`) and go straight to
`FcuRuntime.run_cycle`; the motor answer goes back to the physics. The GCS side is a real
loopback UDP link driven by a pymavlink socket, so fuzz input goes through the fcu's own parser.
"""

from __future__ import annotations

import socket
import time

from pymavlink.dialects.v20 import all as mavlink_all
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from fcu.app import FcuConfig, build_fcu
from tests.integration.harness import Loop


def _free_tcp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class _RuntimeCore:
    """Stands where `Loop` expects an Autopilot: a control cycle is the whole runtime's cycle."""

    def __init__(self, runtime) -> None:
        self.runtime = runtime

    def step(self, frame):
        self.runtime.run_cycle(frame)
        return self.runtime.last_outputs

    statustext_pending = 0  # the GCS link carries them: the Loop never drains any

    def drain_statustext(self) -> list:
        return []


class FlyingFcu:
    """build_fcu's runtime on physics, plus a UDP ground station (sysid 255)."""

    def __init__(self, tmp_path, *, seed: int = 1) -> None:
        self.gcs_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.gcs_sock.bind(("127.0.0.1", 0))
        self.gcs_sock.setblocking(False)
        cfg = FcuConfig(
            sim=("127.0.0.1", _free_tcp_port()),
            outs=[self.gcs_sock.getsockname()],
            tcp_port=None,
            params_path=tmp_path / "params.parm",
        )
        self.runtime, _ = build_fcu(cfg)
        self.loop = Loop(seed=seed, noiseless=True, params=self.runtime.autopilot.params)
        self.loop.ap = _RuntimeCore(self.runtime)
        self.tx = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)
        self.rx = mavlink_all.MAVLink(None)
        self.rx.robust_parsing = True
        self.received: list = []
        self.rx_datagrams = 0

    @property
    def link(self):
        return self.runtime.gcs.links[0]

    @property
    def ap(self):
        return self.runtime.autopilot

    # -- time ----------------------------------------------------------------------------------
    def run_s(self, seconds: float, *, parse: bool = True) -> None:
        """Fly `seconds` of sim time at 400 Hz, serving the GCS link every cycle."""
        for _ in range(round(seconds * 400)):
            self.loop.step()
            self.runtime.service_links()
            self.drain(parse=parse)

    @property
    def alt_m(self) -> float:
        return self.loop.alt_m

    # -- GCS -----------------------------------------------------------------------------------
    def send_raw(self, raw: bytes) -> None:
        """One datagram to the fcu, then serve the link until it has read it (hang-guarded)."""
        before = self.link.counters.rx_bytes
        self.gcs_sock.sendto(raw, self.link.local_address)
        deadline = time.monotonic() + 2.0  # a hang guard, not a timing assertion
        while self.link.counters.rx_bytes == before and time.monotonic() < deadline:
            self.runtime.service_links()

    def drain(self, *, parse: bool = True) -> None:
        while True:
            try:
                data = self.gcs_sock.recv(65536)
            except BlockingIOError:
                return
            self.rx_datagrams += 1
            if parse:
                self.received.extend(self.rx.parse_buffer(data) or [])

    def command(self, command: int, *params: float) -> int:
        """COMMAND_LONG to the vehicle; the result of its COMMAND_ACK."""
        p = [float(v) for v in params] + [0.0] * (7 - len(params))
        self._sign_as_key_owner()
        self.received.clear()
        self.send_raw(mavlink2.MAVLink_command_long_message(1, 1, command, 0, *p).pack(self.tx))
        self.drain()
        acks = [m for m in self.received if m.get_type() == "COMMAND_ACK" and m.command == command]
        assert acks, f"no COMMAND_ACK for command {command}"
        return int(acks[-1].result)

    def _sign_as_key_owner(self) -> None:
        """Sign our commands if the vehicle signs: a fuzzed SETUP_SIGNING addressed to it is a
        valid request while signing is off (ArduPilot accepts it from any link then), so fuzzing
        may legitimately have installed a random key. We then fly as whoever owns that key would;
        the rejection of unsigned input itself is tested in tests/e2e/test_signing.py."""
        state = self.runtime.protocols["signing"].state
        s = self.tx.signing
        if state is None:
            s.sign_outgoing = False
            return
        if s.secret_key != state.secret_key:
            s.secret_key = state.secret_key
            s.link_id = 7  # a stream of our own, newer than anything the fuzz sent
            s.timestamp = state.timestamp + 1
        s.sign_outgoing = True

    def texts(self) -> list[str]:
        return [m.text for m in self.received if m.get_type() == "STATUSTEXT"]

    def close(self) -> None:
        for link in self.runtime.gcs.links:
            link.close()
        self.gcs_sock.close()


def takeoff_and_land(v: FlyingFcu, alt_m: float = 2.0) -> tuple[float, float]:
    """GUIDED, arm, take off to `alt_m`, LAND until disarmed; returns (max alt m, land time s)."""
    M = mavlink2
    assert v.command(M.MAV_CMD_DO_SET_MODE, 1, 4) == M.MAV_RESULT_ACCEPTED, v.texts()
    assert v.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED, (
        v.texts(),
        v.ap.prearm_failures(),
    )
    assert v.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, alt_m) == M.MAV_RESULT_ACCEPTED
    top = 0.0
    for _ in range(40):  # up to 10 s
        v.run_s(0.25, parse=False)
        top = max(top, v.alt_m)
        if v.alt_m >= alt_m - 0.1:
            break
    v.run_s(1.0, parse=False)
    top = max(top, v.alt_m)
    assert v.command(M.MAV_CMD_DO_SET_MODE, 1, 9) == M.MAV_RESULT_ACCEPTED  # LAND
    land_s = 0.0
    while v.ap.armed and land_s < 20.0:
        v.run_s(0.25, parse=False)
        land_s += 0.25
    return top, land_s
