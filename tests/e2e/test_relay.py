"""The real stack behind `gcs relay` (30 % loss, 50 ± 30 ms, duplicates, reorder): a parameter
download and commands complete the way MAVProxy/QGC do it, and duplicated commands never act twice.

The GCS here is a bare pymavlink codec on a UDP socket talking to the relay's IN side; the
relay's OUT side is the port the fcu streams to. A lossless TCP client watches the vehicle's
STATUSTEXT so the "never twice" check does not depend on the lossy link.
"""

from __future__ import annotations

import contextlib
import signal
import socket
import subprocess
import sys
import threading
import time

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from tests.e2e.stack import MODES, REPO, Stack, free_port

pytestmark = pytest.mark.e2e
_M = mavlink2
WALL_GUARD_S = 60.0
IMPAIRED = ["--loss", "0.3", "--delay", "50ms", "--jitter", "30ms", "--duplicate", "0.05",
            "--reorder", "0.05"]  # fmt: skip


class RelayProcess:
    """`python -m gcs relay ... udpin:127.0.0.1:IN udpin:127.0.0.1:<fcu's GCS port>`."""

    def __init__(self, vehicle_port: int, impairment: list[str], seed: int) -> None:
        self.port = free_port(socket.SOCK_DGRAM)
        cmd = [sys.executable, "-m", "gcs", "relay", *impairment, "--seed", str(seed),
               f"udpin:127.0.0.1:{self.port}", f"udpin:127.0.0.1:{vehicle_port}"]  # fmt: skip
        self.proc = subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.PIPE,
                                     stderr=subprocess.STDOUT, text=True)  # fmt: skip
        assert self.proc.stdout is not None
        first = self.proc.stdout.readline()
        assert first.startswith("gcs relay: IN"), first

    def stop(self) -> str:
        """SIGTERM, then the counters table it prints on exit."""
        if self.proc.poll() is None:
            self.proc.terminate()
        try:
            out, _ = self.proc.communicate(timeout=10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            out, _ = self.proc.communicate()
        return out

    def counters(self, out: str) -> dict[str, dict[str, int]]:
        lines = out.strip().splitlines()
        header = next(i for i, line in enumerate(lines) if line.startswith("direction"))
        names = lines[header].split()[1:]
        return {
            row.split()[0]: dict(zip(names, map(int, row.split()[1:]), strict=True))
            for row in lines[header + 1 : header + 3]
        }


class LossyGcs:
    """A GCS on a raw UDP socket with ArduPilot/MAVProxy-style retries."""

    def __init__(self, relay_port: int) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.05)
        self.relay = ("127.0.0.1", relay_port)
        self.tx = _M.MAVLink(None, srcSystem=255, srcComponent=190)
        self.rx = _M.MAVLink(None)
        self.rx.robust_parsing = True
        self.sent = 0

    def send(self, msg) -> None:
        self.sock.sendto(msg.pack(self.tx), self.relay)
        self.sent += 1

    def poll(self, seconds: float) -> list:
        """Everything that arrives within `seconds` of wall time."""
        end = time.monotonic() + seconds
        got = []
        while time.monotonic() < end:
            try:
                data, _ = self.sock.recvfrom(65536)
            except TimeoutError:
                continue
            got += [m for m in self.rx.parse_buffer(data) or [] if m.get_type() != "BAD_DATA"]
        return got

    def wait_heartbeat(self) -> None:
        deadline = time.monotonic() + WALL_GUARD_S
        while time.monotonic() < deadline:
            self.send(_M.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3))  # GCS heartbeat
            if any(m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1
                   for m in self.poll(0.3)):  # fmt: skip
                return
        raise AssertionError("no heartbeat through the relay")

    def command(self, command: int, *params: float, retries: int = 30) -> tuple[int, int]:
        """COMMAND_LONG until its COMMAND_ACK arrives; `confirmation` counts up on each retry.

        Returns (result, attempts)."""
        p = [*params, *([0.0] * (7 - len(params)))]
        for attempt in range(retries):
            self.send(_M.MAVLink_command_long_message(1, 1, command, attempt, *p))
            for m in self.poll(0.4):
                if m.get_type() == "COMMAND_ACK" and m.command == command:
                    return int(m.result), attempt + 1
        raise AssertionError(f"command {command}: no COMMAND_ACK in {retries} attempts")

    def download_parameters(self) -> tuple[dict[int, str], int, int]:
        """PARAM_REQUEST_LIST, then PARAM_REQUEST_READ by index for what is missing.

        Returns ({index: name}, param_count, request rounds)."""
        got: dict[int, str] = {}
        count = None
        self.send(_M.MAVLink_param_request_list_message(1, 1))
        rounds = 1
        deadline = time.monotonic() + WALL_GUARD_S
        quiet_since = time.monotonic()
        while time.monotonic() < deadline:
            fresh = 0
            for m in self.poll(0.1):
                if m.get_type() != "PARAM_VALUE":
                    continue
                count = m.param_count
                if m.param_index not in got:
                    fresh += 1
                got[m.param_index] = m.param_id
            if count is not None and len(got) == count:
                return got, count, rounds
            if fresh:
                quiet_since = time.monotonic()
            elif time.monotonic() - quiet_since > 0.5:  # the stream is over: ask for the gaps
                if count is None:
                    self.send(_M.MAVLink_param_request_list_message(1, 1))
                else:
                    for i in sorted(set(range(count)) - set(got))[:40]:
                        self.send(_M.MAVLink_param_request_read_message(1, 1, b"", i))
                rounds += 1
                quiet_since = time.monotonic()
        raise AssertionError(f"parameter download stuck at {len(got)}/{count}")

    def close(self) -> None:
        self.sock.close()


