"""How many vehicles keep real time: `quadsitl -n N --speed 1` for N = 1, 2, 4, ...

Each fleet is the real launcher (2N processes: sim + fcu per vehicle, recording on) with one
pymavlink client on the shared GCS UDP port, as QGroundControl would listen. Per vehicle the rate
is sim seconds (its own `time_boot_ms`) per wall second over a fixed window after warm-up. Prints
the table, the largest N with every vehicle (and every smaller fleet) at >= 0.95x real time,
and the CPU cost: core-seconds of every process the launcher started (sims, fcus, recorder
workers) per vehicle sim-second, CPU and sim time read at the same two instants. Unlike the
rates this does not need idle cores (it grows only a little when other work thrashes the caches),
so "vehicles per core" = 1 / that cost is the figure to compare (issue 10 target >= 20, i.e.
<= 0.05 core-s per vehicle sim-s). Stops doubling once the mean vehicle is below half real time
(or at MAX_N), with and without recording.
"""

from __future__ import annotations

import os
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import pytest
from pymavlink import mavutil

from tests.e2e.stack import REPO, free_port

pytestmark = pytest.mark.bench

MAX_N = int(os.environ.get("QUADSITL_BENCH_FLEET_MAX", "16"))
WARMUP_S = 4.0
WINDOW_S = 10.0
REAL_TIME = 0.95
GIVE_UP = 0.5  # stop doubling once the mean vehicle runs at less than half real time


def _descendants(pid: int) -> list[int]:
    """Every process below `pid`: sims, fcus and the fcus' recorder workers (Linux /proc)."""
    parent_of = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            parent_of[int(entry.name)] = int(fields[1])
    out, todo = [], [pid]
    while todo:
        parent = todo.pop()
        kids = [p for p, pp in parent_of.items() if pp == parent]
        out += kids
        todo += kids
    return out


def _cpu_s(pids: list[int]) -> float:
    """User + system CPU seconds the processes used so far (Linux /proc)."""
    total = 0
    for pid in pids:
        try:
            fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        total += int(fields[11]) + int(fields[12])  # utime, stime (fields 14, 15)
    return total / os.sysconf("SC_CLK_TCK")


def _fleet_rates(
    n: int, workdir: Path, record: bool, extra: tuple[str, ...] = ()
) -> tuple[dict[int, float], float]:
    """Sim/wall rate per sysid for a fleet of `n` at --speed 1, and CPU s per vehicle sim s.

    CPU (all the launcher's descendants) and every vehicle's latest sim time are read at the
    same two instants, WINDOW_S apart after WARMUP_S: cost = CPU used / sim seconds flown.
    """
    gcs_port = free_port(socket.SOCK_DGRAM)
    conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{gcs_port}", source_system=255)
    cmd = [
        sys.executable, "-m", "gcs.launcher", "-n", str(n), "--speed", "1", "--quiet",
        "--sim-port", "0", "--tcp", "-1", "--out", f"127.0.0.1:{gcs_port}",
        "--flights-dir", str(workdir / "flights"), "--params", str(workdir / "params.parm"),
    ]  # fmt: skip
    if not record:
        cmd.append("--no-record")
    cmd += extra
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen(
        cmd, cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
        stdin=subprocess.DEVNULL, text=True, start_new_session=True,
    )  # fmt: skip
    up = threading.Event()
    output: list[str] = []

    def pump() -> None:
        assert proc.stdout is not None
        for line in proc.stdout:
            output.append(line.rstrip())
            if line.startswith("quadsitl: stack is up"):
                up.set()

    threading.Thread(target=pump, daemon=True).start()
    try:
        deadline = time.monotonic() + 120.0 + 15.0 * n
        while not up.wait(0.2):
            if proc.poll() is not None or time.monotonic() > deadline:
                raise AssertionError("fleet did not come up:\n" + "\n".join(output[-40:]))
        latest: dict[int, float] = {}  # sysid -> latest sim time heard, s
        t_start = time.monotonic() + WARMUP_S
        t_end = t_start + WINDOW_S
        pids = _descendants(proc.pid)
        start: tuple[float, float, dict[int, float]] | None = None  # wall, CPU, sim times
        while (now := time.monotonic()) < t_end:
            if start is None and now >= t_start:
                start = (now, _cpu_s(pids), dict(latest))
            msg = conn.recv_match(blocking=True, timeout=0.1)
            if msg is None or msg.get_srcComponent() != 1:
                continue
            t_ms = getattr(msg, "time_boot_ms", None)
            if t_ms is not None:
                latest[msg.get_srcSystem()] = t_ms / 1000.0
        wall1, cpu1 = time.monotonic(), _cpu_s(pids)
        assert proc.poll() is None, "fleet died:\n" + "\n".join(output[-40:])
        if start is None:  # this process was starved past the whole window: not real time
            return {sysid: 0.0 for sysid in range(1, n + 1)}, float("inf")
        wall0, cpu0, sim0 = start
        rates = {}
        for sysid in range(1, n + 1):
            if sysid not in sim0 or sysid not in latest:
                rates[sysid] = 0.0  # not heard before and during the window: not keeping up
                continue
            rates[sysid] = (latest[sysid] - sim0[sysid]) / (wall1 - wall0)
        sim_s = sum(rates.values()) * (wall1 - wall0)
        return rates, ((cpu1 - cpu0) / sim_s if sim_s > 0 else float("inf"))
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
            try:
                proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait()
        conn.close()


