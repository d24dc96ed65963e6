"""`gcs params list|get|set|save|load|diff`: the vehicle's parameters and ArduPilot `.parm` files.

- `list [PATTERN]` downloads all (rich progress bar on a terminal) and prints `NAME VALUE`;
  PATTERN is a shell glob (`ATC_RAT_*`), case-insensitive.
- `get NAME...`, `set NAME VALUE` (the echo decides; a refusal prints the vehicle's reason).
- `save FILE [--force]` writes every value as `.parm`; it never overwrites without `--force`.
- `load FILE` sets the values that differ and reports each one refused or unknown (exit 1 if any).
- `diff FILE [OTHER]`: vehicle vs FILE, or FILE vs OTHER with no vehicle.
"""

from __future__ import annotations

import argparse
import fnmatch
import sys
from typing import Any

from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

from gcs.connection import (
    EXIT_FAILURE,
    EXIT_OK,
    GcsError,
    UsageError,
    VehicleLink,
    add_connection_arguments,
    run_guarded,
)
from gcs.fly_commands import finite_number
from gcs.param_client import ParamClient, ParamValue, same_value
from gcs.parm_file import ParmFileError, read_parm, shortest_float32_text, write_parm


def _text(pv: ParamValue | float, integer: bool = False) -> str:
    if isinstance(pv, ParamValue):
        integer, value = pv.is_integer, pv.value
    else:
        value = pv
    return str(int(value)) if integer else shortest_float32_text(value)