@pytest.fixture(scope="module")
def stack(tmp_path_factory):
    workdir = tmp_path_factory.mktemp("relay")
    (workdir / "params.parm").write_text("DISARM_DELAY 0\n")  # no auto-disarm between commands
    s = Stack(workdir).start()
    yield s
    s.stop()


def tcp_parameter_names(stack: Stack) -> set[str]:
    v = stack.connect()
    try:
        v.conn.mav.param_request_list_send(1, 1)
        names: set[str] = set()
        count = None
        while count is None or len(names) < count:
            m = v.wait_message("PARAM_VALUE", 30.0)
            count = m.param_count
            names.add(m.param_id)
        return names
    finally:
        v.close()


def test_full_parameter_download_completes_through_30_percent_loss(stack):
    relay = RelayProcess(stack.gcs_udp_port, IMPAIRED, seed=11)
    gcs = LossyGcs(relay.port)
    try:
        gcs.wait_heartbeat()
        t0 = time.monotonic()
        got, count, rounds = gcs.download_parameters()
        took_s = time.monotonic() - t0
    finally:
        gcs.close()
        out = relay.stop()
    stats = relay.counters(out)
    print(f"\nparams: {count} in {took_s:.2f} s wall, {rounds} request rounds\n{out}")
    assert sorted(got) == list(range(count))
    assert set(got.values()) == tcp_parameter_names(stack)  # the same set a clean link gets
    assert rounds >= 2  # 30 % loss really cost PARAM_VALUEs that had to be re-read
    down = stats["vehicle->gcs"]
    assert 0.25 < down["dropped"] / down["received"] < 0.35
    assert down["duplicated"] > 0 and down["reordered"] > 0


def test_commands_complete_with_retries_and_duplicated_packets_never_act_twice(stack):
    watcher = stack.connect()  # lossless TCP view of the vehicle's STATUSTEXT and HEARTBEAT
    watcher.wait_armable()
    stop = threading.Event()
    reader = threading.Thread(target=lambda: [watcher.recv(0.2) for _ in iter(stop.is_set, True)])
    reader.start()
    # every datagram duplicated (on top of loss, delay, jitter, reorder)
    impairment = [*IMPAIRED[:-4], "--duplicate", "1.0", "--reorder", "0.05"]
    relay = RelayProcess(stack.gcs_udp_port, impairment, seed=12)
    gcs = LossyGcs(relay.port)
    arm, do_mode = _M.MAV_CMD_COMPONENT_ARM_DISARM, _M.MAV_CMD_DO_SET_MODE
    flag = _M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    attempts = []
    try:
        gcs.wait_heartbeat()
        script = [(do_mode, flag, MODES["GUIDED"]), (arm, 1), (do_mode, flag, MODES["LOITER"]),
                  (arm, 0), (do_mode, flag, MODES["ALT_HOLD"]), (arm, 1), (arm, 0),
                  (do_mode, flag, MODES["STABILIZE"])]  # fmt: skip
        for cmd, *params in script:
            result, n = gcs.command(cmd, *params)
            attempts.append(n)
            assert result == _M.MAV_RESULT_ACCEPTED, (cmd, params, result)
    finally:
        stop.set()
        reader.join(5.0)
        gcs.close()
        out = relay.stop()
    watcher.run_for(1.0)  # 1 s of sim past the last ACK: its STATUSTEXT/HEARTBEAT are read
    stats = relay.counters(out)
    print(f"\ncommand attempts {attempts} (mean {sum(attempts) / len(attempts):.2f})\n{out}")
    texts = watcher.texts
    with contextlib.suppress(Exception):
        watcher.close()
    assert not [t for t in texts if "Already armed" in t], texts
    assert len([t for t in texts if t == "Disarming motors (command)"]) == 2, texts
    assert watcher.last["HEARTBEAT"].custom_mode == MODES["STABILIZE"]
    assert not watcher.armed()
    up = stats["gcs->vehicle"]
    assert up["duplicated"] == up["forwarded"] > 0  # every command that got through came twice


