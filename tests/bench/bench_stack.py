"""Real-time factor of the whole stack, and where one control cycle spends its time.

(a) The two-process lockstep stack (launcher `--speed max`, TCP GCS flying a scripted flight:
    arm, takeoff 10 m, hold, land; telemetry also streaming to a UDP listener on the GCS port),
    recording on and with `--no-record`: sim seconds (the vehicle's `time_boot_ms`) per wall
    second. The gap is the recording cost (issue 6 target: <= 10 %). Also the CPU time the sim
    and the fcu process each spend per 400 Hz cycle over the flight (Linux /proc; NaN elsewhere):
    the figure that does not depend on how busy the machine is (issue 3).
(b) The in-process loop (`tests/integration/harness.Loop`, no sockets) hovering for 60 s.
Then a per-cycle breakdown of (b): physics, sensors, Autopilot.step, the rest of the harness.

Figures are wall-clock and depend on the machine and its load: they are printed, not asserted.
"""

from __future__ import annotations

import math
import os
import socket
import threading
import time

import pytest

from fcu.core import CopterMode
from tests.e2e.stack import Stack, free_port

pytestmark = [pytest.mark.bench, pytest.mark.filterwarnings("ignore:airframe")]
FLIGHT_SIM_S = 60.0
FCU_HZ = 400.0  # sensor frames (lockstep steps, fcu cycles) per sim second
TAKEOFF_ALT_M = 10.0


class UdpSink:
    """Drains whatever the fcu streams to the GCS port (a QGC that only listens)."""

    def __init__(self, port: int) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", port))
        self.sock.settimeout(0.2)
        self.datagrams = 0
        self.bytes = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._drain, daemon=True)
        self._thread.start()

    def _drain(self) -> None:
        while not self._stop.is_set():
            try:
                data = self.sock.recv(65536)
            except TimeoutError:
                continue
            except OSError:
                return
            self.datagrams += 1
            self.bytes += len(data)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2.0)
        self.sock.close()


def _stack_processes(launcher_pid: int) -> dict[str, int]:
    """{"sim": pid, "fcu": pid} of the launcher's children (Linux /proc; {} elsewhere)."""
    out: dict[str, int] = {}
    try:
        for tid in os.listdir(f"/proc/{launcher_pid}/task"):
            with open(f"/proc/{launcher_pid}/task/{tid}/children") as f:
                for pid in f.read().split():
                    with open(f"/proc/{pid}/cmdline", "rb") as c:
                        argv = c.read().split(b"\0")
                    for role in ("sim", "fcu"):
                        if role.encode() in argv[1:3]:
                            out[role] = int(pid)
    except OSError:
        return {}
    return out


def _cpu_s(pid: int) -> float:
    """User + system CPU seconds of a process so far (Linux /proc)."""
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def scripted_flight(tmp_path, record: bool) -> dict[str, float]:
    """Arm, take off to 10 m, hold, land, all within 60 s of sim time; figures of the run."""
    port = free_port(socket.SOCK_DGRAM)
    sink = UdpSink(port)
    stack = Stack(tmp_path, record=record, gcs_udp_port=port).start()
    v = stack.connect()
    try:
        v.wait_armable()
        procs = _stack_processes(stack.proc.pid)
        cpu0 = {role: _cpu_s(pid) for role, pid in procs.items()}
        sim0, wall0 = v.sim_time_s, time.perf_counter()
        assert v.set_mode("GUIDED") == 0 and v.arm() == 0 and v.takeoff(TAKEOFF_ALT_M) == 0
        v.wait_rel_alt_m(TAKEOFF_ALT_M - 0.5, TAKEOFF_ALT_M + 0.5, minimum_duration_s=2.0)
        v.run_for(max(0.0, sim0 + FLIGHT_SIM_S - 25.0 - v.sim_time_s))  # hold
        assert v.set_mode("LAND") == 0
        v.wait_disarmed(timeout_sim_s=40.0)
        if v.sim_time_s < sim0 + FLIGHT_SIM_S:
            v.run_for(sim0 + FLIGHT_SIM_S - v.sim_time_s)
        sim_s, wall_s = v.sim_time_s - sim0, time.perf_counter() - wall0
        cycles = sim_s * FCU_HZ
        cpu_us = {role: (_cpu_s(pid) - cpu0[role]) / cycles * 1e6 for role, pid in procs.items()}
    finally:
        v.close()
        stack.stop()
        sink.close()
    size = stack.record_path.stat().st_size if record and stack.record_path.exists() else 0
    return {"sim_s": sim_s, "wall_s": wall_s, "rtf": sim_s / wall_s, "udp_datagrams":
            sink.datagrams, "mcap_bytes": size, "sim_cpu_us": cpu_us.get("sim", math.nan),
            "fcu_cpu_us": cpu_us.get("fcu", math.nan)}  # fmt: skip