def download(link: VehicleLink) -> dict[str, ParamValue]:
    """All parameters, with a progress bar on stderr when it is a terminal."""
    console = Console(stderr=True)
    client = ParamClient(link)
    if not console.is_terminal:
        return client.fetch_all()
    columns = (
        TextColumn("parameters"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
    )
    with Progress(*columns, console=console, transient=True) as bar:
        task = bar.add_task("download", total=None)
        params = client.fetch_all(lambda got, count: bar.update(task, completed=got, total=count))
    return params


def _read_file(path: str) -> dict[str, float]:
    try:
        return dict(read_parm(path))
    except ParmFileError as exc:
        raise GcsError(str(exc)) from None


def _list(args: argparse.Namespace) -> int:
    with VehicleLink.from_args(args) as link:
        params = download(link)
    pattern = (args.pattern or "*").upper()
    shown = [name for name in sorted(params) if fnmatch.fnmatchcase(name, pattern)]
    for name in shown:
        print(f"{name:<16} {_text(params[name])}")
    if args.pattern and not shown:
        raise UsageError(f"no parameter matches {args.pattern!r} ({len(params)} on the vehicle)")
    print(f"{len(shown)} of {len(params)} parameters", file=sys.stderr)
    return EXIT_OK


def _get(args: argparse.Namespace) -> int:
    with VehicleLink.from_args(args) as link:
        client = ParamClient(link)
        for name in args.names:
            pv = client.get(name)
            print(f"{pv.name:<16} {_text(pv)}")
    return EXIT_OK


def _set(args: argparse.Namespace) -> int:
    with VehicleLink.from_args(args) as link:
        client = ParamClient(link)
        before = client.get(args.name)
        result = client.set(before.name, args.value, before.param_type)
        if not result.accepted:
            raise GcsError(
                f"{result.name} = {_text(args.value)} refused: {result.reason}; "
                f"still {_text(result.value, before.is_integer)}"
            )
        print(
            f"{result.name} {_text(before.value, before.is_integer)} -> "
            f"{_text(result.value, before.is_integer)}"
        )
    return EXIT_OK


def _save(args: argparse.Namespace) -> int:
    from pathlib import Path

    path = Path(args.file)
    if path.exists() and not args.force:
        raise GcsError(f"{path} exists; use --force to overwrite it")
    with VehicleLink.from_args(args) as link:
        params = download(link)
        sysid = link.target_system
    values = {n: pv.value for n, pv in params.items()}
    ints = [n for n, pv in params.items() if pv.is_integer]
    try:
        write_parm(
            path, values, integers=ints, header=f"parameters of system {sysid}", force=args.force
        )
    except ParmFileError as exc:
        raise GcsError(str(exc)) from None
    print(f"{path}: {len(values)} parameters")
    return EXIT_OK


def _load(args: argparse.Namespace) -> int:
    wanted = _read_file(args.file)
    with VehicleLink.from_args(args) as link:
        params = download(link)
        client = ParamClient(link)
        changed, same, refused, unknown = [], 0, [], []
        for name, value in wanted.items():
            pv = params.get(name)
            if pv is None:
                unknown.append(name)
                continue
            if same_value(pv.value, value, pv.param_type):
                same += 1
                continue
            result = client.set(name, value, pv.param_type)
            if result.accepted:
                changed.append(name)
                print(f"{name:<16} {_text(pv)} -> {_text(result.value, pv.is_integer)}")
            else:
                refused.append((name, value, result.reason))
    for name, value, reason in refused:
        print(f"refused: {name} = {_text(value)}: {reason}", file=sys.stderr)
    for name in unknown:
        print(f"unknown: {name} (the vehicle has no such parameter)", file=sys.stderr)
    print(
        f"{args.file}: {len(changed)} set, {same} unchanged, {len(refused)} refused, "
        f"{len(unknown)} unknown"
    )
    return EXIT_FAILURE if refused or unknown else EXIT_OK


def _diff(args: argparse.Namespace) -> int:
    left = _read_file(args.file)
    if args.other:
        right = _read_file(args.other)
        left_name, right_name = args.file, args.other
        kinds = {n: 9 for n in set(left) | set(right)}  # files carry no types: compare float32
    else:
        with VehicleLink.from_args(args) as link:
            params = download(link)
        right = {n: pv.value for n, pv in params.items()}
        kinds = {n: pv.param_type for n, pv in params.items()}
        left_name, right_name = args.file, "vehicle"
    lines = diff_lines(left, right, kinds, left_name, right_name)
    for line in lines:
        print(line)
    print(f"{len(lines)} differences")
    return EXIT_OK


def diff_lines(
    left: dict[str, float],
    right: dict[str, float],
    kinds: dict[str, int],
    left_name: str,
    right_name: str,
) -> list[str]:
    """One line per parameter that differs, is missing on one side, sorted by name."""
    out = []
    for name in sorted(set(left) | set(right)):
        a, b = left.get(name), right.get(name)
        if a is None:
            out.append(f"{name:<16} only in {right_name}: {_text(b)}")  # type: ignore[arg-type]
        elif b is None:
            out.append(f"{name:<16} only in {left_name}: {_text(a)}")
        elif not same_value(a, b, kinds.get(name, 9)):
            out.append(f"{name:<16} {left_name}: {_text(a)}  {right_name}: {_text(b)}")
    return out


def register(subparsers: Any) -> None:
    """Add `params` to the `gcs` command line."""
    p = subparsers.add_parser("params", help="list, get, set, save, load, diff parameters (.parm)")
    sub = p.add_subparsers(dest="params_command", metavar="ACTION")
    sub.required = True

    def add(name: str, help_text: str, func: Any, *, vehicle: bool = True) -> Any:
        q = sub.add_parser(name, help=help_text, description=help_text)
        if vehicle:
            add_connection_arguments(q)
        q.set_defaults(func=run_guarded(func))
        return q

    q = add("list", "download and print all parameters", _list)
    q.add_argument("pattern", nargs="?", help="shell glob, e.g. 'ATC_RAT_*'")
    q = add("get", "print parameters by name", _get)
    q.add_argument("names", nargs="+", metavar="NAME")
    q = add("set", "set one parameter (the vehicle's echo decides)", _set)
    q.add_argument("name", metavar="NAME")
    q.add_argument("value", type=finite_number, metavar="VALUE")
    q = add("save", "download all parameters to a .parm file", _save)
    q.add_argument("file", metavar="FILE")
    q.add_argument("--force", action="store_true", help="overwrite FILE if it exists")
    q = add("load", "set every value of a .parm file that differs; report refusals", _load)
    q.add_argument("file", metavar="FILE")
    q = add("diff", "compare the vehicle with FILE, or FILE with OTHER (no vehicle)", _diff)
    q.add_argument("file", metavar="FILE")
    q.add_argument("other", nargs="?", metavar="OTHER")
