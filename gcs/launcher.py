"""`quadsitl`: start the whole stack (sim + fcu, recording on) with one command, or a fleet.

The launcher is a supervisor, not a component: it starts `sim` and `fcu` as child processes,
forwards the options each understands, waits until both say they are ready, prints where a
ground station connects, and then watches them. Ctrl-C or SIGTERM stops both cleanly (exit 0);
if either child dies the other is stopped and the launcher exits non-zero naming the culprit.

With ``--restart`` a child that dies is started again instead, with the same arguments, and the
launcher says so (``quadsitl: fcu exited with code -9 at 20:31:07Z; restarting (1)``):

- a restarted sim listens on the port the first one got (also with ``--sim-port 0``), so the fcu,
  which keeps retrying its sim link, reconnects by itself. A new sim is a new world: the vehicle
  stands at home, disarmed, and its clock starts again; the fcu sees sim time go back and reboots
  its core (the GCS sees "Sim link lost", "Sim link restored", then a disarmed vehicle on the
  ground).
- a restarted fcu reloads its parameter file (every PARAM_SET was saved to it) and rejoins the
  sim, whose world kept its state: like an autopilot rebooting in flight, the new fcu starts
  disarmed, so a vehicle that was flying falls. GCSs reconnect to the same ports. A ``--record``
  file is not overwritten: restart k records to ``<stem>-r<k><suffix>`` (the next free k).
- more than ``--max-restarts`` restarts within ``--restart-window`` seconds (wall clock, over all
  children) is a crash loop: the launcher stops everything and exits non-zero.

`quadsitl -n N` starts N such pairs following PX4's multi-vehicle convention (ARCHITECTURE.md).
Instance i (0-based) gets:

- sysid ``--sysid + i`` (default i+1) and sensor-noise seed ``--seed + i``;
- sim port ``--sim-port + i`` (4560+i; with ``--sim-port 0`` each sim picks a free port);
- TCP ``--tcp + 10*i`` (5760+10*i; -1 = off for all);
- the first ``--out`` unchanged for every vehicle (default 127.0.0.1:14550: one GCS sees the
  fleet, each vehicle sending from its own local port) and every further ``--out`` port + i
  (default API 127.0.0.1:14540+i); ``--foxglove`` port + i;
- parameters in ``params-v<i>.parm`` (or ``--params FILE`` with ``-v<i>`` before the suffix);
- one MCAP per vehicle: ``<flights-dir>/<UTC stamp>-v<i>.mcap`` (or ``--record PATH`` with
  ``-v<i>`` before the suffix);
- a home of its own: the sim has no horizontal spawn option, so each vehicle spawns at the origin
  of its own home, and the homes are shifted from ``--home`` (default ArduPilot CMAC) on a square
  grid, ``--spacing`` metres apart (row-major: north by row, east by column), or read from
  ``--spawn-file``: one vehicle a line, either ``north_m,east_m`` (metres from ``--home``) or
  ``lat,lon,alt`` (deg, deg, m AMSL, absolute); blank lines and ``#`` comments are ignored.

With ``-n 1`` (the default) nothing is offset or renamed: the stack is exactly the single vehicle.

CPU placement (``--cpu-pin``, Linux): with ``auto`` (the default) each sim/fcu pair is pinned to
one CPU, pair i to the i-th allowed CPU (round robin). The pair runs in lockstep, one process
waiting while the other computes, so one core holds it; a hand-over on the same core skips the
cross-CPU wake-up, and the caches stay warm. Measured on a 2-core VM, interleaved: 16 -> 20x real
time, sim CPU per cycle 64 -> 52 us and fcu 104 -> 73 us. The fcu's recorder worker moves itself
to the other CPUs ($QUADSITL_RECORDER_CPUS, read by logs.recorder_worker). ``off`` leaves
placement to the scheduler.

The HIL link between a pair (``--sim-link``): ``tcp`` (the fcu connects to the sim's TCP port) or
``unix``: the launcher makes a private temporary directory (mode 0700, removed at exit) and gives
each pair its own Unix-domain socket in it (``sim serve --unix PATH``, ``fcu --sim unix:PATH``),
cheaper per lockstep step than loopback TCP. Either way every sim keeps listening on its TCP
port (4560+i), printed as the place an external autopilot (PX4 SITL) may connect.
"""

from __future__ import annotations

import argparse
import math
import os
import queue
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

from sim.geo import CMAC_HOME, GeoPoint, checked_home, ned_to_geodetic, parse_home

