"""GCS link latency and throughput on the real stack in real time (--speed 1).

Prints command -> COMMAND_ACK round-trip latency (p50/p99/max over 300 commands, wall clock,
one UDP GCS on loopback) and the time a full PARAM_REQUEST_LIST download takes (first request
to last PARAM_VALUE). Targets from the issue: p99 <= 5 ms, the full set in <= 1 s.
"""

from __future__ import annotations

import socket
import time

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from tests.e2e.stack import Stack

pytestmark = pytest.mark.bench
_M = mavlink2
N_COMMANDS = 300


class UdpGcs:
    """A bare pymavlink GCS on the stack's GCS UDP port (no mavutil overhead)."""

    def __init__(self, port: int) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", port))
        self.sock.settimeout(0.5)
        self.tx = _M.MAVLink(None, srcSystem=255, srcComponent=190)
        self.rx = _M.MAVLink(None)
        self.rx.robust_parsing = True
        self.fcu: tuple[str, int] | None = None

    def recv(self) -> list:
        try:
            data, peer = self.sock.recvfrom(65536)
        except TimeoutError:
            return []
        self.fcu = peer
        return self.rx.parse_buffer(data) or []

    def wait(self, predicate, guard_s: float = 10.0):
        deadline = time.monotonic() + guard_s
        while time.monotonic() < deadline:
            for m in self.recv():
                if predicate(m):
                    return m
        raise AssertionError("no answer")

    def send(self, msg) -> None:
        assert self.fcu is not None
        self.sock.sendto(msg.pack(self.tx), self.fcu)


def test_command_ack_latency_and_full_parameter_download_at_speed_1(tmp_path):
    stack = Stack(tmp_path, speed="1").start()
    gcs = UdpGcs(stack.gcs_udp_port)
    try:
        gcs.wait(lambda m: m.get_type() == "HEARTBEAT")
        lat_ms = []
        for i in range(N_COMMANDS):
            # DO_SET_MODE to the current mode; p7 varies so no two frames are duplicates
            cmd = _M.MAVLink_command_long_message(1, 1, 176, 0, 1, 0, 0, 0, 0, 0, float(i))
            t0 = time.perf_counter()
            gcs.send(cmd)
            gcs.wait(lambda m: m.get_type() == "COMMAND_ACK" and m.command == 176)
            lat_ms.append((time.perf_counter() - t0) * 1e3)
        lat = np.array(lat_ms)
        downloads = []
        for _ in range(3):
            t0 = time.perf_counter()
            gcs.send(_M.MAVLink_param_request_list_message(1, 1))
            seen: set[int] = set()
            count = None
            while count is None or len(seen) < count:
                m = gcs.wait(lambda m: m.get_type() == "PARAM_VALUE")
                count = m.param_count
                seen.add(m.param_index)
            downloads.append(time.perf_counter() - t0)
        print(
            f"\ncommand->ACK latency over {N_COMMANDS} (speed 1, UDP loopback): "
            f"p50 {np.percentile(lat, 50):.2f} ms, p99 {np.percentile(lat, 99):.2f} ms, "
            f"max {lat.max():.2f} ms (target p99 <= 5 ms)"
        )
        print(
            f"full parameter download ({count} values): "
            + ", ".join(f"{d * 1e3:.0f} ms" for d in downloads)
            + " (target <= 1 s)"
        )
    finally:
        gcs.sock.close()
        stack.stop()
