"""The `gcs` commands that talk to a vehicle: fly, watch, params, mission, demo.

One entry in `gcs.cli.COMMAND_MODULES` for all of them; each module here exposes
`register(subparsers)` and is listed in `gcs --help` in this order.
"""

from __future__ import annotations

import importlib
from typing import Any

MODULES = (
    "gcs.fly_commands",
    "gcs.watch",
    "gcs.param_commands",
    "gcs.mission_commands",
    "gcs.demo",
)


def register(subparsers: Any) -> None:
    """Add every vehicle command to the `gcs` command line."""
    for name in MODULES:
        importlib.import_module(name).register(subparsers)
