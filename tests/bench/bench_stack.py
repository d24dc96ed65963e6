"""Real-time factor of the whole stack, and where one control cycle spends its time.

(a) The two-process lockstep stack (launcher `--speed max`, TCP GCS flying a scripted flight:
    arm, takeoff 10 m, hold, land; telemetry also streaming to a UDP listener on the GCS port),
    recording on and with `--no-record`, and, when the fcu takes `--sim unix:PATH`, over the
    launcher's Unix-socket HIL link as well as TCP; the configurations interleaved, REPS rounds,
    medians printed: sim seconds (the vehicle's `time_boot_ms`) per wall second. The recording
    gap is the recording cost (issue 6 target: <= 10 %). Also the CPU time the sim and the fcu
    process each spend per 400 Hz cycle over the flight, and the fcu's children (the recorder
    worker) (Linux /proc; NaN elsewhere): the figures that depend least on how busy the machine
    is (issue 3; CPU time still grows when other work thrashes the caches).
(b) The in-process loop (`tests/integration/harness.Loop`, no sockets) hovering for 60 s.
Then a per-cycle breakdown of (b): physics, sensors, Autopilot.step, the rest of the harness.

Figures are wall-clock and depend on the machine and its load: they are printed, not asserted.
"""

from __future__ import annotations

import math
import os
import socket
import statistics
import subprocess
import sys
import threading
import time

import pytest

from fcu.core import CopterMode
from tests.e2e.stack import Stack, free_port

pytestmark = [pytest.mark.bench, pytest.mark.filterwarnings("ignore:airframe")]
FLIGHT_SIM_S = 60.0
REPS = int(os.environ.get("QUADSITL_BENCH_STACK_REPS", "2"))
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


def _descendants(pid: int) -> list[int]:
    """Every process below `pid` (Linux /proc; [] elsewhere)."""
    out, todo = [], [pid]
    while todo:
        parent = todo.pop()
        try:
            for tid in os.listdir(f"/proc/{parent}/task"):
                with open(f"/proc/{parent}/task/{tid}/children") as f:
                    kids = [int(k) for k in f.read().split()]
                out += kids
                todo += kids
        except OSError:
            continue
    return out


def _cpu_total_s(pids: list[int]) -> float:
    total = 0.0
    for pid in pids:
        try:
            total += _cpu_s(pid)
        except OSError:
            continue
    return total


def fcu_takes_unix_socket() -> bool:
    """True once the fcu's `--sim` takes `unix:PATH` (its help says so)."""
    text = subprocess.run(
        [sys.executable, "-m", "fcu", "--help"], capture_output=True, text=True, timeout=60
    ).stdout
    return "unix:" in text


def scripted_flight(tmp_path, record: bool, link: str = "tcp") -> dict[str, float]:
    """Arm, take off to 10 m, hold, land, all within 60 s of sim time; figures of the run."""
    port = free_port(socket.SOCK_DGRAM)
    sink = UdpSink(port)
    stack = Stack(
        tmp_path, record=record, gcs_udp_port=port, extra_args=["--sim-link", link]
    ).start()
    v = stack.connect()
    try:
        v.wait_armable()
        procs = {role: [pid] for role, pid in _stack_processes(stack.proc.pid).items()}
        if "fcu" in procs:
            procs["worker"] = _descendants(procs["fcu"][0])  # the recorder worker, if any
        cpu0 = {role: _cpu_total_s(pids) for role, pids in procs.items()}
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
        cpu_us = {
            role: (_cpu_total_s(pids) - cpu0[role]) / cycles * 1e6 for role, pids in procs.items()
        }
    finally:
        v.close()
        stack.stop()
        sink.close()
    size = stack.record_path.stat().st_size if record and stack.record_path.exists() else 0
    return {"sim_s": sim_s, "wall_s": wall_s, "rtf": sim_s / wall_s, "udp_datagrams":
            sink.datagrams, "mcap_bytes": size, "sim_cpu_us": cpu_us.get("sim", math.nan),
            "fcu_cpu_us": cpu_us.get("fcu", math.nan),
            "worker_cpu_us": cpu_us.get("worker", 0.0)}  # fmt: skip


_COLUMNS = ("rtf", "sim_cpu_us", "fcu_cpu_us", "worker_cpu_us")


def _row(name: str, f: dict[str, float]) -> str:
    return (f"{name:<16}{f['sim_s']:>7.1f}{f['wall_s']:>8.2f}{f['rtf']:>9.2f}"
            f"{f['udp_datagrams']:>8}{f['mcap_bytes'] / 1e6:>8.2f}{f['sim_cpu_us']:>9.1f}"
            f"{f['fcu_cpu_us']:>9.1f}{f['worker_cpu_us']:>9.1f}")  # fmt: skip


@pytest.mark.timeout(1800)
def test_stack_real_time_factor_with_and_without_recording(tmp_path):
    configs = [("tcp", True), ("tcp", False)]
    if fcu_takes_unix_socket():
        configs += [("unix", False), ("unix", True)]
    else:
        print("\n(the fcu does not take --sim unix:PATH yet: TCP only)")
    runs: dict[tuple[str, bool], list[dict[str, float]]] = {c: [] for c in configs}
    print("\nlockstep stack, --speed max, scripted 60 s flight (arm, takeoff 10 m, hold, land)")
    print(f"{'link, recording':<16}{'sim s':>7}{'wall s':>8}{'sim/wall':>9}{'UDP':>8}"
          f"{'MCAP MB':>8}{'sim CPU':>9}{'fcu CPU':>9}{'worker':>9}"
          "  (CPU: µs per 400 Hz cycle)")  # fmt: skip
    for rep in range(REPS):  # interleaved: A, B, C, A, B, C, ...
        for link, record in configs:
            d = tmp_path / f"{link}-{'rec' if record else 'norec'}-{rep}"
            d.mkdir()
            f = scripted_flight(d, record, link)
            runs[(link, record)].append(f)
            print(_row(f"{link}, {'on' if record else 'off'}", f), flush=True)
    med = {c: {k: statistics.median(r[k] for r in rs) for k in _COLUMNS} for c, rs in runs.items()}
    print(f"medians over {REPS} interleaved rounds:")
    for (link, record), m in med.items():
        print(f"  {link}, recording {'on ' if record else 'off'}: {m['rtf']:6.2f}x real time, "
              f"CPU per cycle sim {m['sim_cpu_us']:.1f} µs, fcu {m['fcu_cpu_us']:.1f} µs, "
              f"recorder worker {m['worker_cpu_us']:.1f} µs")  # fmt: skip
    for link in ("tcp", "unix"):
        if (link, True) in med:
            on, off = med[(link, True)]["rtf"], med[(link, False)]["rtf"]
            print(f"recording cost ({link}): {100.0 * (1.0 - on / off):.1f} % of the no-record "
                  "speed (issue 6 target <= 10 %)")  # fmt: skip
    if ("unix", False) in med:
        tcp, unix = med[("tcp", False)], med[("unix", False)]
        print(f"Unix vs TCP HIL link, no recording: RTF x{unix['rtf'] / tcp['rtf']:.2f}, "
              f"sim CPU x{unix['sim_cpu_us'] / tcp['sim_cpu_us']:.2f}, "
              f"fcu CPU x{unix['fcu_cpu_us'] / tcp['fcu_cpu_us']:.2f}")  # fmt: skip
    assert all(r["rtf"] > 0 for rs in runs.values() for r in rs)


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