READY_TIMEOUT_S = 120.0  # first start compiles the physics kernel (numba), later ones are quick
READY_TIMEOUT_PER_VEHICLE_S = 15.0  # a fleet starts 2N interpreters on few cores
DEFAULT_OUTS = ("127.0.0.1:14550", "127.0.0.1:14540")
MAX_FLEET = 250  # sysids stay in 1..255 and ports below 65536 with the defaults
_WATCHED = ("sim: airframe ", "sim: listening on tcp:", "fcu: ready")
SIM_LINKS = ("tcp", "unix")
#: The launcher's own sim/fcu link. `--sim-link unix` (a private Unix socket per pair: `sim serve
#: --unix PATH`, `fcu --sim unix:PATH`) works end to end; the default stays "tcp": in the stack
#: benchmark the two measured the same (16.7x vs 16.5x real time, interleaved).
DEFAULT_SIM_LINK = "tcp"
#: Pacing quantum of a fleet's sims (ms of sim time run back to back per wake-up) when
#: --pace-quantum-ms is not given; a single vehicle keeps the sim's own 10 ms. Every wake-up of a
#: pair from sleep costs far more CPU than a lockstep step (cold caches): with 4 vehicles paced at
#: 1x, 10/25/50/100 ms cost 0.094/0.087/0.070/0.062 core-s per vehicle sim-s (bench_fleet's
#: measure, interleaved). 50 ms keeps telemetry bursts and command latency well under what a
#: GCS shows (10 Hz streams) while cutting that cost by a quarter.
FLEET_PACE_QUANTUM_MS = 50.0
STOP_S = 5.0  # a child's time to exit after SIGTERM before it is killed
#: ... and a recording fcu's: beyond the recorder's own 30 s wait for its worker (logs.recorder),
#: so the launcher never cuts a file the fcu is still finishing.
RECORDING_STOP_S = 40.0


@dataclass
class Child:
    """One supervised process and the first line it printed for each watched prefix."""

    name: str
    proc: subprocess.Popen[str]
    seen: dict[str, str] = field(default_factory=dict)
    ended: bool = False  # its output reached end of file (it exited)
    stop_s: float = 5.0  # how long it may take to exit after SIGTERM before it is killed


