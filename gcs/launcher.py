"""`quadsitl`: start the whole stack (sim + fcu, recording on) with one command.

The launcher is a supervisor, not a component: it starts `sim` and `fcu` as child processes,
forwards the options each understands, waits until both say they are ready, prints where a
ground station connects, and then watches them. Ctrl-C or SIGTERM stops both cleanly (exit 0);
if either child dies the other is stopped and the launcher exits non-zero naming the culprit.
"""

from __future__ import annotations

import argparse
import math
import os
import queue
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass

READY_TIMEOUT_S = 120.0  # first start compiles the physics kernel (numba), later ones are quick


@dataclass
class Child:
    name: str
    proc: subprocess.Popen[str]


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
    if not (math.isfinite(args.stop_at) and args.stop_at >= 0.0):
        parser.error(f"--stop-at must be a time >= 0 s, not {args.stop_at!r}")
    for out in args.out or []:
        host, _, port = out.rpartition(":")
        if not host or not port.isdigit():
            parser.error(f"--out must be HOST:PORT, not {out!r}")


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
        lines.put((child.name, line))
    lines.put((child.name, None))


def _stop(children: list[Child], timeout_s: float = 5.0) -> None:
    for c in children:
        if c.proc.poll() is None:
            c.proc.send_signal(signal.SIGTERM)
    deadline = time.monotonic() + timeout_s
    for c in children:
        try:
            c.proc.wait(max(0.1, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            c.proc.kill()
            c.proc.wait()


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    _validate(args, parser)

    py = sys.executable
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    sim_cmd = [
        py, "-m", "sim", "serve",
        "--port", str(args.sim_port),
        "--speed", args.speed,
        "--airframe", args.airframe,
        "--seed", str(args.seed),
        "--spawn-alt", str(args.spawn_alt),
    ]  # fmt: skip
    if args.home:
        sim_cmd += ["--home", args.home]
    if args.stop_at > 0.0:
        sim_cmd += ["--stop-at", repr(args.stop_at)]

    lines: queue.Queue[tuple[str, str | None]] = queue.Queue()
    children: list[Child] = []
    stopping = threading.Event()

    def on_signal(signum: int, _frame: object) -> None:
        stopping.set()
        lines.put(("launcher", None))

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)

    def spawn(name: str, cmd: list[str]) -> Child:
        proc = subprocess.Popen(
            cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env, bufsize=1
        )
        child = Child(name, proc)
        children.append(child)
        threading.Thread(target=_reader, args=(child, lines, not args.quiet), daemon=True).start()
        return child

    def wait_for(name: str, prefix: str) -> str | None:
        deadline = time.monotonic() + READY_TIMEOUT_S
        while time.monotonic() < deadline and not stopping.is_set():
            try:
                who, line = lines.get(timeout=0.5)
            except queue.Empty:
                continue
            if line is None:
                if who == name or who == "launcher":
                    return None
                continue
            if who == name and line.startswith(prefix):
                return line[len(prefix) :].strip()
        return None

    spawn("sim", sim_cmd)
    banner = wait_for("sim", "sim: airframe ")
    where = wait_for("sim", "sim: listening on tcp:") if banner is not None else None
    if where is None:
        _stop(children)
        if stopping.is_set():
            return 0
        print("quadsitl: the sim did not start (see its output above)", file=sys.stderr)
        return 1
    sim_port = where.rsplit(":", 1)[1]

    # The autopilot's mixer must match the airframe's motor layout (the paper's preset is "+").
    frame = args.frame or _frame_from_banner(banner or "")
    fcu_cmd = [py, "-m", "fcu", "--sim", f"tcp:127.0.0.1:{sim_port}", "--sysid", str(args.sysid)]
    fcu_cmd += ["--frame", frame]
    for out in args.out or ["127.0.0.1:14550", "127.0.0.1:14540"]:
        fcu_cmd += ["--out", out]
    fcu_cmd += ["--tcp", str(args.tcp)]
    if args.params:
        fcu_cmd += ["--params", args.params]
    if args.no_record:
        fcu_cmd += ["--no-record"]
    elif args.record:
        fcu_cmd += ["--record", args.record]
    else:
        fcu_cmd += ["--flights-dir", args.flights_dir]
    if args.foxglove:
        fcu_cmd += ["--foxglove", args.foxglove]
    spawn("fcu", fcu_cmd)
    ready = wait_for("fcu", "fcu: ready")
    if ready is None:
        _stop(children)
        if stopping.is_set():
            return 0
        print("quadsitl: the fcu did not start (see its output above)", file=sys.stderr)
        return 1

    outs = args.out or ["127.0.0.1:14550", "127.0.0.1:14540"]
    print("quadsitl: stack is up", flush=True)
    print(f"  QGroundControl / MAVProxy: udp {outs[0]}  (mavproxy.py --master=udp:{outs[0]})")
    if len(outs) > 1:
        print(f"  MAVSDK / API:              udp://:{outs[1].rsplit(':', 1)[1]}")
    if args.tcp >= 0:
        print(f"  TCP (Mission Planner):     tcp:127.0.0.1:{args.tcp}")
    if ready:
        print(f"  {ready}")
    if args.foxglove:
        print(f"  Foxglove (live 3D/map):    ws://{args.foxglove}  (Open connection > Foxglove WS)")
    print("  Ctrl-C stops both processes.", flush=True)

    # Supervise: any child ending ends the stack.
    while not stopping.is_set():
        for c in children:
            rc = c.proc.poll()
            if rc is not None:
                others = [o for o in children if o is not c]
                _stop(others)
                print(
                    f"quadsitl: {c.name} exited with code {rc}; stopped "
                    + ", ".join(o.name for o in others),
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