@pytest.mark.timeout(900)
def test_stack_real_time_factor_with_and_without_recording(tmp_path):
    rows = []
    for record in (True, False):
        d = tmp_path / ("rec" if record else "norec")
        d.mkdir()
        rows.append((record, scripted_flight(d, record)))
    print("\nlockstep stack, --speed max, scripted 60 s flight (arm, takeoff 10 m, hold, land)")
    print(f"{'recording':<11}{'sim s':>8}{'wall s':>9}{'sim/wall':>10}{'UDP dgrams':>12}"
          f"{'MCAP MB':>9}{'sim CPU':>10}{'fcu CPU':>10}  (CPU: µs per 400 Hz cycle)")  # fmt: skip
    for record, f in rows:
        mb = f["mcap_bytes"] / 1e6
        print(f"{'on' if record else 'off':<11}{f['sim_s']:>8.1f}{f['wall_s']:>9.2f}"
              f"{f['rtf']:>10.2f}{f['udp_datagrams']:>12}{mb:>9.2f}"
              f"{f['sim_cpu_us']:>10.0f}{f['fcu_cpu_us']:>10.0f}")  # fmt: skip
    on, off = rows[0][1]["rtf"], rows[1][1]["rtf"]
    print(
        f"recording cost: {100.0 * (1.0 - on / off):.1f} % of the no-record speed "
        "(issue 6 target <= 10 %)"
    )
    assert on > 0 and off > 0


def test_in_process_loop_real_time_factor_and_cycle_profile():
    from tests.integration.harness import LOOP_HZ, Loop

    loop = Loop()
    loop.wait_ready()
    loop.ap.set_mode(CopterMode.GUIDED)
    loop.ap.arm()
    loop.ap.takeoff(TAKEOFF_ALT_M)
    loop.run(15.0)  # climb and settle
    t0 = time.perf_counter()
    loop.run(FLIGHT_SIM_S)
    wall_s = time.perf_counter() - t0
    print(f"\nin-process Loop (no sockets), 60 s hover at {loop.alt_m:.1f} m: "
          f"{wall_s:.2f} s wall, {FLIGHT_SIM_S / wall_s:.2f} sim s per wall s, "
          f"{wall_s / (FLIGHT_SIM_S * LOOP_HZ) * 1e6:.0f} µs per 400 Hz cycle")  # fmt: skip

    # profile: wrap the three parts of a cycle with perf_counter accumulators
    spent = {"physics (VehicleModel.advance)": 0.0, "sensors (SensorSuite.sample)": 0.0,
             "autopilot (Autopilot.step)": 0.0}  # fmt: skip
    parts = [(loop.model, "advance", "physics (VehicleModel.advance)"),
             (loop.sensors, "sample", "sensors (SensorSuite.sample)"),
             (loop.ap, "step", "autopilot (Autopilot.step)")]  # fmt: skip

    def timed(fn, key):
        def wrapper(*a, **k):
            s = time.perf_counter()
            try:
                return fn(*a, **k)
            finally:
                spent[key] += time.perf_counter() - s

        return wrapper

    originals = [(obj, name, getattr(obj, name)) for obj, name, _ in parts]
    for (obj, name, key), (_, _, fn) in zip(parts, originals, strict=True):
        setattr(obj, name, timed(fn, key))
    n = 10 * LOOP_HZ
    t0 = time.perf_counter()
    loop.run(10.0)
    total_s = time.perf_counter() - t0
    for obj, name, fn in originals:
        setattr(obj, name, fn)
    print(f"one cycle, mean over {n} cycles of hover ({total_s / n * 1e6:.0f} µs incl. timers):")
    for key, s in spent.items():
        print(f"  {key:<34}{s / n * 1e6:>8.1f} µs {100 * s / total_s:>5.1f} %")
    rest = total_s - sum(spent.values())
    print(f"  {'harness (frame building, timers)':<34}{rest / n * 1e6:>8.1f} µs "
          f"{100 * rest / total_s:>5.1f} %")  # fmt: skip
    assert abs(loop.alt_m - TAKEOFF_ALT_M) < 1.0  # it really was hovering
