"""`gcs`: the ground tooling command line.

Each command group lives in its own module and exposes `register(subparsers)`; every subparser
sets `func(args) -> int` (the exit code). Errors a user can cause (bad arguments, missing files,
a vehicle that does not answer) end in one line on stderr and exit code 2 (usage) or 1 (failure),
never a traceback.
"""

from __future__ import annotations

import argparse
import importlib
import sys

#: Modules that add commands, in the order `gcs --help` lists them.
COMMAND_MODULES = (
    "gcs.log_commands",
    "gcs.gesture.cli",
    "gcs.vehicle_cli",
    "gcs.relay",
    "gcs.signing",
    "gcs.sweep.cli",
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="gcs",
        description="quadsitl ground tooling: fly, missions, parameters, telemetry, logs, "
        "gestures. Talks MAVLink through pymavlink to quadsitl or any ArduCopter.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for name in COMMAND_MODULES:
        importlib.import_module(name).register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
