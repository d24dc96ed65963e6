"""Recording as a user meets it: fly the real stack, then read, convert, plot, replay the MCAP."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import threading
import time

import pytest
from pymavlink import mavutil

from logs.reader import open_recording
from tests.e2e.stack import Stack

pytestmark = pytest.mark.e2e
ACCEPTED = mavutil.mavlink.MAV_RESULT_ACCEPTED


class RawTap:
    """A TCP client that keeps every byte the fcu sends it (the 'tap' to compare with)."""

    def __init__(self, port: int) -> None:
        self.sock = socket.create_connection(("127.0.0.1", port))
        self.peer = "{}:{}".format(*self.sock.getsockname())
        self.data = bytearray()
        self._stop = False
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        self.sock.settimeout(0.2)
        while not self._stop:
            try:
                chunk = self.sock.recv(65536)
            except TimeoutError:
                continue
            except OSError:
                return
            if not chunk:
                return
            self.data += chunk

    def close(self) -> bytes:
        self._stop = True
        self._thread.join(2)
        self.sock.close()
        return bytes(self.data)


@pytest.fixture(scope="module")
def flight(tmp_path_factory):
    """One recorded flight: takeoff to 5 m, hover, land. Yields (stack, bytes seen by a tap)."""
    workdir = tmp_path_factory.mktemp("recorded")
    stack = Stack(workdir, record=True).start()
    tap = RawTap(stack.tcp_port)
    v = stack.connect()
    v.wait_armable()
    assert v.set_mode("GUIDED") == ACCEPTED
    assert v.arm() == ACCEPTED
    assert v.takeoff(5.0) == ACCEPTED
    v.wait_rel_alt_m(4.7, 5.3, timeout_sim_s=30.0)
    v.run_for(5.0)
    assert v.set_mode("LAND") == ACCEPTED
    v.wait_disarmed(timeout_sim_s=60.0)
    v.close()
    seen = tap.close()
    assert stack.stop() == 0
    yield stack, tap.peer, seen


def test_every_frame_sent_to_a_client_is_in_the_file_byte_for_byte(flight):
    stack, peer, seen = flight
    rec = open_recording(stack.record_path)
    assert rec.complete, rec.damage
    sent = [
        data
        for channel, _t, data in rec.messages(topics=["/mavlink/tcp/tx"])
        if channel.metadata.get("peer") == peer
    ]
    recorded = b"".join(sent)
    assert len(seen) > 10_000
    # What the tap received is exactly what the recording says was sent to it (the tap may have
    # stopped reading a few frames before the end).
    assert recorded.startswith(seen[: len(seen) - 2048])
    assert len(recorded) >= len(seen) - 2048


def test_recording_has_truth_decoded_messages_and_mode_events(flight):
    stack, _peer, _seen = flight
    rec = open_recording(stack.record_path)
    counts = rec.message_counts()
    assert counts.get("/sim/truth", 0) > 100 * 10  # >= 100 Hz over > 10 s of flight
    assert counts.get("/mavlink/decoded/HIL_SENSOR", 0) > 0
    assert counts.get("/mavlink/decoded/HEARTBEAT", 0) > 0
    assert any(topic.startswith("/fcu/") for topic in counts)
    for topic in ("/tf", "/sim/pose", "/sim/fix", "/log", "/events"):
        assert counts.get(topic, 0) > 0, topic


def run_gcs(*args: str, timeout: float = 120.0) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "gcs", *args], capture_output=True, text=True, timeout=timeout
    )


def test_log_info_convert_plot_on_the_recorded_flight(flight, tmp_path):
    stack, _peer, _seen = flight
    info = run_gcs("log", "info", str(stack.record_path))
    assert info.returncode == 0, info.stderr
    assert "GUIDED" in info.stdout and "LAND" in info.stdout

    tlog = tmp_path / "flight.tlog"
    conv = run_gcs("log", "convert", str(stack.record_path), str(tlog), "--link", "tcp")
    assert conv.returncode == 0, conv.stderr
    mlog = mavutil.mavlink_connection(str(tlog))
    kinds = set()
    while (m := mlog.recv_match()) is not None:
        kinds.add(m.get_type())
    assert {"HEARTBEAT", "ATTITUDE", "GLOBAL_POSITION_INT"} <= kinds

    out = tmp_path / "plots"
    plot = run_gcs("plot", str(stack.record_path), "--out", str(out))
    assert plot.returncode == 0, plot.stderr
    pngs = list(out.glob("*.png"))
    assert len(pngs) >= 6
    assert all(p.stat().st_size > 10_000 for p in pngs)


def test_fcu_killed_mid_flight_leaves_a_readable_recording(tmp_path):
    stack = Stack(tmp_path, record=True).start()
    v = stack.connect()
    v.wait_armable()
    assert v.set_mode("GUIDED") == ACCEPTED
    assert v.arm() == ACCEPTED
    assert v.takeoff(5.0) == ACCEPTED
    v.run_for(3.0)
    fcu_pid = _child_pid(stack.proc.pid, "-m fcu")
    os.kill(fcu_pid, signal.SIGKILL)
    killed_at = time.monotonic()
    v.close()
    stack.stop()
    time.sleep(max(0.0, 1.5 - (time.monotonic() - killed_at)))
    rec = open_recording(stack.record_path)
    counts = rec.message_counts()
    assert counts.get("/mavlink/decoded/HIL_SENSOR", 0) > 400  # > 1 s of sim time recorded
    assert counts.get("/mavlink/decoded/COMMAND_ACK", 0) >= 3  # the commands above are there


def _child_pid(parent: int, needle: str) -> int:
    out = subprocess.run(
        ["ps", "-o", "pid=,args=", "--ppid", str(parent)], capture_output=True, text=True
    ).stdout
    for line in out.splitlines():
        pid, _, args = line.strip().partition(" ")
        if needle in args:
            return int(pid)
    raise AssertionError(f"no child {needle!r} of {parent}: {out}")


def test_replay_of_the_recorded_flight_reproduces_the_sequence_and_timing(flight):
    """`gcs replay` re-sends the vehicle's outgoing traffic with the recorded (sim) timing."""
    stack, _peer, _seen = flight
    rec = open_recording(stack.record_path)
    start_ns = rec.start_ns  # `--end 4` counts from the start of the recording, as the CLI does
    recorded: list[tuple[float, bytes]] = []
    for _ch, t_ns, data in rec.messages(topics=["/mavlink/udp0/tx"]):
        if t_ns >= start_ns + 4_000_000_000:
            break
        recorded.append(((t_ns - start_ns) / 1e9, data))
    listener = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    listener.bind(("127.0.0.1", 0))
    listener.settimeout(5.0)
    port = listener.getsockname()[1]
    proc = subprocess.Popen(
        [sys.executable, "-m", "gcs", "replay", str(stack.record_path), "--link", "udp0",
         "--out", f"udpout:127.0.0.1:{port}", "--speed", "1", "--end", "4"],
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
    )  # fmt: skip
    got: list[tuple[float, bytes]] = []
    t0 = None
    try:
        while len(got) < len(recorded):
            data = listener.recv(65536)
            now = time.monotonic()
            t0 = now if t0 is None else t0
            got.append((now - t0, data))
    except TimeoutError:
        pass
    finally:
        proc.wait(timeout=30)
        listener.close()
    assert proc.returncode == 0, proc.stderr.read()
    assert [d for _t, d in got] == [d for _t, d in recorded][: len(got)]
    assert len(got) >= 0.95 * len(recorded)
    span_recorded = recorded[len(got) - 1][0] - recorded[0][0]
    span_replayed = got[-1][0] - got[0][0]
    assert abs(span_replayed - span_recorded) <= 0.05 * span_recorded
