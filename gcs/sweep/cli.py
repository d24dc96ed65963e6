"""`gcs sweep SPEC.toml --out DIR`: fly a sweep headless and write its table and plots.

Outputs in DIR: `runs.csv` (always), `runs.parquet` (when pyarrow is installed), `summary.png`
and `param_<NAME>.png` per swept parameter, and `spec.toml` (a copy of the spec). An existing
result in DIR is never overwritten without `--force`. Usage errors (bad arguments, a broken or
invalid spec, an existing result) end in one line on stderr and exit code 2; a backend that
cannot run (Ray unreachable) exits 1. A rich progress bar goes to stderr.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

OUTPUT_FILES = ("runs.csv", "runs.parquet", "summary.png", "spec.toml")


def _one_line_error(parser: argparse.ArgumentParser):
    def error(message: str) -> Any:
        print(f"{parser.prog}: error: {message}", file=sys.stderr)
        raise SystemExit(2)

    return error


def _workers(text: str) -> int:
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an integer >= 1, got {text!r}") from None
    if n < 1:
        raise argparse.ArgumentTypeError(f"must be an integer >= 1, got {n}")
    return n


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add `sweep` to the gcs command line."""
    p = subparsers.add_parser(
        "sweep",
        help="batch headless flights over a parameter grid or Monte-Carlo (table + plots)",
        description="Fly many headless in-process flights (sim + fcu cores, lockstep, as fast "
        "as the CPU allows) over a grid or Monte-Carlo of parameters described in SPEC.toml, "
        "and write runs.csv / runs.parquet, summary plots and a copy of the spec to --out. "
        "Local worker processes by default; --ray local|auto|ADDRESS runs the same sweep as "
        "Ray tasks.",
    )
    p.error = _one_line_error(p)  # type: ignore[method-assign]
    p.add_argument("spec", metavar="SPEC.toml", help="sweep specification (TOML)")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder (created)")
    p.add_argument("--force", action="store_true", help="overwrite results already in DIR")
    p.add_argument(
        "--workers",
        type=_workers,
        default=None,
        metavar="N",
        help="worker processes (or Ray CPUs with --ray local); default: all CPUs",
    )
    p.add_argument(
        "--ray",
        metavar="ADDRESS",
        default=None,
        help="run as Ray tasks: 'local' (start Ray here), 'auto' (the running "
        "cluster) or a cluster address",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    p.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    from gcs.sweep.spec import SpecError, load_spec

    prog = "gcs sweep"
    try:
        spec = load_spec(args.spec)
    except SpecError as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return 2
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        print(f"{prog}: error: --out {out} exists and is not a folder", file=sys.stderr)
        return 2
    existing = [n for n in OUTPUT_FILES if (out / n).exists()] if out.is_dir() else []
    if existing and not args.force:
        print(
            f"{prog}: error: {out} already holds results ({', '.join(existing)}); "
            "pass --force to overwrite",
            file=sys.stderr,
        )
        return 2
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        print(f"{prog}: error: cannot create {out}: {exc.strerror or exc}", file=sys.stderr)
        return 2
    for stale in out.glob("param_*.png"):
        stale.unlink()

    from gcs.sweep.plots import write_plots
    from gcs.sweep.runner import BackendError, run_sweep
    from gcs.sweep.table import parquet_available, write_csv, write_parquet

    runs = spec.runs()
    t0 = time.perf_counter()
    try:
        results = _with_progress(runs, args, run_sweep, spec.name)
    except BackendError as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return 1
    wall_s = time.perf_counter() - t0
    (out / "spec.toml").write_text(spec.source_text, encoding="utf-8")
    written = [write_csv(results, out / "runs.csv")]
    if parquet_available():
        written.append(write_parquet(results, out / "runs.parquet"))
    elif (out / "runs.parquet").exists():
        (out / "runs.parquet").unlink()
    if not args.no_plots:
        written += write_plots(results, spec.swept, out, spec.name)
    crashed = sum(bool(r.metrics.get("crash")) for r in results)
    failed = sum(bool(r.error) for r in results)
    rate = len(results) / wall_s * 60.0 if wall_s > 0 else float("inf")
    print(
        f"{len(results)} runs ({crashed} crashed, {failed} with errors) in {wall_s:.1f} s "
        f"({rate:.1f} flights/min); wrote {', '.join(p.name for p in written)} to {out}"
    )
    for r in results:
        if r.error:
            print(f"run {r.run_id}: {r.error}", file=sys.stderr)
    return 0


def _with_progress(runs, args, run_sweep, name: str):
    if args.no_progress:
        return run_sweep(runs, workers=args.workers, ray=args.ray)
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TimeRemainingColumn

    columns = (
        "[progress.description]{task.description}",
        BarColumn(),
        MofNCompleteColumn(),
        TimeRemainingColumn(),
    )
    # auto_refresh off: no refresh thread, so the local backend may fork warm workers
    with Progress(*columns, console=Console(stderr=True), auto_refresh=False) as bar:
        task = bar.add_task(name, total=len(runs))
        bar.refresh()

        def progress(done: int, total: int, _result) -> None:
            bar.update(task, completed=done, refresh=True)

        return run_sweep(runs, workers=args.workers, ray=args.ray, progress=progress)
