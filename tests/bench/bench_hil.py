"""Lockstep HIL step rate: the real `sim` process at --speed max vs a minimal pymavlink client
and vs the real fcu.

Prints steps/s and the real-time factor (sim seconds per wall second) for the two-process
lockstep loop, the sim time the real fcu reaches per wall second (read from its ATTITUDE
time_boot_ms on a UDP GCS link), the in-process cost of one HilSession step, and the cost per
frame of the hot HIL frames through pymavlink vs the lean codecs (`sim.hil_codec`,
`fcu.link.hil_codec`), measured interleaved in the same run.
"""

from __future__ import annotations

import contextlib
import math
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from fcu.link.hil import HilDecoder as FcuHilDecoder
from fcu.link.hil import actuator_message
from fcu.link.hil_codec import actuator_frame
from fcu.link.hil_transport import HilClientLink, actuator_controls
from fcu.link.transports import Link
from sim.geo import DEFAULT_HOME
from sim.hil_messages import HilDecoder, HilEncoder
from sim.hil_server import HilSession
from sim.physics import VehicleModel, load_airframe
from sim.sensors import SensorConfig, SensorSuite
from sim.world import SimWorld
from tests.e2e.conftest import start_sim

pytestmark = pytest.mark.bench

STEP_S = 0.0025


def _ignore(_rx) -> None:
    """on_other for the benchmarks: messages that are not sensor data are dropped."""


def _lockstep(sock: socket.socket, steps: int, hover: float) -> float:
    rx = mavlink2.MAVLink(None)
    tx = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    controls = [hover] * 4 + [0.0] * 12
    done = 0
    t0 = time.perf_counter()
    while done < steps:
        for msg in rx.parse_buffer(sock.recv(65536)) or []:
            if msg.get_type() == "HIL_SENSOR":
                sock.sendall(
                    mavlink2.MAVLink_hil_actuator_controls_message(
                        msg.time_usec, controls, 0, 1
                    ).pack(tx)
                )
                done += 1
    return time.perf_counter() - t0


def test_two_process_lockstep_step_rate():
    sim = start_sim("--airframe", "kisilowski2020", "--spawn-alt", "10")
    try:
        hover = VehicleModel(load_airframe("kisilowski2020")).hover_throttle()
        sock = socket.create_connection((sim.host, sim.port))
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        _lockstep(sock, 400, hover)  # warm-up (numba cache load, first sends)
        steps = 8000
        wall_s = _lockstep(sock, steps, hover)
        sock.close()
    finally:
        sim.stop()
    rate = steps / wall_s
    print(
        f"\nHIL lockstep (sim process + minimal pymavlink client, TCP loopback, 400 Hz steps, "
        f"3 RK4 sub-steps): {rate:,.0f} steps/s, real-time factor {rate * STEP_S:.1f}x, "
        f"{1e6 / rate:.0f} µs per round trip"
    )
    assert rate > 0


def test_in_process_session_step_cost():
    airframe = load_airframe("kisilowski2020")
    model = VehicleModel(airframe, spawn_alt_m=10.0, physics_rate_hz=1200.0)
    sensors = SensorSuite(SensorConfig(), np.random.default_rng(0), DEFAULT_HOME)
    session = HilSession(SimWorld(model, sensors, step_us=2500, spawn_alt_m=10.0), warn=None)
    hover = model.hover_throttle()
    session.motor_cmd_norm = (hover,) * 4
    for _ in range(400):
        session.step()
    n = 8000
    t0 = time.perf_counter()
    if hasattr(model, "advance_fast"):  # the path SimWorld takes (no snapshot per step)
        cmd, view = np.full(4, hover), model.view()
        for _ in range(n):
            model.advance_fast(cmd, STEP_S, view.buf)
    else:
        for _ in range(n):
            model.advance((hover,) * 4, STEP_S)
    physics_us = (time.perf_counter() - t0) / n * 1e6
    t0 = time.perf_counter()
    for _ in range(n):
        session.step()
    step_us = (time.perf_counter() - t0) / n * 1e6
    print(
        f"\nHilSession.step in process: {step_us:.1f} µs/step "
        f"(physics advance alone {physics_us:.1f} µs; "
        f"sensors + encoding {step_us - physics_us:.1f} µs)"
        f" -> {1e6 / step_us * STEP_S:.0f}x real time without sockets or client"
    )
    assert step_us > 0


