"""Start the real stack (the `quadsitl` launcher: sim + fcu processes) and drive it with pymavlink.

Everything waits in *sim* time, read from the vehicle's own telemetry (`time_boot_ms`), with a
wall-clock guard only against hangs — the ArduPilot autotest way. Ports are picked free per
stack so tests can run side by side.

At `--speed max` the stack runs 20-25x real time on 2 shared cores, so this client can be
descheduled for a fraction of a wall second and find sim seconds of telemetry queued (the fcu's
TCP server never drops frames). Two rules keep the waits honest then:
- the link is read in large chunks and parsed with pymavlink's `parse_buffer` (every frame
  decoded, none dropped), not one `recv` per frame header and body as `mavutil.recv_match` does:
  catching up on a backlog costs ~20 µs per message (mavutil's reads: ~70);
- a wait starts from the newest sim time on the wire (`catch_up()`: what the socket holds now is
  parsed and queued), not from the last message the test looked at, so a reply that sits behind
  a backlog is still "within N s of sim time" of the request, and `run_for(s)` runs `s` of the
  stack's time past the moment it is called.
"""

from __future__ import annotations

import contextlib
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path

from pymavlink import mavutil

REPO = Path(__file__).resolve().parents[2]
WALL_GUARD_S = 240.0  # no e2e wait may hang longer than this, whatever the sim time
READ_BYTES = 1 << 16  # one socket read: a TCP chunk, or one UDP datagram
CATCH_UP_BYTES = 1 << 20  # at most this much is read ahead in one `catch_up()`
MODES = {"STABILIZE": 0, "ALT_HOLD": 2, "AUTO": 3, "GUIDED": 4, "LOITER": 5, "RTL": 6, "LAND": 9,
         "POSHOLD": 16, "BRAKE": 17}  # fmt: skip


def free_port(kind: int = socket.SOCK_STREAM) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class StackError(AssertionError):
    pass


@dataclass
class Stack:
    """One running quadsitl stack. `start()` returns once the launcher says it is up."""

    workdir: Path
    speed: str = "max"
    seed: int = 0
    airframe: str = "kisilowski2020"
    record: bool = False
    extra_args: list[str] = field(default_factory=list)
    tcp_port: int = 0
    gcs_udp_port: int = 0
    api_udp_port: int = 0
    proc: subprocess.Popen | None = None
    output: deque = field(default_factory=lambda: deque(maxlen=400))

    @property
    def record_path(self) -> Path:
        return self.workdir / "flight.mcap"

    def start(self, timeout_s: float = 180.0) -> Stack:
        self.tcp_port = self.tcp_port or free_port()
        self.gcs_udp_port = self.gcs_udp_port or free_port(socket.SOCK_DGRAM)
        self.api_udp_port = self.api_udp_port or free_port(socket.SOCK_DGRAM)
        # The sim gets an explicit free port too: with --sim-port 0 its ephemeral pick could land
        # on the TCP port reserved above (seen: both on 39935, "Address already in use").
        sim_port = 0 if "-n" in self.extra_args else free_port()  # a fleet picks its own
        while sim_port == self.tcp_port:
            sim_port = free_port()
        cmd = [
            sys.executable, "-m", "gcs.launcher",
            "--speed", self.speed, "--seed", str(self.seed), "--airframe", self.airframe,
            "--sim-port", str(sim_port), "--tcp", str(self.tcp_port),
            "--out", f"127.0.0.1:{self.gcs_udp_port}", "--out", f"127.0.0.1:{self.api_udp_port}",
            "--params", str(self.workdir / "params.parm"),
        ]  # fmt: skip
        cmd += ["--record", str(self.record_path)] if self.record else ["--no-record"]
        cmd += self.extra_args
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        self.proc = subprocess.Popen(
            cmd, cwd=self.workdir, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL, text=True, start_new_session=True,
        )  # fmt: skip
        up = threading.Event()

        def pump() -> None:
            assert self.proc is not None and self.proc.stdout is not None
            for line in self.proc.stdout:
                self.output.append(line.rstrip())
                if line.startswith("quadsitl: stack is up"):
                    up.set()

        threading.Thread(target=pump, daemon=True).start()
        deadline = time.monotonic() + timeout_s
        while not up.wait(0.2):
            if self.proc.poll() is not None or time.monotonic() > deadline:
                out = "\n".join(self.output)
                self.stop()
                raise StackError(f"stack did not come up:\n{out}")
        return self

    def stop(self) -> int | None:
        if self.proc is None:
            return None
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait()
        return self.proc.returncode

    def connect(self, source_system: int = 255) -> Vehicle:
        """A pymavlink client on the TCP server (Mission Planner style)."""
        conn = mavutil.mavlink_connection(
            f"tcp:127.0.0.1:{self.tcp_port}", source_system=source_system, autoreconnect=False
        )
        vehicle = Vehicle(conn)
        vehicle.wait_heartbeat()
        return vehicle


