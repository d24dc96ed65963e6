"""`gcs log info|convert|recover`, `gcs replay`, `gcs plot`: the logs package on the command line.

`register(subparsers)` adds the commands; each sets `func(args) -> int` (exit code). Problems a
user can cause (missing file, not MCAP, bad target) print one line on stderr and return 1.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from logs.info import format_info, summarize
from logs.reader import RecordingError, open_recording
from logs.recover import recover
from logs.replay import ReplayError, build_schedule, choose_link, replay_to_udp, tx_frames
from logs.tlog import TlogError, mcap_to_tlog, tlog_to_mcap

_USER_ERRORS = (RecordingError, ReplayError, TlogError, OSError, ValueError)


def _fail(message: str) -> int:
    print(f"gcs: {message}", file=sys.stderr)
    return 1


def _cmd_info(args: argparse.Namespace) -> int:
    try:
        rec = open_recording(args.file)
        print(format_info(summarize(rec)))
    except _USER_ERRORS as exc:
        return _fail(str(exc))
    return 0


def _exists_message(path: Path) -> str | None:
    """The refusal for an existing output file (None if free): nothing is overwritten silently."""
    if path.exists():
        return f"{path} exists; use --force to overwrite it"
    return None


def _cmd_convert(args: argparse.Namespace) -> int:
    src, dst = Path(args.src), Path(args.dst)
    if not args.force and (why := _exists_message(dst)):
        return _fail(why)
    kinds = (src.suffix.lower(), dst.suffix.lower())
    try:
        if kinds == (".mcap", ".tlog"):
            n = mcap_to_tlog(
                src,
                dst,
                links=args.link or None,
                directions=[args.direction] if args.direction else None,
            )
        elif kinds == (".tlog", ".mcap"):
            n = tlog_to_mcap(src, dst)
        else:
            return _fail(
                f"convert needs FILE.mcap FILE.tlog or FILE.tlog FILE.mcap, got "
                f"{src.name} -> {dst.name}"
            )
    except _USER_ERRORS as exc:
        return _fail(str(exc))
    print(f"{dst}: {n} MAVLink frames")
    return 0


def _cmd_recover(args: argparse.Namespace) -> int:
    if not args.force:
        src = Path(args.file)
        taken = Path(args.out) if args.out else None
        if taken is None and not args.no_backup:
            taken = src.with_name(src.name + ".bak")  # an older backup is the user's file too
        if taken is not None and (why := _exists_message(taken)):
            return _fail(why)
    try:
        report = recover(args.file, args.out, backup=not args.no_backup)
    except _USER_ERRORS as exc:
        return _fail(str(exc))
    for line in report.damage:
        print(f"source: {line}")
    print(
        f"{report.output}: rewritten with {report.messages} messages on {report.channels} "
        f"channels" + (f" (original kept as {report.backup})" if report.backup else "")
    )
    return 0


def _cmd_replay(args: argparse.Namespace) -> int:
    try:
        rec = open_recording(args.file)
        link = choose_link(rec, args.link)
        frames = tx_frames(rec, link)
        schedule = build_schedule(
            frames, speed=args.speed, start_s=args.start, end_s=args.end, origin_ns=rec.start_ns
        )
        if not schedule:
            return _fail("nothing to replay in the selected window")
        span = schedule[-1].offset_s
        print(
            f"replaying {len(schedule)} frames from link {link!r} to {args.out} "
            f"({span:.1f} s at speed {args.speed:g}); Ctrl-C stops",
            flush=True,
        )
        stats = replay_to_udp(schedule, args.out)
    except _USER_ERRORS as exc:
        return _fail(str(exc))
    print(
        f"sent {stats.frames} frames in {stats.duration_s:.2f} s "
        f"(worst lateness {stats.max_late_s * 1000:.1f} ms)"
    )
    return 0


def _cmd_plot(args: argparse.Namespace) -> int:
    from logs.plots import plot_recording  # matplotlib import only when plotting

    src = Path(args.file)
    out = Path(args.out) if args.out else src.with_name(src.stem + "_plots")
    if not args.force and out.is_dir() and any(out.iterdir()):
        return _fail(f"{out} exists and is not empty; use --force to overwrite figures in it")
    if not args.force and out.exists() and not out.is_dir():
        return _fail(f"{out} exists and is not a folder")
    try:
        report = plot_recording(open_recording(src), out)
    except _USER_ERRORS as exc:
        return _fail(str(exc))
    for path in report.written:
        print(path)
    for name, why in report.skipped.items():
        print(f"skipped {name}: {why}", file=sys.stderr)
    if not report.written:
        return _fail("no figure could be drawn: the recording has no plottable data")
    return 0


def _speed(text: str) -> float:
    value = float("inf") if text in ("max", "inf") else float(text)
    if not value > 0:
        raise argparse.ArgumentTypeError(f"speed must be > 0 or 'max', got {text!r}")
    return value


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add `log`, `replay` and `plot` to the gcs command line."""
    log = subparsers.add_parser("log", help="inspect, convert and repair MCAP flight logs")
    log_sub = log.add_subparsers(dest="log_command", metavar="ACTION")
    log_sub.required = True

    p = log_sub.add_parser("info", help="duration, channels, modes, max altitude, distance")
    p.add_argument("file", help="recording (.mcap)")
    p.set_defaults(func=_cmd_info)

    p = log_sub.add_parser("convert", help="MCAP -> .tlog or .tlog -> MCAP (by extension)")
    p.add_argument("src")
    p.add_argument("dst")
    p.add_argument("--link", action="append", help="only this link (repeatable; MCAP->tlog)")
    p.add_argument("--direction", choices=("rx", "tx"), help="only this direction (MCAP->tlog)")
    p.add_argument("--force", action="store_true", help="overwrite DST if it exists")
    p.set_defaults(func=_cmd_convert)

    p = log_sub.add_parser("recover", help="rewrite a damaged/killed recording whole")
    p.add_argument("file")
    p.add_argument("--out", help="write here instead of replacing FILE")
    p.add_argument("--no-backup", action="store_true", help="do not keep FILE.bak")
    p.add_argument("--force", action="store_true", help="overwrite --out or FILE.bak if they exist")
    p.set_defaults(func=_cmd_recover)

    p = subparsers.add_parser("replay", help="re-send a recording's vehicle traffic over UDP")
    p.add_argument("file", help="recording (.mcap)")
    p.add_argument("--out", default="udpout:127.0.0.1:14550", help="udpout:HOST:PORT")
    p.add_argument("--speed", type=_speed, default=1.0, help="time factor, or 'max'")
    p.add_argument("--start", type=float, help="start at this many seconds into the recording")
    p.add_argument("--end", type=float, help="stop at this many seconds into the recording")
    p.add_argument("--link", help="which recorded link to replay (default: the GCS link)")
    p.set_defaults(func=_cmd_replay)

    p = subparsers.add_parser("plot", help="PNG figures (paper set + flight review)")
    p.add_argument("file", help="recording (.mcap)")
    p.add_argument("--out", help="output folder (default FILE_plots next to FILE)")
    p.add_argument("--force", action="store_true", help="write into a folder that has files")
    p.set_defaults(func=_cmd_plot)