def _free_udp_port() -> socket.socket:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    return sock


def _fcu_sim_time_s(gcs: socket.socket, rx) -> float | None:
    """Latest ATTITUDE.time_boot_ms (the fcu's clock = sim time) in what has arrived, s."""
    latest = None
    gcs.setblocking(False)
    try:
        while True:
            data = gcs.recv(65536)
            for msg in rx.parse_buffer(data) or []:
                if msg.get_type() == "ATTITUDE":
                    latest = msg.time_boot_ms / 1000.0
    except BlockingIOError:
        pass
    return latest


def _wait_sim_time(gcs: socket.socket, rx, timeout_s: float = 60.0) -> tuple[float, float]:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        t = _fcu_sim_time_s(gcs, rx)
        if t is not None:
            return t, time.monotonic()
        time.sleep(0.05)
    raise RuntimeError("the fcu sent no ATTITUDE")


def _stop_pair(fcu: subprocess.Popen, sim, gcs) -> None:
    """SIGTERM the fcu (kill it after 10 s), stop the sim, close the GCS socket."""
    fcu.send_signal(signal.SIGTERM)
    try:
        fcu.wait(timeout=10.0)
    except subprocess.TimeoutExpired:
        fcu.kill()
        fcu.wait()
    sim.stop()
    gcs.close()


#: Default ATTITUDE rate of a GCS link (ArduCopter's EXTRA1 stream group), Hz of sim time.
ATTITUDE_HZ = 10.0
#: Receive buffer of the bench's GCS socket: room for seconds of the fcu's telemetry.
GCS_RCVBUF_BYTES = 4 << 20


def _attitude_times_over(gcs: socket.socket, rx, wall_s: float) -> list[tuple[float, float]]:
    """Every ATTITUDE (its sim time s, wall time it was read) the fcu sends for `wall_s` of
    wall time, read every 20 ms.

    The fcu sends one datagram per message, ~50 per sim second, so at 20x real time ~1000 a
    wall second; a default 208 KiB UDP receive buffer holds ~256 of them (each costs ~800
    bytes of kernel memory) and then drops the newest. Reading once after a long sleep found
    the ATTITUDE of the moment the buffer filled, not the latest: the stall this bench showed
    (0.46x real time in 2 of 5 runs) while the sim stepped at full speed. Reading often, into
    a large buffer, loses none (the caller checks the count against the stream rate).
    """
    gcs.setblocking(False)
    end = time.monotonic() + wall_s
    seen: list[tuple[float, float]] = []
    while True:
        now = time.monotonic()
        try:
            while True:
                for msg in rx.parse_buffer(gcs.recv(65536)) or []:
                    if msg.get_type() == "ATTITUDE":
                        seen.append((msg.time_boot_ms / 1000.0, now))
        except BlockingIOError:
            pass
        if now >= end:
            return seen
        time.sleep(0.02)