@dataclass(frozen=True)
class VehiclePlan:
    """Everything that differs between fleet members: ids, ports, files, home (deg, deg, m)."""

    index: int  # 0-based instance number (PX4's -i)
    label: str  # "" for a lone vehicle (names sim, fcu), else the index (sim0, fcu0, ...)
    sysid: int
    seed: int
    sim_port: int
    tcp_port: int  # -1 = no TCP server
    outs: tuple[str, ...]
    params: str | None
    record: str | None  # explicit MCAP path, None = per --flights-dir / --no-record
    home: str | None  # LAT,LON,ALT for the sim's --home, None = the sim's default
    foxglove: str | None
    unix_path: str | None = None  # the pair's private HIL socket (--sim-link unix)

    @property
    def sim_name(self) -> str:
        return f"sim{self.label}"

    @property
    def fcu_name(self) -> str:
        return f"fcu{self.label}"


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="quadsitl",
        description="Start the quadsitl stack: the sim (physics) and the fcu (autopilot), with "
        "MCAP recording, so QGroundControl, MAVProxy or MAVSDK can connect as to ArduCopter SITL.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    p.add_argument(
        "--speed",
        default="1",
        help="sim pacing: 1 = real time, N = N times real time, max = as fast as possible",
    )
    p.add_argument(
        "--pace-quantum-ms",
        type=float,
        default=None,
        metavar="MS",
        help="sim: at paced speeds run each MS of sim time back to back, then sleep (fewer "
        "wake-ups: what lets a fleet keep real time; sim time leads the wall by < MS); "
        f"default: the sim's own 10 ms for one vehicle, {FLEET_PACE_QUANTUM_MS:g} ms for a "
        "fleet (-n > 1); 0 = pace every step",
    )
    p.add_argument(
        "--stop-at",
        type=float,
        default=0.0,
        metavar="S",
        help="sim: pause the world like Gazebo's pause, at an exact sim time S (0 = never); "
        "PARAM_SET SIM_STOP_AT later or 0 resumes",
    )
    p.add_argument("--airframe", default="kisilowski2020", help="airframe preset name or TOML file")
    p.add_argument("--home", default=None, help="home LAT,LON,ALT_AMSL (deg, deg, m)")
    p.add_argument("--seed", type=int, default=0, help="seed for sensor noise and turbulence")
    p.add_argument("--spawn-alt", type=float, default=0.0, help="start this many metres up")
    p.add_argument("--sim-port", type=int, default=4560, help="sim HIL TCP port (0 = any free)")
    p.add_argument(
        "--cpu-pin",
        choices=("auto", "off"),
        default="auto",
        help="auto: pin each sim/fcu pair to one CPU (round robin; Linux), off: let the OS place",
    )
    p.add_argument(
        "--sim-link",
        choices=SIM_LINKS,
        default=DEFAULT_SIM_LINK,
        help="the HIL link of each sim/fcu pair: loopback TCP, or a private Unix socket (the sim "
        "keeps its TCP port for external autopilots either way)",
    )
    p.add_argument(
        "--out",
        action="append",
        default=None,
        metavar="HOST:PORT",
        help="UDP outputs of the fcu (repeatable; default 127.0.0.1:14550 and 127.0.0.1:14540)",
    )
    p.add_argument("--tcp", type=int, default=5760, help="fcu TCP server port (-1 = off)")
    p.add_argument("--sysid", type=int, default=1, help="MAVLink system id of the vehicle")
    p.add_argument(
        "--frame",
        choices=["X", "+"],
        default=None,
        help="autopilot motor layout (default: the airframe's, as the sim reports it)",
    )
    p.add_argument("--params", default=None, help="parameter file the fcu loads and saves")
    rec = p.add_mutually_exclusive_group()
    rec.add_argument("--record", default=None, metavar="PATH", help="MCAP file to record to")
    rec.add_argument("--no-record", action="store_true", help="do not record")
    p.add_argument("--force", action="store_true", help="overwrite an existing --record file")
    p.add_argument(
        "--flights-dir", default="flights", help="folder for recordings named by start time"
    )
    p.add_argument(
        "--foxglove",
        nargs="?",
        const="127.0.0.1:8765",
        default=None,
        metavar="HOST:PORT",
        help="serve the flight live to Foxglove (3D + map) over WebSocket",
    )
    p.add_argument("--quiet", action="store_true", help="do not echo the children's output")
    sup = p.add_argument_group("supervision")
    sup.add_argument(
        "--restart",
        action="store_true",
        help="restart a child that dies (same arguments, same ports) instead of stopping the stack",
    )
    sup.add_argument(
        "--max-restarts",
        type=int,
        default=3,
        metavar="N",
        help="with --restart: give up (exit non-zero) after N restarts within --restart-window",
    )
    sup.add_argument(
        "--restart-window",
        type=float,
        default=60.0,
        metavar="S",
        help="with --restart: the wall-clock window (s) in which --max-restarts counts",
    )
    fleet = p.add_argument_group("fleet (PX4 multi-vehicle convention)")
    fleet.add_argument(
        "-n",
        "--count",
        type=int,
        default=1,
        metavar="N",
        help="start N vehicles: instance i gets sysid+i, sim port+i, TCP+10*i, API out port+i, "
        "and all share the first --out (the GCS port)",
    )
    fleet.add_argument(
        "--spacing",
        type=float,
        default=5.0,
        metavar="M",
        help="distance between the homes of a fleet on a square grid (m)",
    )
    fleet.add_argument(
        "--spawn-file",
        default=None,
        metavar="FILE",
        help="homes of a fleet, one vehicle a line: NORTH_M,EAST_M from --home, or LAT,LON,ALT",
    )
    return p


def _validate(args: argparse.Namespace, parser: argparse.ArgumentParser) -> None:
    if args.speed != "max":
        try:
            if float(args.speed) <= 0:
                raise ValueError
        except ValueError:
            parser.error(f"--speed must be a positive number or 'max', not {args.speed!r}")
    if args.home is not None:
        parts = args.home.split(",")
        try:
            lat, lon, _alt = (float(x) for x in parts)
        except ValueError:
            parser.error(f"--home must be LAT,LON,ALT, not {args.home!r}")
        if not (-90 <= lat <= 90 and -180 <= lon <= 180):
            parser.error(f"--home latitude/longitude out of range: {args.home!r}")
    if args.pace_quantum_ms is not None and not (
        math.isfinite(args.pace_quantum_ms) and 0.0 <= args.pace_quantum_ms <= 1000.0
    ):
        parser.error(f"--pace-quantum-ms must be 0..1000 ms, not {args.pace_quantum_ms!r}")
    if not (math.isfinite(args.stop_at) and args.stop_at >= 0.0):
        parser.error(f"--stop-at must be a time >= 0 s, not {args.stop_at!r}")
    for out in args.out or []:
        host, _, port = out.rpartition(":")
        if not host or not port.isdigit():
            parser.error(f"--out must be HOST:PORT, not {out!r}")
    if not 1 <= args.count <= MAX_FLEET:
        parser.error(f"-n must be a vehicle count in 1..{MAX_FLEET}, not {args.count}")
    if not (math.isfinite(args.spacing) and args.spacing > 0.0):
        parser.error(f"--spacing must be a distance > 0 m, not {args.spacing!r}")
    if args.max_restarts < 0:
        parser.error(f"--max-restarts must be a count >= 0, not {args.max_restarts}")
    if not (math.isfinite(args.restart_window) and args.restart_window > 0.0):
        parser.error(f"--restart-window must be a time > 0 s, not {args.restart_window!r}")
    if args.count > 1 and args.foxglove is not None:
        host, _, port = args.foxglove.rpartition(":")
        if not host or not port.isdigit():
            parser.error(f"--foxglove must be HOST:PORT, not {args.foxglove!r}")


