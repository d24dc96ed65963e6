"""`fcu`: the autopilot process. Connects to the sim's HIL server and serves GCS links.

    fcu --sim tcp:127.0.0.1:4560 --out 127.0.0.1:14550 --out 127.0.0.1:14540 --tcp 5760
    fcu --sim unix:/tmp/quadsitl-sim.sock ...   (our own sim's Unix-domain socket: same bytes)

Prints `fcu: ready ...` on stdout once the first sensor frame from the sim was answered, so a
launcher or a test can wait for it. SIGINT/SIGTERM stop it cleanly (exit 0); parameters are saved
atomically whenever one changes.
"""

from __future__ import annotations

import argparse
import signal
import sys
from pathlib import Path

from fcu.app import FcuConfig, build_fcu


def _host_port(text: str, what: str, parser: argparse.ArgumentParser) -> tuple[str, int]:
    value = text
    for prefix in ("tcp:", "udp:", "udpout:"):
        if value.startswith(prefix):
            value = value[len(prefix) :]
    host, _, port = value.rpartition(":")
    if not host or not port.isdigit() or not 0 <= int(port) <= 65535:
        parser.error(f"{what} must be HOST:PORT, not {text!r}")
    return host, int(port)


def _sim_address(text: str, parser: argparse.ArgumentParser) -> tuple[str, int] | str:
    """--sim: tcp:HOST:PORT (or HOST:PORT) -> (host, port); unix:PATH -> the socket path."""
    if text.startswith("unix:"):
        path = text[len("unix:") :]
        if not path:
            parser.error(f"--sim unix: needs a socket path, not {text!r}")
        return path
    return _host_port(text, "--sim", parser)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="fcu",
        description="quadsitl autopilot: ArduCopter-compatible flight controller that flies the "
        "quadsitl sim (or any PX4 simulator_mavlink simulator) in lockstep.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    p.add_argument(
        "--sim",
        default="tcp:127.0.0.1:4560",
        help="the simulator's HIL server: tcp:HOST:PORT, or unix:PATH (a Unix-domain stream "
        "socket, as `sim serve --unix PATH` listens on; cheaper per step than loopback TCP)",
    )
    p.add_argument(
        "--out",
        action="append",
        default=None,
        metavar="HOST:PORT",
        help="UDP output to a GCS (repeatable; default 127.0.0.1:14550 and 127.0.0.1:14540)",
    )
    p.add_argument("--tcp", type=int, default=5760, help="TCP server port for GCSs, -1 = none")
    p.add_argument("--bind", default="127.0.0.1", help="local address for the GCS links")
    p.add_argument("--sysid", type=int, default=1, help="MAVLink system id (SYSID_THISMAV)")
    p.add_argument("--frame", choices=["X", "+"], default="X", help="motor layout")
    p.add_argument(
        "--params",
        default="params.parm",
        help="parameter file (ArduPilot .parm, or .json), loaded at start and saved on change",
    )
    p.add_argument(
        "--preset", default=None, help="apply a parameter preset at start (e.g. kisilowski2020)"
    )
    rec = p.add_mutually_exclusive_group()
    rec.add_argument("--record", default=None, metavar="PATH", help="record this run to PATH")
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
        help="serve the 3D/map channels live to Foxglove over WebSocket (default 127.0.0.1:8765)",
    )
    return p


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not 1 <= args.sysid <= 255:
        parser.error("--sysid must be 1..255")
    if args.tcp < -1 or args.tcp > 65535:
        parser.error("--tcp must be a port number or -1")
    if args.record and not args.no_record and not args.force and Path(args.record).exists():
        parser.error(f"--record: {args.record} exists; use --force to overwrite it")
    sim = _sim_address(args.sim, parser)
    outs = [_host_port(o, "--out", parser) for o in (args.out or [])] or None
    cfg = FcuConfig(
        sim=sim,
        tcp_port=None if args.tcp == -1 else args.tcp,
        bind_host=args.bind,
        sysid=args.sysid,
        frame=args.frame,
        params_path=Path(args.params) if args.params else None,
        preset=args.preset,
        record_path=None if args.no_record or not args.record else Path(args.record),
        flights_dir=None if args.no_record or args.record else Path(args.flights_dir),
        foxglove=_host_port(args.foxglove, "--foxglove", parser) if args.foxglove else None,
    )
    if outs is not None:
        cfg.outs = outs

    stop = {"now": False}

    def on_signal(_signum, _frame) -> None:
        stop["now"] = True

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)

    try:
        runtime, recorder = None, None

        def on_ready() -> None:
            where = recorder.path if recorder is not None else "off"
            print(f"fcu: ready sysid {cfg.sysid}, recording: {where}", flush=True)

        runtime, recorder = build_fcu(cfg, on_ready=on_ready)
    except OSError as exc:
        print(f"fcu: cannot open a link: {exc}", file=sys.stderr)
        return 1
    except ValueError as exc:  # includes logs.live.LiveViewError (port taken, ...)
        print(f"fcu: {exc}", file=sys.stderr)
        return 2
    links = ", ".join(
        f"{link.name}={getattr(link, 'target', None) or link.local_address}"
        for link in runtime.gcs.links
    )
    print(f"fcu: GCS links {links}; waiting for sim at {runtime.hil.describe()}", flush=True)
    try:
        runtime.run(lambda: stop["now"])
    finally:
        runtime.hil.close()
        for link in runtime.gcs.links:
            link.close()
        if recorder is not None:
            try:
                recorder.close()
            except Exception as exc:  # a failed recording is reported, never a traceback
                print(f"fcu: recording failed: {exc}", file=sys.stderr)
        tap = runtime.protocols.get("recording")
        if tap is not None and tap.errors:
            print(f"fcu: {tap.errors} recording errors, last: {tap.last_error}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