def test_real_fcu_lockstep_real_time_factor():
    sim = start_sim("--airframe", "kisilowski2020")
    gcs = _free_udp_port()
    gcs.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, GCS_RCVBUF_BYTES)
    port = gcs.getsockname()[1]
    params = Path(tempfile.mkdtemp(prefix="bench-fcu-")) / "bench.parm"
    fcu = subprocess.Popen(
        [sys.executable, "-m", "fcu", "--sim", sim.address, "--out", f"127.0.0.1:{port}",
         "--tcp", "-1", "--no-record", "--params", str(params)],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, stdin=subprocess.DEVNULL,
        env=dict(os.environ, PYTHONUNBUFFERED="1"), cwd=Path(__file__).resolve().parents[2],
    )  # fmt: skip
    rx = mavlink2.MAVLink(None)
    try:
        _wait_sim_time(gcs, rx)
        _attitude_times_over(gcs, rx, 2.0)  # warm-up
        seen = _attitude_times_over(gcs, rx, 10.0)
    finally:
        _stop_pair(fcu, sim, gcs)
    (t0_sim, t0_wall), (t1_sim, t1_wall) = seen[0], seen[-1]
    rtf = (t1_sim - t0_sim) / (t1_wall - t0_wall)
    print(
        f"\nHIL lockstep with the real fcu (disarmed, 400 Hz, sim --speed max): real-time factor "
        f"{rtf:.2f}x, {rtf / STEP_S:,.0f} steps/s, {STEP_S / rtf * 1e6:.0f} µs per step "
        f"({len(seen)} ATTITUDE over {t1_sim - t0_sim:.1f} sim s)"
    )
    # the figure is only true if no telemetry was lost on the way (see _attitude_times_over)
    assert len(seen) == pytest.approx((t1_sim - t0_sim) * ATTITUDE_HZ + 1, abs=2)
    assert rtf > 0


def _min_us(fn, n: int = 2000, reps: int = 7) -> float:
    """Best of `reps` runs of `n` calls, in µs per call (CPU time of this thread)."""
    best = math.inf
    for _ in range(reps):
        t0 = time.thread_time()
        for _ in range(n):
            fn()
        best = min(best, (time.thread_time() - t0) / n * 1e6)
    return best


def test_lean_hil_codec_vs_pymavlink_per_frame():
    """µs per frame of the hot HIL frames, pymavlink vs the lean codecs, interleaved per rep."""
    airframe = load_airframe("kisilowski2020")
    model = VehicleModel(airframe, spawn_alt_m=10.0, physics_rate_hz=1200.0)
    sensors = SensorSuite(SensorConfig(), np.random.default_rng(0), DEFAULT_HOME)
    world = SimWorld(model, sensors, step_us=2500, spawn_alt_m=10.0)
    state, readings = world.step((0.5,) * 4)
    enc = {True: HilEncoder(lean=True), False: HilEncoder(lean=False)}
    sensor_raw = enc[False].hil_sensor(readings)
    truth_raw = enc[False].truth_array(state, 2500)
    step_100hz = (
        enc[False].hil_state_quaternion(state, 2500, world.sensors.frame)
        + truth_raw
        + enc[False].esc_telemetry(state)
        + sensor_raw
    )
    ap = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    actuator_raw = actuator_message(2500, (0.5,) * 4, True).pack(ap)

    class RefLink(Link):
        def feed(self, data):
            out: list = []
            self._parse(("127.0.0.1", 4560), data, out)
            return out

    class RefDecoder(HilDecoder):
        def feed(self, data):
            events: list = []
            self._feed_pymavlink(data, events)
            return events

    lean_link, ref_link = HilClientLink("hil", ("127.0.0.1", 4560), 1, 1), RefLink("hil", 1, 1)
    lean_dec, ref_dec = HilDecoder(), RefDecoder()
    fcu_dec, fcu_ref_dec = FcuHilDecoder(), FcuHilDecoder()

    def ref_receive(data):  # pymavlink parser + HilDecoder.feed (what the fcu did before)
        return [fcu_ref_dec.feed(rx) for rx in ref_link.feed(data)]

    def lean_receive(data):  # the fcu's path now: buffer, walk, decode into the SensorFrame
        lean_link.feed_bytes(data)
        while lean_link.next_frame(fcu_dec, _ignore) is not None:
            pass

    cases = [
        ("sim: encode HIL_SENSOR", lambda: enc[False].hil_sensor(readings),
         lambda: enc[True].hil_sensor(readings)),
        ("sim: encode DEBUG_FLOAT_ARRAY TRUTH", lambda: enc[False].truth_array(state, 2500),
         lambda: enc[True].truth_array(state, 2500)),
        ("sim: decode HIL_ACTUATOR_CONTROLS", lambda: ref_dec.feed(actuator_raw),
         lambda: lean_dec.feed(actuator_raw)),
        ("fcu: encode HIL_ACTUATOR_CONTROLS",
         lambda: actuator_message(2500, (0.5,) * 4, True).pack(ap),
         lambda: actuator_frame(2500, actuator_controls((0.5,) * 4), 128, 1, 0, 1, 1)),
        ("fcu: HIL_SENSOR -> SensorFrame", lambda: ref_receive(sensor_raw),
         lambda: lean_receive(sensor_raw)),
        ("fcu: a 100 Hz step (4 frames) -> frame", lambda: ref_receive(step_100hz),
         lambda: lean_receive(step_100hz)),
    ]  # fmt: skip
    print("\nHIL codec, µs per call (best of 7 x 2000, thread CPU time, interleaved):")
    print(f"  {'':<40}{'pymavlink':>10}{'lean':>8}{'ratio':>8}")
    for name, ref, lean in cases:
        a = b = math.inf
        for _ in range(3):  # interleave A, B, A, B ...
            a = min(a, _min_us(ref, 1000, 3))
            b = min(b, _min_us(lean, 1000, 3))
        print(f"  {name:<40}{a:>10.1f}{b:>8.1f}{a / b:>7.1f}x")
        assert a > 0 and b > 0