def _with_port(host_port: str, offset: int) -> str:
    host, _, port = host_port.rpartition(":")
    return f"{host}:{int(port) + offset}"


def _with_suffix(path: str, index: int) -> str:
    """'flights/run.mcap', 2 -> 'flights/run-v2.mcap': the per-vehicle file of a fleet."""
    p = Path(path)
    return str(p.with_name(f"{p.stem}-v{index}{p.suffix}"))


def read_spawn_file(text: str, base: GeoPoint) -> list[GeoPoint]:
    """Homes from a spawn file: `north_m,east_m` (from `base`) or `lat,lon,alt` per line.

    Blank lines and `#` comments are skipped. Offsets go through the sim's exact WGS-84 tangent
    frame and keep `base`'s altitude, so every vehicle stands on the same flat ground level.
    Raises ValueError naming the line on anything else.
    """
    homes: list[GeoPoint] = []
    for number, raw in enumerate(text.splitlines(), start=1):
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        parts = [x.strip() for x in line.split(",")]
        try:
            values = [float(x) for x in parts]
        except ValueError:
            raise ValueError(f"spawn file line {number}: not numbers: {raw.strip()!r}") from None
        if not all(math.isfinite(v) for v in values):
            raise ValueError(f"spawn file line {number}: not finite: {raw.strip()!r}")
        if len(values) == 2:
            homes.append(_offset_home(base, values[0], values[1]))
        elif len(values) == 3:
            try:
                homes.append(checked_home(GeoPoint(*values)))
            except ValueError as exc:
                raise ValueError(f"spawn file line {number}: {exc}") from None
        else:
            raise ValueError(
                f"spawn file line {number}: want NORTH_M,EAST_M or LAT,LON,ALT, got {raw.strip()!r}"
            )
    return homes


def _offset_home(base: GeoPoint, north_m: float, east_m: float) -> GeoPoint:
    point = ned_to_geodetic(np.array([north_m, east_m, 0.0]), base)
    return GeoPoint(point.lat_deg, point.lon_deg, base.alt_amsl_m)