def _sweep(record: bool) -> int:
    """Print the table for N = 1, 2, 4, ... and return the largest N all at >= REAL_TIME."""
    what = "recording on" if record else "no recording"
    print(f"\nfleet at --speed 1 on {os.cpu_count()} cores ({what}, TCP off)")
    print(f"load average at start: {os.getloadavg()[0]:.1f} (other work shares these cores)")
    print(
        f"{'N':>4} {'min x':>7} {'mean x':>7} {'max x':>7}  {'CPU s/sim s/vehicle':>20}"
        f"  all >= {REAL_TIME}x"
    )
    best, n, costs = 0, 1, []
    while n <= MAX_N:
        with tempfile.TemporaryDirectory() as tmp:
            rates, cpu_per_sim_s = _fleet_rates(n, Path(tmp), record)
        costs.append(cpu_per_sim_s)
        values = list(rates.values())
        ok = min(values) >= REAL_TIME
        mean = sum(values) / len(values)
        print(
            f"{n:>4} {min(values):>7.3f} {mean:>7.3f} {max(values):>7.3f}  {cpu_per_sim_s:>20.3f}"
            f"  {'yes' if ok else 'no'}"
        )
        if cpu_per_sim_s == float("inf"):
            print(f"{n:>4}: the bench itself was starved for the whole window; stopping here")
            costs.pop()
            break
        assert min(values) > 0.0, f"a vehicle of {n} was never heard on the GCS port"
        if ok and best == n // 2:
            best = n
        if mean < GIVE_UP:
            break
        n *= 2
    print(f"largest fleet with every vehicle >= {REAL_TIME}x real time ({what}): {best}")
    cost = statistics.median(costs)  # each fleet size measures the same per-vehicle cost
    print(
        f"CPU cost ({what}): {cost:.4f} core-s per vehicle sim-s (median over the {len(costs)} "
        f"fleet sizes; {cost * 1e6 / 400:.0f} µs per 400 Hz cycle of sim + fcu + worker): "
        f"{1.0 / cost:.1f} vehicles per core in real time (issue 10 target >= 20)"
    )
    return best


def test_vehicles_kept_in_real_time() -> None:
    _sweep(record=False)
    _sweep(record=True)  # printed for comparison: the MCAP recorder's share of the budget