def _echo_sim(server: socket.socket, frames: bytes, steps: int) -> None:
    """A sim stand-in (child process): per step, send one step's frames, wait for one answer."""
    conn, _ = server.accept()
    if conn.family == socket.AF_INET:
        conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    for _ in range(steps):
        conn.sendall(frames)
        got = b""
        while not got:
            got = conn.recv(4096)
    conn.close()


def test_fcu_end_of_tcp_vs_unix_socket_per_lockstep_round_trip(tmp_path):
    """fcu-side CPU per lockstep round trip (receive + decode one step, send the answer) over
    loopback TCP and over a Unix-domain socket, against a stand-in sim process that only echoes
    (so the figure is the fcu end of the link), interleaved TCP, Unix, TCP, Unix."""
    mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=51)
    sensor = mavlink2.MAVLink_hil_sensor_message(
        2500, 0.0, 0.0, -9.8, 0.0, 0.0, 0.0, 0.2, 0.0, 0.4, 1013.0, 0.0, 0.0, 20.0, 0x1FFF, 0
    ).pack(mav)
    steps = 6000
    best: dict[str, float] = {"tcp": math.inf, "unix": math.inf}
    for rep in range(4):
        for kind in ("tcp", "unix"):
            if kind == "tcp":
                server = socket.create_server(("127.0.0.1", 0))
                address: object = server.getsockname()[:2]
            else:
                address = str(tmp_path / f"sim{rep}.sock")
                server = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
                server.bind(address)
                server.listen(1)
            pid = os.fork()
            if pid == 0:  # the child: echo, then leave without running pytest's teardown
                try:
                    _echo_sim(server, sensor, steps)
                finally:
                    os._exit(0)
            server.close()
            link = HilClientLink("hil", address, 1, 1, recv_timeout_s=2.0)  # type: ignore[arg-type]
            assert link.connect(2.0)
            dec = FcuHilDecoder()
            done = 0
            t0 = time.process_time()
            while done < steps:
                link.receive(wait=True)
                while (frame := link.next_frame(dec, _ignore)) is not None:
                    link.send_actuator(frame.time_us, (0.5,) * 4, True)
                    done += 1
            cpu_us = (time.process_time() - t0) / steps * 1e6
            link.close()
            os.waitpid(pid, 0)
            best[kind] = min(best[kind], cpu_us)
    print(
        f"\nfcu end of the HIL link, CPU per lockstep round trip (best of 4 x {steps}): "
        f"TCP {best['tcp']:.1f} µs, Unix {best['unix']:.1f} µs "
        f"({best['tcp'] / best['unix']:.2f}x)"
    )
    assert best["tcp"] > 0 and best["unix"] > 0