class Vehicle:
    """Thin pymavlink driver with sim-time waits (time from the telemetry's `time_boot_ms`).

    `conn` is a `mavutil` TCP or UDP connection: it sends (`conn.mav.*_send`, `conn.write`) and
    its socket is read here, in chunks, into a queue of decoded messages; `recv()` hands them out
    in order. `sim_time_s` is the newest time among the messages handed out (the test's view),
    `wire_time_s` the newest among those read off the link (>= `sim_time_s`; as fresh as the
    last read: `catch_up()` reads what the socket holds now).
    """

    def __init__(self, conn) -> None:
        self.conn = conn
        self.sim_time_s = 0.0
        self.wire_time_s = 0.0
        self.last: dict[str, object] = {}
        self.texts: list[str] = []
        self.target_system = 1
        self.target_component = 1
        self._queue: deque = deque()
        self._stream = isinstance(conn, mavutil.mavtcp)

    # -- receiving ---------------------------------------------------------------------------
    def _note(self, msg) -> None:
        kind = msg.get_type()
        self.last[kind] = msg
        t_ms = getattr(msg, "time_boot_ms", None)
        if t_ms is not None:
            self.sim_time_s = max(self.sim_time_s, t_ms / 1000.0)
        if kind == "STATUSTEXT":
            self.texts.append(msg.text)

    def _read(self, timeout_s: float) -> None:
        """Parse everything the socket holds into the queue, waiting up to `timeout_s` (wall)
        for the first bytes when it holds none."""
        conn = self.conn
        total = 0
        while total < CATCH_UP_BYTES:
            data = conn.recv(READ_BYTES)
            if not data:
                if total or timeout_s <= 0.0 or not conn.select(timeout_s):
                    return
                timeout_s = 0.0  # readable now: read it; nothing at all means the peer closed
                data = conn.recv(READ_BYTES)
                if not data:
                    if self._stream:
                        raise StackError("the vehicle closed the TCP link")
                    return  # UDP: an ICMP "port unreachable", not data
            total += len(data)
            if conn.first_byte:
                conn.auto_mavlink_version(data)  # mavutil's switch to MAVLink 2 on a 0xFD
            msgs = conn.mav.parse_buffer(data)
            if not msgs:
                continue
            wire_ms = None
            for msg in msgs:
                t_ms = getattr(msg, "time_boot_ms", None)
                if t_ms is not None and (wire_ms is None or t_ms > wire_ms):
                    wire_ms = t_ms
            if wire_ms is not None and wire_ms / 1000.0 > self.wire_time_s:
                self.wire_time_s = wire_ms / 1000.0
            self._queue.extend(msgs)

    def catch_up(self) -> float:
        """Read what the link holds now (queued for `recv`, nothing skipped) and return the
        newest sim time on the wire: the stack's time as close as this client can know it."""
        self._read(0.0)
        return max(self.wire_time_s, self.sim_time_s)

    def recv(self, timeout_s: float = 5.0):
        """The next message (in link order), waiting up to `timeout_s` of wall time; or None."""
        if not self._queue:
            self._read(timeout_s)
            if not self._queue:
                return None
        msg = self._queue.popleft()
        self._note(msg)
        return msg

    def wait_heartbeat(self, timeout_s: float = 30.0):
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            msg = self.recv(1.0)
            if msg is not None and msg.get_type() == "HEARTBEAT" and msg.get_srcComponent() == 1:
                self.target_system = msg.get_srcSystem()
                return msg
        raise StackError("no heartbeat from the vehicle")

    def wait_message(self, kind: str, timeout_sim_s: float = 10.0, condition=None):
        """The first `kind` (matching `condition`) from now on in link order, before the stream
        passes `timeout_sim_s` beyond the stack's time at the call."""
        end = self.catch_up() + timeout_sim_s
        wall_deadline = time.monotonic() + WALL_GUARD_S
        while time.monotonic() < wall_deadline:
            msg = self.recv(2.0)
            if msg is None:
                continue
            if msg.get_type() == kind and (condition is None or condition(msg)):
                return msg
            if self.sim_time_s > end:
                break
        raise StackError(f"no {kind} within {timeout_sim_s} s of sim time; texts: {self.texts}")

    def run_for(self, sim_s: float) -> None:
        """Keep reading telemetry until the stream is `sim_s` of sim time past the stack's time
        at the call (so what was sent before the call has had `sim_s` to act)."""
        end = self.catch_up() + sim_s
        wall_deadline = time.monotonic() + WALL_GUARD_S
        while self.sim_time_s < end:
            if time.monotonic() > wall_deadline:
                raise StackError("sim time stopped advancing")
            self.recv(2.0)

    # -- commands ----------------------------------------------------------------------------
    def command(self, command: int, *params: float, timeout_sim_s: float = 5.0) -> int:
        """COMMAND_LONG, then its COMMAND_ACK's result (within `timeout_sim_s` of the stack's
        sim time at the send, however much telemetry this client still had to read)."""
        p = [*params, *([0.0] * (7 - len(params)))]
        self.conn.mav.command_long_send(self.target_system, self.target_component, command, 0, *p)
        ack = self.wait_message(
            "COMMAND_ACK", timeout_sim_s, condition=lambda m: m.command == command
        )
        return int(ack.result)

    def set_mode(self, name: str) -> int:
        return self.command(
            mavutil.mavlink.MAV_CMD_DO_SET_MODE,
            mavutil.mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
            MODES[name],
        )

    def arm(self, force: bool = False) -> int:
        return self.command(mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1, 2989 if force else 0)

    def disarm(self, force: bool = False) -> int:
        return self.command(mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 21196 if force else 0)

    def takeoff(self, alt_m: float) -> int:
        return self.command(mavutil.mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, alt_m)

    def wait_armable(self, timeout_sim_s: float = 60.0) -> None:
        """Until SYS_STATUS reports the pre-arm checks healthy (EKF converged, GPS fix)."""
        bit = mavutil.mavlink.MAV_SYS_STATUS_PREARM_CHECK
        self.wait_message(
            "SYS_STATUS", timeout_sim_s, condition=lambda m: m.onboard_control_sensors_health & bit
        )

    def rel_alt_m(self) -> float:
        msg = self.last.get("GLOBAL_POSITION_INT")
        return float("nan") if msg is None else msg.relative_alt / 1000.0

    def armed(self) -> bool:
        hb = self.last.get("HEARTBEAT")
        return bool(hb and hb.base_mode & mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED)

    def wait_rel_alt_m(
        self, lo: float, hi: float, *, minimum_duration_s: float = 0.0, timeout_sim_s: float = 60.0
    ) -> None:
        """Until the relative altitude stays in [lo, hi] for `minimum_duration_s` of sim time
        (within `timeout_sim_s` of the stack's time at the call)."""
        end = self.catch_up() + timeout_sim_s
        inside_since = None
        wall_deadline = time.monotonic() + WALL_GUARD_S
        while self.sim_time_s <= end and time.monotonic() < wall_deadline:
            msg = self.recv(2.0)
            if msg is None or msg.get_type() != "GLOBAL_POSITION_INT":
                continue
            alt = msg.relative_alt / 1000.0
            if lo <= alt <= hi:
                inside_since = self.sim_time_s if inside_since is None else inside_since
                if self.sim_time_s - inside_since >= minimum_duration_s:
                    return
            else:
                if inside_since is not None and minimum_duration_s > 0:
                    raise StackError(
                        f"altitude {alt:.2f} m left [{lo}, {hi}] at t={self.sim_time_s}"
                    )
                inside_since = None
        raise StackError(f"altitude never held in [{lo}, {hi}] (last {self.rel_alt_m():.2f} m)")

    def wait_disarmed(self, timeout_sim_s: float = 120.0) -> None:
        self.wait_message(
            "HEARTBEAT",
            timeout_sim_s,
            condition=lambda m: (
                m.get_srcComponent() == 1
                and not m.base_mode & mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED
            ),
        )

    def close(self) -> None:
        self.conn.close()