@pytest.fixture
def realtime_stack(tmp_path):
    """A real-time stack (the relay delays and the GCS heartbeats run on the wall clock)."""
    (tmp_path / "params.parm").write_text("DISARM_DELAY 0\n")
    s = Stack(tmp_path, speed="1").start()
    yield s
    s.stop()


class Beating:
    """Heartbeats at 1 Hz of wall time from `gcs` (sysid 255 = SYSID_MYGCS), draining replies."""

    def __init__(self, gcs: LossyGcs) -> None:
        self.gcs = gcs
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self) -> None:
        while not self.stop.is_set():
            self.gcs.send(_M.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3))
            self.gcs.poll(1.0)

    def close(self) -> None:
        self.stop.set()
        self.thread.join(5.0)


def test_gcs_failsafe_holds_over_the_impaired_relay_and_triggers_when_the_relay_dies(
    realtime_stack,
):
    stack = realtime_stack
    watcher = stack.connect(source_system=254)  # lossless view; its sysid is not SYSID_MYGCS
    relay = RelayProcess(stack.gcs_udp_port, IMPAIRED, seed=13)
    gcs = LossyGcs(relay.port)
    beating = None
    try:
        gcs.wait_heartbeat()
        beating = Beating(gcs)
        watcher.conn.mav.param_set_send(1, 1, b"FS_GCS_ENABLE", 1, _M.MAV_PARAM_TYPE_INT8)
        watcher.wait_message("PARAM_VALUE", 5.0, condition=lambda m: m.param_id == "FS_GCS_ENABLE")
        watcher.conn.mav.param_request_read_send(1, 1, b"FS_GCS_TIMEOUT", -1)
        timeout_s = watcher.wait_message(
            "PARAM_VALUE", 5.0, condition=lambda m: m.param_id == "FS_GCS_TIMEOUT"
        ).param_value
        watcher.wait_armable()
        assert watcher.set_mode("GUIDED") == _M.MAV_RESULT_ACCEPTED
        assert watcher.arm() == _M.MAV_RESULT_ACCEPTED
        assert watcher.takeoff(3.0) == _M.MAV_RESULT_ACCEPTED
        watcher.wait_rel_alt_m(2.6, 3.4, timeout_sim_s=20.0)
        # alive but impaired: >= 2x FS_GCS_TIMEOUT of sim time without a failsafe
        t_alive = watcher.sim_time_s
        modes = set()
        while watcher.sim_time_s - t_alive < 2.0 * timeout_s + 1.0:
            msg = watcher.recv(2.0)
            if msg is not None and msg.get_type() == "HEARTBEAT" and msg.get_srcComponent() == 1:
                modes.add(int(msg.custom_mode))
        alive_s = watcher.sim_time_s - t_alive
        assert modes == {MODES["GUIDED"]}, modes
        assert not [t for t in watcher.texts if "GCS Failsafe" in t], watcher.texts
        # the relay process dies: the link is really gone
        relay.proc.send_signal(signal.SIGKILL)
        relay.proc.wait()
        t_kill = watcher.sim_time_s
        watcher.wait_message(
            "HEARTBEAT",
            timeout_s + 3.0,
            condition=lambda m: m.get_srcComponent() == 1 and m.custom_mode == MODES["RTL"],
        )
        after_kill_s = watcher.sim_time_s - t_kill
        print(
            f"\nFS_GCS_TIMEOUT {timeout_s:.1f} s: no failsafe over {alive_s:.1f} s sim through "
            f"the impaired relay ({gcs.sent} GCS datagrams sent); RTL {after_kill_s:.2f} s sim "
            "after the relay was killed"
        )
        assert after_kill_s <= timeout_s + 1.5
        assert "GCS Failsafe" in watcher.texts
    finally:
        if beating is not None:
            beating.close()
        gcs.close()
        relay.stop()
        watcher.conn.mav.param_set_send(1, 1, b"FS_GCS_ENABLE", 0, _M.MAV_PARAM_TYPE_INT8)
        watcher.close()
