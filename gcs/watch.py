"""`gcs watch`: a live terminal view of one vehicle (rich), or one snapshot with `--once`.

`TelemetryView` is the pure part: it folds MAVLink messages into the latest values (mode, armed,
battery, GPS, position, attitude, setpoints, STATUSTEXT log) and renders them as a rich table or
plain text. The command only listens (plus a 1 Hz GCS heartbeat), so it works against a live
vehicle and against `gcs replay` output alike (`--connect udpin:0.0.0.0:14550`).

Units shown: metres, m/s, degrees, volts, amperes, percent.
"""

from __future__ import annotations

import argparse
import math
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink2
from rich.console import Console, Group
from rich.live import Live
from rich.table import Table
from rich.text import Text

from gcs.connection import (
    EXIT_OK,
    GcsError,
    VehicleLink,
    add_connection_arguments,
    mode_name,
    run_guarded,
)

_M = mavlink2
#: What a snapshot waits for (besides HEARTBEAT) before `--once` prints.
SNAPSHOT_MESSAGES = ("SYS_STATUS", "GLOBAL_POSITION_INT", "ATTITUDE", "GPS_RAW_INT")
_SEVERITY = {
    0: "EMERG", 1: "ALERT", 2: "CRIT", 3: "ERROR", 4: "WARN", 5: "NOTICE", 6: "INFO", 7: "DEBUG",
}  # fmt: skip
_GPS_FIX = {0: "no GPS", 1: "no fix", 2: "2D", 3: "3D", 4: "DGPS", 5: "RTK float", 6: "RTK fixed"}


def _deg(rad: float) -> float:
    return math.degrees(rad)


def _fmt(value: float | None, spec: str, unit: str = "") -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "-"
    return f"{value:{spec}}{unit}"