def grid_homes(base: GeoPoint, count: int, spacing_m: float) -> list[GeoPoint]:
    """`count` homes on a square grid `spacing_m` apart, row-major: north by row, east by column."""
    columns = math.ceil(math.sqrt(count))
    return [
        _offset_home(base, (i // columns) * spacing_m, (i % columns) * spacing_m)
        for i in range(count)
    ]


def _home_text(point: GeoPoint) -> str:
    return f"{point.lat_deg:.9f},{point.lon_deg:.9f},{point.alt_amsl_m:.3f}"


def _fleet_record_paths(args: argparse.Namespace, count: int) -> list[str]:
    """One MCAP per vehicle: --record with -v<i>, or <flights-dir>/<UTC stamp>[-k]-v<i>.mcap."""
    if args.record:
        return [_with_suffix(args.record, i) for i in range(count)]
    folder = Path(args.flights_dir)
    stamp = datetime.now(UTC).strftime("%Y-%m-%dT%H-%M-%SZ")
    k = 0
    while True:  # a second fleet started in the same second gets -1, -2, ...
        base = stamp if k == 0 else f"{stamp}-{k}"
        paths = [folder / f"{base}-v{i}.mcap" for i in range(count)]
        if not any(p.exists() for p in paths):
            return [str(p) for p in paths]
        k += 1


def plan_fleet(args: argparse.Namespace) -> list[VehiclePlan]:
    """The per-vehicle ids, ports, files and homes for validated launcher `args`.

    Pure apart from reading --spawn-file and looking at --flights-dir for free names. Raises
    ValueError (a message for the user) when the fleet does not fit: ids or ports out of range,
    a spawn file with too few lines.
    """
    n = args.count
    outs = tuple(args.out or DEFAULT_OUTS)
    if n == 1 and args.spawn_file is None:
        return [
            VehiclePlan(
                index=0, label="", sysid=args.sysid, seed=args.seed, sim_port=args.sim_port,
                tcp_port=args.tcp, outs=outs, params=args.params, record=args.record,
                home=args.home, foxglove=args.foxglove,
            )
        ]  # fmt: skip
    base = parse_home(args.home) if args.home else GeoPoint(*CMAC_HOME)
    if args.spawn_file is not None:
        try:
            text = Path(args.spawn_file).read_text()
        except OSError as exc:
            raise ValueError(f"cannot read --spawn-file: {exc}") from None
        homes = read_spawn_file(text, base)
        if len(homes) < n:
            raise ValueError(
                f"--spawn-file {args.spawn_file} has {len(homes)} positions for {n} vehicles"
            )
    else:
        homes = grid_homes(base, n, args.spacing)
    if not (args.sysid >= 1 and args.sysid + n - 1 <= 255):
        raise ValueError(f"sysids {args.sysid}..{args.sysid + n - 1} do not fit in 1..255")
    ports = [args.sim_port + n - 1 if args.sim_port else 0, args.tcp + 10 * (n - 1)]
    ports += [int(o.rpartition(":")[2]) + n - 1 for o in outs[1:]]
    if max(ports) > 65535:
        raise ValueError(f"{n} vehicles need ports up to {max(ports)}, beyond 65535")
    if n == 1:
        label = [""]
        records = [args.record] if args.record else [None]
    else:
        label = [str(i) for i in range(n)]
        records = [None] * n if args.no_record else _fleet_record_paths(args, n)
    plans = []
    for i in range(n):
        fleet = n > 1
        plans.append(
            VehiclePlan(
                index=i,
                label=label[i],
                sysid=args.sysid + i,
                seed=args.seed + i,
                sim_port=args.sim_port + i if args.sim_port else 0,
                tcp_port=args.tcp + 10 * i if args.tcp >= 0 else -1,
                outs=(outs[0], *(_with_port(o, i) for o in outs[1:])),
                params=(_with_suffix(args.params or "params.parm", i) if fleet else args.params),
                record=records[i],
                home=_home_text(homes[i]),
                foxglove=_with_port(args.foxglove, i) if args.foxglove and fleet else args.foxglove,
            )
        )
    return plans


class RestartBudget:
    """At most `max_restarts` restarts within any `window_s` of wall time (a crash-loop guard).

    Pure: the caller passes the (monotonic) time, so the rule is testable without sleeping.
    """

    def __init__(self, max_restarts: int, window_s: float) -> None:
        if max_restarts < 0 or not (math.isfinite(window_s) and window_s > 0.0):
            raise ValueError(f"bad restart budget: {max_restarts} in {window_s!r} s")
        self.max_restarts = max_restarts
        self.window_s = window_s
        self.times_s: list[float] = []  # of the restarts granted, within the window
        self.total = 0  # restarts granted since start

    def allow(self, now_s: float) -> bool:
        """True (and counted) if one more restart at `now_s` stays within the budget."""
        self.times_s = [t for t in self.times_s if now_s - t < self.window_s]
        if len(self.times_s) >= self.max_restarts:
            return False
        self.times_s.append(now_s)
        self.total += 1
        return True


def _restart_record(path: str | None, k: int) -> str | None:
    """'flights/run.mcap', 2 -> 'flights/run-r2.mcap': restart k never overwrites a recording."""
    if path is None or k == 0:
        return path
    p = Path(path)
    return str(p.with_name(f"{p.stem}-r{k}{p.suffix}"))


def _free_restart_record(path: str | None, k: int) -> str | None:
    """The first `_restart_record(path, j)`, j >= k, that does not exist yet (none is overwritten,
    and the fcu, which refuses an existing file without --force, starts)."""
    while (name := _restart_record(path, k)) is not None and k > 0 and Path(name).exists():
        k += 1
    return name


def _exit_text(name: str, rc: int) -> str:
    """'fcu exited with code -9 at 20:31:07Z' (wall clock UTC: when a user should look)."""
    return f"{name} exited with code {rc} at {datetime.now(UTC).strftime('%H:%M:%SZ')}"


def _frame_from_banner(banner: str) -> str:
    """'kisilowski2020 (frame +), 400 Hz ...' -> '+'; X when the sim does not say."""
    marker = "(frame "
    i = banner.find(marker)
    if i < 0:
        return "X"
    frame = banner[i + len(marker) :].split(")", 1)[0].strip()
    return "+" if frame == "+" else "X"


def _reader(child: Child, lines: queue.Queue[tuple[str, str | None]], echo: bool) -> None:
    assert child.proc.stdout is not None
    for line in child.proc.stdout:
        line = line.rstrip("\n")
        if echo:
            print(f"[{child.name}] {line}", flush=True)
        for prefix in _WATCHED:
            if line.startswith(prefix) and prefix not in child.seen:
                child.seen[prefix] = line[len(prefix) :].strip()
        lines.put((child.name, line))
    child.ended = True
    lines.put((child.name, None))


def _stop(children: list[Child]) -> None:
    """SIGTERM every child, then kill whichever is still running after its `stop_s`.

    A recording fcu gets `RECORDING_STOP_S`: on SIGTERM it hands the recorder worker everything
    still queued and waits for the MCAP footer. On a loaded machine that queue can hold several
    seconds of flight, and a kill at 5 s cut the file short (seen by the determinism e2e test).
    """
    for c in children:
        if c.proc.poll() is None:
            c.proc.send_signal(signal.SIGTERM)
    start = time.monotonic()
    told = False
    for c in sorted(children, key=lambda c: c.stop_s):
        deadline = start + c.stop_s
        try:
            c.proc.wait(max(0.1, min(deadline, start + 2.0) - time.monotonic()))
        except subprocess.TimeoutExpired:
            if not told and c.stop_s > 2.0:
                told = True
                print(
                    f"quadsitl: waiting up to {c.stop_s:g} s for {c.name} to finish writing",
                    file=sys.stderr,
                    flush=True,
                )
            try:
                c.proc.wait(max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                c.proc.kill()
                c.proc.wait()


def pair_cpus(n_pairs: int, allowed: set[int] | None) -> list[int | None]:
    """The CPU each sim/fcu pair is pinned to (round robin over `allowed`); all None when the
    platform cannot pin (`allowed` None) or only one CPU is allowed (nothing to choose)."""
    if not allowed or len(allowed) < 2:
        return [None] * n_pairs
    cpus = sorted(allowed)
    return [cpus[i % len(cpus)] for i in range(n_pairs)]


def allowed_cpus() -> set[int] | None:
    """The CPUs this process may run on (Linux), None where affinity is not supported."""
    getter = getattr(os, "sched_getaffinity", None)
    return set(getter(0)) if getter is not None else None


def pin_process(pid: int, cpu: int | None) -> None:
    """Pin `pid` to `cpu` (None: leave it); a process that already ended is not an error."""
    if cpu is None:
        return
    try:
        os.sched_setaffinity(pid, {cpu})
    except (ProcessLookupError, OSError):
        pass


def with_unix_paths(plans: list[VehiclePlan], folder: str) -> list[VehiclePlan]:
    """The plans with one HIL socket each in `folder`: sim.sock, or sim<i>.sock in a fleet."""
    return [replace(p, unix_path=os.path.join(folder, f"{p.sim_name}.sock")) for p in plans]


def _sim_cmd(args: argparse.Namespace, plan: VehiclePlan) -> list[str]:
    cmd = [
        sys.executable, "-m", "sim", "serve",
        "--port", str(plan.sim_port),
        "--speed", args.speed,
        "--airframe", args.airframe,
        "--seed", str(plan.seed),
        "--spawn-alt", str(args.spawn_alt),
    ]  # fmt: skip
    if plan.home:
        cmd += [f"--home={plan.home}"]  # '=': a southern latitude starts with '-'
    if args.stop_at > 0.0:
        cmd += ["--stop-at", repr(args.stop_at)]
    quantum_ms = args.pace_quantum_ms
    if quantum_ms is None and args.count > 1:
        quantum_ms = FLEET_PACE_QUANTUM_MS
    if quantum_ms is not None:
        cmd += ["--pace-quantum-ms", repr(quantum_ms)]
    if plan.unix_path:
        cmd += ["--unix", plan.unix_path]
    return cmd


def _fcu_cmd(args: argparse.Namespace, plan: VehiclePlan, sim_port: str, frame: str) -> list[str]:
    sim = f"unix:{plan.unix_path}" if plan.unix_path else f"tcp:127.0.0.1:{sim_port}"
    cmd = [sys.executable, "-m", "fcu", "--sim", sim]
    cmd += ["--sysid", str(plan.sysid), "--frame", frame]
    for out in plan.outs:
        cmd += ["--out", out]
    cmd += ["--tcp", str(plan.tcp_port)]
    if plan.params:
        cmd += ["--params", plan.params]
    if args.no_record:
        cmd += ["--no-record"]
    elif plan.record:
        cmd += ["--record", plan.record] + (["--force"] if args.force else [])
    else:
        cmd += ["--flights-dir", args.flights_dir]
    if plan.foxglove:
        cmd += ["--foxglove", plan.foxglove]
    return cmd


def _print_single(plan: VehiclePlan, ready: str, sim_port: str) -> None:
    outs = plan.outs
    print("quadsitl: stack is up", flush=True)
    print(f"  QGroundControl / MAVProxy: udp {outs[0]}  (mavproxy.py --master=udp:{outs[0]})")
    if len(outs) > 1:
        print(f"  MAVSDK / API:              udp://:{outs[1].rsplit(':', 1)[1]}")
    if plan.tcp_port >= 0:
        print(f"  TCP (Mission Planner):     tcp:127.0.0.1:{plan.tcp_port}")
    link = f"; our fcu on unix:{plan.unix_path}" if plan.unix_path else ""
    print(f"  Sim HIL (external autopilot, PX4 simulator_mavlink): tcp:127.0.0.1:{sim_port}{link}")
    if ready:
        print(f"  {ready}")
    if plan.foxglove:
        print(f"  Foxglove (live 3D/map):    ws://{plan.foxglove}  (Open connection > Foxglove WS)")
    print("  Ctrl-C stops both processes.", flush=True)


def _print_fleet(plans: list[VehiclePlan], sim_ports: list[str], records: list[str]) -> None:
    gcs = plans[0].outs[0]
    print(f"quadsitl: stack is up: a fleet of {len(plans)} vehicles", flush=True)
    print(f"  QGroundControl / MAVProxy (whole fleet): udp {gcs}  (mavproxy.py --master=udp:{gcs})")
    head = f"  {'i':>3} {'sysid':>5} {'sim':>6} {'API udp':>12} {'TCP':>6}  {'home':<36}"
    print(head + " recording")
    for plan, sim_port, record in zip(plans, sim_ports, records, strict=True):
        api = f"udp://:{plan.outs[1].rsplit(':', 1)[1]}" if len(plan.outs) > 1 else "-"
        tcp = str(plan.tcp_port) if plan.tcp_port >= 0 else "off"
        print(
            f"  {plan.index:>3} {plan.sysid:>5} {sim_port:>6} {api:>12} {tcp:>6}  "
            f"{plan.home or '':<36} {record}"
        )
    if plans[0].foxglove:
        print(f"  Foxglove (live 3D/map): ws://{plans[0].foxglove} .. port + {len(plans) - 1}")
    print(f"  Ctrl-C stops all {2 * len(plans)} processes.", flush=True)


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    _validate(args, parser)
    try:
        plans = plan_fleet(args)
    except ValueError as exc:
        parser.error(str(exc))
    private_dir = None
    if args.sim_link == "unix":  # one HIL socket per pair, in a directory only we can enter
        private_dir = tempfile.mkdtemp(prefix="quadsitl-hil-")
        plans = with_unix_paths(plans, private_dir)
    try:
        return _supervise(args, parser, plans)
    finally:
        if private_dir is not None:
            shutil.rmtree(private_dir, ignore_errors=True)


def _supervise(
    args: argparse.Namespace, parser: argparse.ArgumentParser, plans: list[VehiclePlan]
) -> int:
    """Start every pair, print where to connect, and watch the children until the end."""
    fleet = len(plans) > 1
    if not args.force:
        for plan in plans:
            if plan.record and Path(plan.record).exists():
                parser.error(f"--record: {plan.record} exists; use --force to overwrite it")
    timeout_s = READY_TIMEOUT_S + READY_TIMEOUT_PER_VEHICLE_S * (len(plans) - 1)

    env = dict(os.environ, PYTHONUNBUFFERED="1")
    lines: queue.Queue[tuple[str, str | None]] = queue.Queue()
    children: list[Child] = []
    stopping = threading.Event()

    def on_signal(signum: int, _frame: object) -> None:
        stopping.set()
        lines.put(("launcher", None))

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)

    allowed = allowed_cpus() if args.cpu_pin == "auto" else None
    cpus = pair_cpus(len(plans), allowed)
    cpu_of: dict[str, int | None] = {}
    env_of: dict[str, dict[str, str]] = {}
    for plan, cpu in zip(plans, cpus, strict=True):
        cpu_of[plan.sim_name] = cpu_of[plan.fcu_name] = cpu
        if cpu is not None and allowed:  # the fcu's recorder worker: off the pair's CPU
            others = ",".join(str(c) for c in sorted(allowed - {cpu}))
            env_of[plan.fcu_name] = dict(env, QUADSITL_RECORDER_CPUS=others)

    # A recording fcu may take longer to stop: it finishes its MCAP file first (see _stop).
    stop_s_of = {} if args.no_record else {p.fcu_name: RECORDING_STOP_S for p in plans}

    def spawn(name: str, cmd: list[str]) -> Child:
        proc = subprocess.Popen(
            cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
            env=env_of.get(name, env), bufsize=1,
        )  # fmt: skip
        pin_process(proc.pid, cpu_of.get(name))  # before the interpreter is up: inherited by all
        child = Child(name, proc, stop_s=stop_s_of.get(name, STOP_S))
        children.append(child)
        threading.Thread(target=_reader, args=(child, lines, not args.quiet), daemon=True).start()
        return child

    def wait_for(child: Child, prefix: str, deadline: float) -> str | None:
        """The rest of `child`'s first line starting with `prefix`; None if it died or timed out."""
        while time.monotonic() < deadline and not stopping.is_set():
            if prefix in child.seen:
                return child.seen[prefix]
            if child.ended:
                return None
            try:
                lines.get(timeout=0.2)  # any line wakes us up; the reader fills child.seen
            except queue.Empty:
                continue
        return child.seen.get(prefix)

    def give_up(what: str) -> int:
        _stop(children)
        if stopping.is_set():
            return 0
        print(f"quadsitl: {what} did not start (see its output above)", file=sys.stderr)
        return 1

    # All sims first (they start in parallel), then all autopilots.
    sims = [spawn(plan.sim_name, _sim_cmd(args, plan)) for plan in plans]
    deadline = time.monotonic() + timeout_s
    frames, sim_ports = [], []
    for sim in sims:
        banner = wait_for(sim, "sim: airframe ", deadline)
        where = wait_for(sim, "sim: listening on tcp:", deadline) if banner is not None else None
        if where is None:
            return give_up(f"the sim {sim.name}" if fleet else "the sim")
        sim_ports.append(where.rsplit(":", 1)[1])
        # The autopilot's mixer must match the airframe's motor layout (the paper's preset is "+").
        frames.append(args.frame or _frame_from_banner(banner or ""))

    fcus = [
        spawn(plan.fcu_name, _fcu_cmd(args, plan, port, frame))
        for plan, port, frame in zip(plans, sim_ports, frames, strict=True)
    ]
    deadline = time.monotonic() + timeout_s
    readies = []
    for fcu in fcus:
        ready = wait_for(fcu, "fcu: ready", deadline)
        if ready is None:
            return give_up(f"the fcu {fcu.name}" if fleet else "the fcu")
        readies.append(ready)

    if fleet:
        records = [r.split("recording:", 1)[-1].strip() for r in readies]
        _print_fleet(plans, sim_ports, records)
    else:
        _print_single(plans[0], readies[0], sim_ports[0])

    # Supervise: any child ending ends the stack, unless --restart starts it again.
    respawn: dict[str, Callable[[int], list[str]]] = {}
    for plan, port, frame in zip(plans, sim_ports, frames, strict=True):
        fixed = replace(plan, sim_port=int(port))  # a restarted sim keeps the port it got
        respawn[plan.sim_name] = lambda _k, fixed=fixed: _sim_cmd(args, fixed)
        respawn[plan.fcu_name] = lambda k, plan=plan, port=port, frame=frame: _fcu_cmd(
            args, replace(plan, record=_free_restart_record(plan.record, k)), port, frame
        )
    budget = RestartBudget(args.max_restarts, args.restart_window)
    restarts: dict[str, int] = {}
    while not stopping.is_set():
        for c in list(children):
            rc = c.proc.poll()
            if rc is None:
                continue
            if stopping.is_set():
                break  # Ctrl-C reached the children too: a stop, not a death to restart
            if args.restart and budget.allow(time.monotonic()):
                k = restarts[c.name] = restarts.get(c.name, 0) + 1
                children.remove(c)
                new = spawn(c.name, respawn[c.name](k))
                print(
                    f"quadsitl: {_exit_text(c.name, rc)}; restarting ({budget.total}), "
                    f"pid {new.proc.pid}",
                    file=sys.stderr,
                    flush=True,
                )
                continue
            others = [o for o in children if o is not c]
            _stop(others)
            why = (
                f"; restart limit reached ({budget.max_restarts} in {budget.window_s:g} s), "
                "giving up"
                if args.restart
                else ""
            )
            died = _exit_text(c.name, rc) if args.restart else f"{c.name} exited with code {rc}"
            print(
                f"quadsitl: {died}{why}; stopped " + ", ".join(o.name for o in others),
                file=sys.stderr,
                flush=True,
            )
            return rc if rc != 0 else 1
        try:
            lines.get(timeout=0.5)
        except queue.Empty:
            pass
    _stop(children)
    print("quadsitl: stopped", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