def _proc_cpu_s(pid: int) -> float:
    """User + system CPU seconds of a process so far (Linux /proc; NaN elsewhere)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            fields = f.read().rsplit(")", 1)[1].split()
    except OSError:
        return math.nan
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _fcu_on(sim_address: str, port: int, params: Path) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "fcu", "--sim", sim_address, "--out", f"127.0.0.1:{port}",
         "--tcp", "-1", "--no-record", "--params", str(params)],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, stdin=subprocess.DEVNULL,
        env=dict(os.environ, PYTHONUNBUFFERED="1"), cwd=Path(__file__).resolve().parents[2],
    )  # fmt: skip


def test_real_fcu_cpu_per_cycle_over_tcp_and_unix_socket():
    """The real sim and fcu processes (disarmed on the ground, --speed max): CPU µs per 400 Hz
    cycle of each process over 8 s of wall time, HIL over loopback TCP vs the sim's Unix socket
    (`sim serve --unix`, `fcu --sim unix:PATH`), interleaved TCP, Unix, TCP, Unix."""
    workdir = Path(tempfile.mkdtemp(prefix="bench-fcu-unix-"))
    rows: dict[str, list[tuple[float, float, float]]] = {"tcp": [], "unix": []}
    for rep in range(2):
        for kind in ("tcp", "unix"):
            sock_path = workdir / f"sim{rep}.sock"
            sim = start_sim("--airframe", "kisilowski2020", "--unix", str(sock_path))
            gcs = _free_udp_port()
            where = sim.address if kind == "tcp" else f"unix:{sock_path}"
            fcu = _fcu_on(where, gcs.getsockname()[1], workdir / f"{kind}{rep}.parm")
            rx = mavlink2.MAVLink(None)
            try:
                _wait_sim_time(gcs, rx)
                time.sleep(2.0)  # warm-up
                t0, _ = _wait_sim_time(gcs, rx)
                cpu0 = (_proc_cpu_s(fcu.pid), _proc_cpu_s(sim.proc.pid))
                time.sleep(8.0)
                t1, _ = _wait_sim_time(gcs, rx)
                cpu1 = (_proc_cpu_s(fcu.pid), _proc_cpu_s(sim.proc.pid))
            finally:
                _stop_pair(fcu, sim, gcs)
            cycles = (t1 - t0) / STEP_S
            rows[kind].append(
                ((cpu1[0] - cpu0[0]) / cycles * 1e6, (cpu1[1] - cpu0[1]) / cycles * 1e6,
                 (t1 - t0) / 8.0)
            )  # fmt: skip
    print("\nreal sim + fcu, disarmed, --speed max: CPU µs per 400 Hz cycle (best of 2)")
    for kind, values in rows.items():
        fcu_us = min(v[0] for v in values)
        sim_us = min(v[1] for v in values)
        rtf = max(v[2] for v in values)
        print(f"  HIL over {kind:<5} fcu {fcu_us:6.1f}  sim {sim_us:6.1f}  (~{rtf:.1f}x real time)")
    assert all(v[0] > 0 for values in rows.values() for v in values)


class _InProcessSim:
    """The sim's `HilSession` behind a socket-shaped object, for `HilClientLink._sock`: the
    fcu's `sendall` of its answer steps the session (timed apart), `recv_into` hands over the
    next step's frames. No system calls on the HIL side: what is left is the fcu's own work."""

    def __init__(self, session: HilSession) -> None:
        self.session = session
        session.connect()
        self.pending = bytearray(session.step())
        self.sim_s = 0.0
        self._readable = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)  # select() sees data
        self._readable.bind(("127.0.0.1", 0))
        self._readable.sendto(b"x", self._readable.getsockname())

    def fileno(self) -> int:
        return self._readable.fileno()

    def sendall(self, raw) -> None:
        t0 = time.thread_time()
        self.session.receive(raw)
        if self.session.ready():
            self.pending += self.session.step_frames()
        self.sim_s += time.thread_time() - t0

    def recv_into(self, view, nbytes: int = 0, flags: int = 0) -> int:
        n = len(self.pending)
        if not n:
            raise BlockingIOError
        view[:n] = self.pending
        del self.pending[:]
        return n

    def close(self) -> None:
        self._readable.close()


def _run_cycles(runtime, sinks, cycles: int, until=lambda: False, drain_s=None) -> None:
    """Run the fcu runtime `cycles` control cycles (or until `until()`), reading the GCS sink
    sockets every 10 passes so they never fill; the CPU of that reading is added to
    `drain_s[0]` when given, so a bench can take it out of its figure."""
    end, passes = runtime.cycles + cycles, 0
    while runtime.cycles < end and not until():
        runtime.run_once()
        passes += 1
        if passes % 10 == 0:
            t0 = time.thread_time()
            for s in sinks:
                with contextlib.suppress(BlockingIOError):
                    while True:
                        s.recv(65536, socket.MSG_DONTWAIT)
            if drain_s is not None:
                drain_s[0] += time.thread_time() - t0


def _attach_in_process_sim(runtime) -> _InProcessSim:
    """Put a kisilowski2020 sim (1200 Hz physics, 400 Hz HIL) behind `runtime`'s HIL link in
    this process, connected as a real sim would be; returns it."""
    model = VehicleModel(load_airframe("kisilowski2020"), physics_rate_hz=1200.0)
    sensors = SensorSuite(SensorConfig(), np.random.default_rng(0), DEFAULT_HOME)
    sim = _InProcessSim(HilSession(SimWorld(model, sensors, step_us=2500), warn=None))
    runtime.hil._sock = sim  # type: ignore[assignment]
    runtime.hil._reset_receive()
    runtime._sim_was_connected = True
    runtime.gcs.sim_link_changed(connected=True)
    return sim


def test_fcu_runtime_cpu_per_cycle_around_autopilot_step_in_process(tmp_path):
    """The fcu's whole runtime (`build_fcu`: every protocol, two UDP GCS links streaming their
    default telemetry) on a GUIDED hover, the sim in process behind `_InProcessSim`: thread CPU
    per 400 Hz cycle spent outside `Autopilot.step` and outside the sim (the brief C figure
    without the HIL system calls), min over 8 blocks of 4 s of sim time."""
    from fcu.app import FcuConfig, build_fcu
    from fcu.core import CopterMode

    sinks = [_free_udp_port() for _ in range(2)]
    for s in sinks:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
    cfg = FcuConfig(sim=("127.0.0.1", 9), outs=[s.getsockname()[:2] for s in sinks],
                    tcp_port=None, params_path=tmp_path / "fcu.parm")  # fmt: skip
    runtime, _ = build_fcu(cfg)
    sim = _attach_in_process_sim(runtime)
    step_s = [0.0]
    core_step = runtime.autopilot.step

    def timed_step(frame):
        t0 = time.thread_time()
        out = core_step(frame)
        step_s[0] += time.thread_time() - t0
        return out

    runtime.autopilot.step = timed_step

    drain_s = [0.0]  # the bench's own reading of the GCS sockets, taken out of the figure

    def run(cycles: int, until=lambda: False) -> None:
        _run_cycles(runtime, sinks, cycles, until, drain_s)

    ap = runtime.autopilot
    run(400 * 60, lambda: not ap.prearm_failures() and ap.status.health.horiz_pos_ok)
    assert (ap.set_mode(CopterMode.GUIDED), ap.arm(), ap.takeoff(10.0)) == (0, 0, 0)
    run(400 * 12)
    rows = []
    for _ in range(8):
        step_s[0] = sim.sim_s = drain_s[0] = 0.0
        c0, t0 = runtime.cycles, time.thread_time()
        run(400 * 4)
        n = runtime.cycles - c0
        total = time.thread_time() - t0
        rest_s = total - step_s[0] - sim.sim_s - drain_s[0]
        rows.append((rest_s / n * 1e6, step_s[0] / n * 1e6))
    rest_us, step_us = min(r[0] for r in rows), min(r[1] for r in rows)
    print(f"\nfcu runtime in process, GUIDED hover at {-ap.status.nav.pos_ned_m[2]:.1f} m: "
          f"{rest_us:.1f} µs CPU per cycle outside Autopilot.step ({step_us:.1f} µs) and the "
          "sim (min of 8 blocks; no HIL system calls)")  # fmt: skip
    sim.close()
    for s in sinks:
        s.close()
    for link in runtime.gcs.links:
        link.close()
    assert rest_us > 0 and abs(-ap.status.nav.pos_ned_m[2] - 10.0) < 1.0


def test_fcu_per_cycle_gcs_hooks_cpu_in_process(tmp_path):
    """Thread CPU per 400 Hz cycle of each GCS cycle hook, averaged over all cycles: the
    every-cycle ones (`GcsEndpoint.on_each_cycle`: the app's refresh with the recording tap)
    and the scheduled ones (`on_due` / `on_change`: streams, heartbeat, missions, modes, home,
    ...; they run only on the cycles they are due or woken) in the fcu's whole runtime on a
    GUIDED hover with recording on, the sim in process (`_InProcessSim`); min over 6 blocks of
    2 s of sim time. The figures include the timing wrapper (two `thread_time` calls, ~0.3-0.5
    µs per call of a hook)."""
    from fcu.app import FcuConfig, build_fcu
    from fcu.core import CopterMode

    sinks = [_free_udp_port() for _ in range(2)]
    cfg = FcuConfig(sim=("127.0.0.1", 9), outs=[s.getsockname()[:2] for s in sinks],
                    tcp_port=None, params_path=tmp_path / "fcu.parm",
                    record_path=tmp_path / "hooks.mcap")  # fmt: skip
    runtime, recorder = build_fcu(cfg)
    sim = _attach_in_process_sim(runtime)
    gcs = runtime.gcs
    spent: dict[str, float] = {}

    def timed(hook):
        name = getattr(hook, "__qualname__", repr(hook)).replace(".<locals>", "")
        spent[name] = 0.0

        def run_hook(frame):
            t0 = time.thread_time()
            due = hook(frame)  # a scheduled hook's next due time: passed on
            spent[name] += time.thread_time() - t0
            return due

        return run_hook

    wrapped = {id(entry[1]): timed(entry[1]) for entry in gcs._hooks}
    gcs._cycle_hooks[:] = [wrapped[id(h)] for h in gcs._cycle_hooks]
    for entry in gcs._hooks:
        entry[1] = wrapped[id(entry[1])]

    def run(cycles: int, until=lambda: False) -> None:
        _run_cycles(runtime, sinks, cycles, until)

    ap = runtime.autopilot
    run(400 * 60, lambda: not ap.prearm_failures() and ap.status.health.horiz_pos_ok)
    assert (ap.set_mode(CopterMode.GUIDED), ap.arm(), ap.takeoff(10.0)) == (0, 0, 0)
    run(400 * 6)
    best: dict[str, float] = {}
    for _ in range(6):
        for name in spent:
            spent[name] = 0.0
        c0 = runtime.cycles
        run(400 * 2)
        n = runtime.cycles - c0
        for name, s in spent.items():
            best[name] = min(best.get(name, math.inf), s / n * 1e6)
    print("\nGCS cycle hooks, recording on, GUIDED hover (µs CPU per cycle, min of 6 blocks):")
    for name, us in best.items():
        print(f"  {name:<40}{us:6.2f}")
    print(f"  {'all':<40}{sum(best.values()):6.2f}")
    sim.close()
    for s in sinks:
        s.close()
    for link in runtime.gcs.links:
        link.close()
    recorder.close()
    assert len(best) >= 5 and best["StreamsProtocol._on_cycle"] > 0


def _sim_cpu_split_s(pid: int) -> tuple[float, float]:
    """(user, system) CPU seconds of a process so far (Linux /proc; NaN elsewhere)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            fields = f.read().rsplit(")", 1)[1].split()
    except OSError:
        return math.nan, math.nan
    tick = os.sysconf("SC_CLK_TCK")
    return int(fields[11]) / tick, int(fields[12]) / tick


def _answer_steps(link: HilClientLink, dec: FcuHilDecoder, steps: int, hover: float) -> None:
    """Answer `steps` HIL_SENSORs on `link` with hover commands, as the fcu's link does."""
    done = 0
    while done < steps:
        link.receive(wait=True)
        while (frame := link.next_frame(dec, _ignore)) is not None:
            link.send_actuator(frame.time_us, (hover,) * 4, True)
            done += 1


def test_sim_process_cpu_per_lockstep_step_against_the_fcu_link():
    """The sim process's CPU per lockstep step (user and system, from /proc) at --speed max,
    hovering at 10 m, answered by the fcu's own HIL link (`HilClientLink`: lean decode, lean
    answer) so the client costs little; with the in-process cost of `SimWorld.step` (physics
    and sensors) beside it, the rest is the sim's per-step overhead (packing, answer decode,
    socket calls). Best of 3 runs of 8000 steps."""
    airframe = load_airframe("kisilowski2020")
    hover = VehicleModel(airframe).hover_throttle()
    model = VehicleModel(airframe, spawn_alt_m=10.0, physics_rate_hz=1200.0)
    sensors = SensorSuite(SensorConfig(), np.random.default_rng(0), DEFAULT_HOME)
    world = SimWorld(model, sensors, step_us=2500, spawn_alt_m=10.0)
    for _ in range(400):
        world.step((hover,) * 4)
    world_us = _min_us(lambda: world.step((hover,) * 4), 2000, 5)
    best = (math.inf, math.inf, math.inf)
    steps = 8000
    for _ in range(3):
        sim = start_sim("--airframe", "kisilowski2020", "--spawn-alt", "10")
        try:
            link = HilClientLink("hil", (sim.host, sim.port), 1, 1, recv_timeout_s=5.0)
            assert link.connect(5.0)
            dec = FcuHilDecoder()
            _answer_steps(link, dec, 800, hover)  # warm-up
            user0, sys0 = _sim_cpu_split_s(sim.proc.pid)
            _answer_steps(link, dec, steps, hover)
            user1, sys1 = _sim_cpu_split_s(sim.proc.pid)
            link.close()
        finally:
            sim.stop()
        user_us, sys_us = (user1 - user0) / steps * 1e6, (sys1 - sys0) / steps * 1e6
        if user_us + sys_us < sum(best[:2]):
            best = (user_us, sys_us, user_us + sys_us)
    print(
        f"\nsim process, lockstep against the fcu's HIL link, --speed max (best of 3 x {steps}):"
        f" {best[2]:.1f} µs CPU per step (user {best[0]:.1f}, system {best[1]:.1f}); "
        f"SimWorld.step in process {world_us:.1f} µs -> per-step overhead "
        f"{best[2] - world_us:.1f} µs"
    )
    assert best[2] > 0