@dataclass
class TelemetryView:
    """Latest vehicle values from a MAVLink message stream. Pure: no I/O, no clock."""

    sysid: int | None = None
    last: dict[str, Any] = field(default_factory=dict)
    texts: deque = field(default_factory=lambda: deque(maxlen=8))
    counts: dict[str, int] = field(default_factory=dict)
    _chunk_id: int = 0  # id of the long STATUSTEXT last heard (0: a one-chunk text)

    def update(self, msg: Any) -> None:
        """Fold one message in (messages from other systems than `sysid` are ignored)."""
        kind = msg.get_type()
        if kind == "BAD_DATA":
            return
        if self.sysid is not None and msg.get_srcSystem() != self.sysid:
            return
        if kind == "HEARTBEAT" and (
            msg.type == _M.MAV_TYPE_GCS or msg.autopilot == _M.MAV_AUTOPILOT_INVALID
        ):
            return
        self.last[kind] = msg
        self.counts[kind] = self.counts.get(kind, 0) + 1
        if kind == "STATUSTEXT":
            text = str(msg.text).split("\x00", 1)[0]
            chunk_id = int(getattr(msg, "id", 0) or 0)
            if chunk_id and chunk_id == self._chunk_id and self.texts:
                t_s, severity, head = self.texts[-1]  # MAVLink 2 long text: join its chunks
                self.texts[-1] = (t_s, severity, head + text)
            else:
                self.texts.append((self.time_boot_s(), int(msg.severity), text))
            self._chunk_id = chunk_id

    def has(self, *kinds: str) -> bool:
        return all(k in self.last for k in kinds)

    def time_boot_s(self) -> float | None:
        """Vehicle time (s since boot) from the newest message that carries it."""
        best = None
        for msg in self.last.values():
            t = getattr(msg, "time_boot_ms", None)
            if t is not None and (best is None or t > best):
                best = t
        return None if best is None else best / 1000.0

    # -- values ---------------------------------------------------------------------------------
    def rows(self) -> list[tuple[str, str]]:
        """(label, value) rows, the content of both renderings."""
        g = self.last.get
        rows: list[tuple[str, str]] = []
        hb = g("HEARTBEAT")
        if hb is None:
            rows.append(("vehicle", "waiting for HEARTBEAT"))
        else:
            armed = "ARMED" if hb.base_mode & _M.MAV_MODE_FLAG_SAFETY_ARMED else "disarmed"
            state = _M.enums["MAV_STATE"].get(int(hb.system_status))
            state_name = state.name.removeprefix("MAV_STATE_") if state else str(hb.system_status)
            rows.append(
                (
                    "vehicle",
                    f"sysid {hb.get_srcSystem()}  t={_fmt(self.time_boot_s(), '.1f', ' s')}",
                )
            )
            rows.append(("mode", f"{mode_name(int(hb.custom_mode))}  {armed}  {state_name}"))
        sys_status = g("SYS_STATUS")
        batt = g("BATTERY_STATUS")
        if sys_status is not None:
            volts = (
                sys_status.voltage_battery / 1000.0
                if sys_status.voltage_battery != 0xFFFF
                else None
            )
            amps = sys_status.current_battery / 100.0 if sys_status.current_battery >= 0 else None
            pct = sys_status.battery_remaining if sys_status.battery_remaining >= 0 else None
            rows.append(
                (
                    "battery",
                    f"{_fmt(volts, '.2f', ' V')}  {_fmt(amps, '.1f', ' A')}  "
                    f"{_fmt(pct, 'd', ' %')}",
                )
            )
            ok = sys_status.onboard_control_sensors_health & _M.MAV_SYS_STATUS_PREARM_CHECK
            rows.append(("pre-arm", "ok" if ok else "failing"))
        elif batt is not None:
            pct = batt.battery_remaining if batt.battery_remaining >= 0 else None  # -1: unknown
            rows.append(("battery", f"{_fmt(pct, 'd', ' %')}"))
        gps = g("GPS_RAW_INT")
        if gps is not None:
            fix = _GPS_FIX.get(int(gps.fix_type), str(gps.fix_type))
            hdop = gps.eph / 100.0 if gps.eph != 0xFFFF else None
            rows.append(("GPS", f"{fix}  {gps.satellites_visible} sats  hdop {_fmt(hdop, '.2f')}"))
        pos = g("GLOBAL_POSITION_INT")
        if pos is not None:
            rows.append(
                (
                    "position",
                    f"{pos.lat * 1e-7:.7f} {pos.lon * 1e-7:.7f}  "
                    f"alt {pos.relative_alt / 1000.0:.2f} m rel, {pos.alt / 1000.0:.1f} m AMSL",
                )
            )
            heading = pos.hdg / 100.0 if pos.hdg != 0xFFFF else None
            rows.append(
                (
                    "velocity",
                    f"N {pos.vx / 100:+.2f}  E {pos.vy / 100:+.2f}  D {pos.vz / 100:+.2f} m/s  "
                    f"hdg {_fmt(heading, '.0f', ' deg')}",
                )
            )
        local = g("LOCAL_POSITION_NED")
        if local is not None:
            rows.append(("local NED", f"x {local.x:+.2f}  y {local.y:+.2f}  z {local.z:+.2f} m"))
        att = g("ATTITUDE")
        if att is not None:
            rows.append(
                (
                    "attitude",
                    f"roll {_deg(att.roll):+.1f}  pitch {_deg(att.pitch):+.1f}  "
                    f"yaw {_deg(att.yaw) % 360:.1f} deg",
                )
            )
        rows.extend(self._setpoint_rows())
        return rows

    def _setpoint_rows(self) -> list[tuple[str, str]]:
        g = self.last.get
        rows = []
        at = g("ATTITUDE_TARGET")
        if at is not None:
            w, x, y, z = at.q
            roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
            pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
            yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
            rows.append(
                (
                    "attitude sp",
                    f"roll {_deg(roll):+.1f}  pitch {_deg(pitch):+.1f}  "
                    f"yaw {_deg(yaw) % 360:.1f} deg  thrust {at.thrust:.2f}",
                )
            )
        pt = g("POSITION_TARGET_LOCAL_NED")
        if pt is not None:
            rows.append(("position sp", f"x {pt.x:+.2f}  y {pt.y:+.2f}  z {pt.z:+.2f} m"))
        gt = g("POSITION_TARGET_GLOBAL_INT")
        if gt is not None and pt is None:
            rows.append(
                ("position sp", f"{gt.lat_int * 1e-7:.7f} {gt.lon_int * 1e-7:.7f}  {gt.alt:.1f} m")
            )
        nav = g("NAV_CONTROLLER_OUTPUT")
        if nav is not None:
            rows.append(
                (
                    "nav",
                    f"wp {nav.wp_dist} m  bearing {nav.target_bearing} deg  "
                    f"alt err {nav.alt_error:+.2f} m",
                )
            )
        mc = g("MISSION_CURRENT")
        if mc is not None:
            total = getattr(mc, "total", 0)
            rows.append(
                (
                    "mission",
                    f"item {mc.seq}" + (f" of {total}" if total and total != 0xFFFF else ""),
                )
            )
        return rows

    def text_lines(self) -> list[str]:
        lines = [
            f"{'[' + _SEVERITY.get(sev, str(sev)) + ']':8} {_fmt(t, '7.1f', ' s')}  {text}"
            for t, sev, text in self.texts
        ]
        return lines

    # -- renderings -----------------------------------------------------------------------------
    def render_text(self) -> str:
        """Plain-text snapshot (what `--once` prints)."""
        width = max(len(label) for label, _ in self.rows())
        out = [f"{label:<{width}}  {value}" for label, value in self.rows()]
        if self.texts:
            out.append("messages:")
            out.extend("  " + line for line in self.text_lines())
        return "\n".join(out)

    def render(self) -> Any:
        """A rich renderable for the live view."""
        table = Table(show_header=False, box=None, pad_edge=False)
        table.add_column(style="bold cyan", no_wrap=True)
        table.add_column()
        for label, value in self.rows():
            style = "bold red" if "ARMED" in value and label == "mode" else None
            table.add_row(label, Text(value, style=style or ""))
        log = Text("\n".join(self.text_lines()) or "(no STATUSTEXT yet)", style="dim")
        return Group(table, Text("messages", style="bold cyan"), log)


