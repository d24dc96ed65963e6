"""`gcs mission upload|download|clear|fly`: plans as QGC `.plan` or QGC WPL 110 `.waypoints`.

- `upload FILE`: mission (and the fence and rally points a `.plan` holds) to the vehicle.
- `download FILE [--force]`: from the vehicle; `.plan` gets all three, `.waypoints` the mission.
- `clear [--type mission|fence|rally|all]`.
- `fly [--upload FILE]`: GUIDED, arm, MISSION_START (AUTO), then follow MISSION_CURRENT and
  MISSION_ITEM_REACHED (a progress bar on a terminal, one line per item otherwise) until the
  mission completes or the vehicle lands and disarms.
The file kind is chosen by extension.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink2
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn

from gcs.connection import (
    EXIT_OK,
    GcsError,
    UsageError,
    VehicleLink,
    add_connection_arguments,
    mode_name,
    mode_number,
    run_guarded,
)
from gcs.mission_client import MissionClient
from gcs.mission_plan import FENCE, MISSION, RALLY, PlanError, PlanSet, command_label
from gcs.plan_file import read_plan, write_plan
from gcs.waypoints_file import read_waypoints, write_waypoints

_M = mavlink2
PLAN_SUFFIXES = (".plan",)
WAYPOINT_SUFFIXES = (".waypoints", ".txt")
TYPES = {
    "mission": (MISSION,),
    "fence": (FENCE,),
    "rally": (RALLY,),
    "all": (MISSION, FENCE, RALLY),
}


def _kind(path: Path) -> str:
    suffix = path.suffix.lower()
    if suffix in PLAN_SUFFIXES:
        return "plan"
    if suffix in WAYPOINT_SUFFIXES:
        return "waypoints"
    raise UsageError(f"{path}: unknown plan file kind (use .plan or .waypoints)")


def read_plan_file(path: str | Path) -> PlanSet:
    """A `.plan` or `.waypoints` file -> PlanSet; GcsError (one line) if it is bad."""
    p = Path(path)
    kind = _kind(p)
    try:
        return read_plan(p) if kind == "plan" else read_waypoints(p)
    except PlanError as exc:
        raise GcsError(str(exc)) from None


def _progress() -> tuple[Progress | None, Any]:
    console = Console(stderr=True)
    if not console.is_terminal:
        return None, None
    bar = Progress(
        TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), console=console,
        transient=True,
    )  # fmt: skip
    tasks: dict[str, Any] = {}

    def update(kind: str, got: int, count: int) -> None:
        if kind not in tasks:
            tasks[kind] = bar.add_task(kind, total=count)
        bar.update(tasks[kind], completed=got, total=count)

    return bar, update


def _upload(args: argparse.Namespace) -> int:
    plan = read_plan_file(args.file)
    with VehicleLink.from_args(args) as link:
        bar, update = _progress()
        client = MissionClient(link)
        if bar is None:
            client.upload_plan(plan)
        else:
            with bar:
                client.upload_plan(plan, update)
    print(
        f"uploaded {len(plan.mission)} mission items, {len(plan.fence)} fence items, "
        f"{len(plan.rally)} rally points from {args.file}"
    )
    return EXIT_OK


def _download(args: argparse.Namespace) -> int:
    path = Path(args.file)
    kind = _kind(path)
    if path.exists() and not args.force:
        raise GcsError(f"{path} exists; use --force to overwrite it")
    with VehicleLink.from_args(args) as link:
        client = MissionClient(link)
        bar, update = _progress()
        if kind == "plan":
            if bar is None:
                plan = client.download_plan()
            else:
                with bar:
                    plan = client.download_plan(update)
        else:
            items = client.download(MISSION)
            plan = PlanSet()
            if items:
                plan.home = (items[0].x, items[0].y, items[0].z)
                plan.mission = items[1:]
    try:
        (write_plan if kind == "plan" else write_waypoints)(path, plan)
    except PlanError as exc:
        raise GcsError(str(exc)) from None
    extra = (
        f", {len(plan.fence)} fence items, {len(plan.rally)} rally points" if kind == "plan" else ""
    )
    print(f"{path}: {len(plan.mission)} mission items{extra}")
    return EXIT_OK


def _clear(args: argparse.Namespace) -> int:
    with VehicleLink.from_args(args) as link:
        client = MissionClient(link)
        for mission_type in TYPES[args.type]:
            client.clear(mission_type)
    print(f"cleared {args.type}")
    return EXIT_OK


def _mission_count(link: VehicleLink) -> int:
    for _ in range(3):
        link.conn.mav.mission_request_list_send(link.target_system, link.target_component, MISSION)
        try:
            msg = link.wait_for(
                "MISSION_COUNT", lambda m: m.mission_type == MISSION, timeout_s=1.0,
                what="MISSION_COUNT",
            )  # fmt: skip
        except GcsError:
            continue
        # the vehicle waits for our requests; tell it we are done (we only wanted the count)
        link.conn.mav.mission_ack_send(
            link.target_system, link.target_component, _M.MAV_MISSION_ACCEPTED, MISSION
        )
        return int(msg.count)
    raise GcsError("no MISSION_COUNT from the vehicle")


def _fly(args: argparse.Namespace) -> int:
    plan = read_plan_file(args.upload) if args.upload else None
    with VehicleLink.from_args(args) as link:
        client = MissionClient(link)
        if plan is not None:
            client.upload_plan(plan)
            print(f"uploaded {len(plan.mission)} mission items")
            items = plan.mission
        else:
            items = client.download(MISSION)[1:]
        last = len(items)
        if last == 0:
            raise GcsError("the vehicle has no mission (gcs mission upload FILE first)")
        if not link.state.armed:
            link.set_mode(mode_number("GUIDED"))
            link.require(_M.MAV_CMD_COMPONENT_ARM_DISARM, 1, 0)
            link.wait_until(lambda s: s.armed, what="the HEARTBEAT to report armed")
        link.require(_M.MAV_CMD_MISSION_START, 0, 0)
        auto = mode_number("AUTO")
        link.wait_until(lambda s: s.custom_mode == auto, what="mode AUTO")
        print(f"mission started: {last} items")
        return _follow(link, items, args.timeout)


def _follow(link: VehicleLink, items: list, silence_s: float) -> int:
    last = len(items)
    auto = mode_number("AUTO")
    # a mission ending in RTL or LAND is complete when the vehicle is down and disarmed
    ends_on_ground = items[-1].command in (_M.MAV_CMD_NAV_RETURN_TO_LAUNCH, _M.MAV_CMD_NAV_LAND)
    bar, update = _progress()
    reached: set[int] = set()
    current = 0
    heard = time.monotonic()
    if bar is not None:
        bar.start()
    try:
        while True:
            msg = link.recv(0.5)
            now = time.monotonic()
            if msg is None:
                if now - heard > silence_s:
                    raise GcsError(f"vehicle silent for {silence_s:g} s during the mission")
                continue
            heard = now
            kind = msg.get_type()
            if kind == "MISSION_ITEM_REACHED" and 1 <= msg.seq <= last and msg.seq not in reached:
                reached.add(int(msg.seq))
                label = command_label(items[msg.seq - 1].command)
                if update is not None:
                    update("mission", len(reached), last)
                else:
                    print(f"reached item {msg.seq}/{last} ({label})", flush=True)
            elif kind == "MISSION_CURRENT":
                current = int(msg.seq)
            elif kind == "HEARTBEAT" and link.state.armed and link.state.custom_mode != auto:
                mode = mode_name(link.state.custom_mode or 0)
                why = link.recent_text()
                raise GcsError(
                    f"the vehicle left AUTO for {mode} at item {current}"
                    + (f" ({why})" if why else "")
                )
            mc = link.state.last.get("MISSION_CURRENT")
            complete = getattr(mc, "mission_state", 0) == _M.MISSION_STATE_COMPLETE
            if reached and not link.state.armed:
                break  # landed and disarmed
            if last in reached and complete and not ends_on_ground:
                break
    finally:
        if bar is not None:
            bar.stop()
    state = (
        "landed and disarmed"
        if not link.state.armed
        else f"in {mode_name(link.state.custom_mode or 0)}"
    )
    print(f"mission complete: {len(reached)}/{last} items reached, {state}")
    return EXIT_OK


def register(subparsers: Any) -> None:
    """Add `mission` to the `gcs` command line."""
    p = subparsers.add_parser(
        "mission", help="upload, download, clear and fly plans (.plan, .waypoints)"
    )
    sub = p.add_subparsers(dest="mission_command", metavar="ACTION")
    sub.required = True

    def add(name: str, help_text: str, func: Any) -> Any:
        q = sub.add_parser(name, help=help_text, description=help_text)
        add_connection_arguments(q)
        q.set_defaults(func=run_guarded(func))
        return q

    q = add("upload", "send a .plan (mission, fence, rally) or .waypoints file", _upload)
    q.add_argument("file", metavar="FILE")
    q = add("download", "save the vehicle's plan as .plan or .waypoints", _download)
    q.add_argument("file", metavar="FILE")
    q.add_argument("--force", action="store_true", help="overwrite FILE if it exists")
    q = add("clear", "delete the vehicle's mission, fence, rally points or all", _clear)
    q.add_argument("--type", choices=sorted(TYPES), default="mission")
    q = add("fly", "arm, start the mission in AUTO and follow it to the end", _fly)
    q.add_argument("--upload", metavar="FILE", help="upload this plan first")