def _watch(args: argparse.Namespace) -> int:
    link = VehicleLink.open(args.connect, timeout_s=args.timeout, sysid=args.sysid)
    view = TelemetryView(sysid=args.sysid)
    link.listeners.append(view.update)
    try:
        if args.once:
            return _snapshot(link, view, args.timeout)
        link.wait_heartbeat()
        view.sysid = link.target_system
        view.update(link.state.heartbeat)
        console = Console()
        with Live(view.render(), console=console, refresh_per_second=4, transient=False) as live:
            silent_since = time.monotonic()
            while True:
                msg = link.recv(0.25)
                if msg is not None:
                    silent_since = time.monotonic()
                elif time.monotonic() - silent_since > args.timeout:
                    raise GcsError(f"vehicle silent for {args.timeout:g} s")
                live.update(view.render())
    finally:
        link.close()
    return EXIT_OK


def _snapshot(link: VehicleLink, view: TelemetryView, timeout_s: float) -> int:
    deadline = time.monotonic() + timeout_s
    heard = False
    while time.monotonic() < deadline:
        msg = link.recv(0.25)
        heard = heard or (msg is not None and view.has("HEARTBEAT"))
        if heard and view.has(*SNAPSHOT_MESSAGES):
            break
    if not view.has("HEARTBEAT"):
        raise GcsError(f"no heartbeat from a vehicle on {link.url} within {timeout_s:g} s")
    print(view.render_text())
    return EXIT_OK


def register(subparsers: Any) -> None:
    """Add `watch` to the `gcs` command line."""
    p = subparsers.add_parser(
        "watch",
        help="live telemetry view (mode, armed, battery, GPS, position, attitude, setpoints)",
        description="Listens only: works against a vehicle and against `gcs replay` "
        "(gcs watch --connect udpin:0.0.0.0:14550). Ctrl-C quits.",
    )
    add_connection_arguments(p)
    p.add_argument("--once", action="store_true", help="print one snapshot and exit")
    p.set_defaults(func=run_guarded(_watch))
