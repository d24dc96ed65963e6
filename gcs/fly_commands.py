"""`gcs arm | disarm | mode | takeoff | land | rtl | goto | yaw`: fly from a terminal.

Each command sends one MAVLink command, waits for its COMMAND_ACK and then for the state change
the vehicle reports (armed bit and custom_mode in HEARTBEAT; altitude, position or heading with
`--wait`). A refusal prints the MAV_RESULT name (and the vehicle's last STATUSTEXT, usually the
reason) and exits 1; bad input (unknown mode, latitude out of range) exits 2.

Units at this edge are the ones a pilot types: metres (altitude relative to home), degrees
(latitude, longitude, heading clockwise from north), degrees per second.
"""

from __future__ import annotations

import argparse
import math
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from gcs.connection import (
    EXIT_OK,
    GcsError,
    UsageError,
    VehicleLink,
    add_connection_arguments,
    mode_name,
    mode_number,
    result_name,
    run_guarded,
)

FORCE_ARM_MAGIC = 2989  # ArduPilot: arm without pre-arm checks
FORCE_DISARM_MAGIC = 21196  # ArduPilot: disarm even in flight
EARTH_RADIUS_M = 6_378_137.0
ARRIVED_SPEED_M_S = 0.3  # goto --wait: within the radius and slower than this = arrived
_M = mavlink2


def finite_number(text: str) -> float:
    """argparse type: a finite float."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"expected a finite number, got {text!r}")
    return value


def horizontal_distance_m(
    lat1_deg: float, lon1_deg: float, lat2_deg: float, lon2_deg: float
) -> float:
    """Great-circle distance (haversine on the WGS-84 equatorial radius), metres."""
    p1, p2 = math.radians(lat1_deg), math.radians(lat2_deg)
    dp, dl = p2 - p1, math.radians(lon2_deg - lon1_deg)
    a = math.sin(dp / 2) ** 2 + math.cos(p1) * math.cos(p2) * math.sin(dl / 2) ** 2
    return 2 * EARTH_RADIUS_M * math.asin(min(1.0, math.sqrt(a)))


def angle_error_deg(a_deg: float, b_deg: float) -> float:
    """|a - b| wrapped to [0, 180] degrees."""
    return abs((a_deg - b_deg + 180.0) % 360.0 - 180.0)


# -- commands ----------------------------------------------------------------------------------
def _arm(args: argparse.Namespace) -> int:
    with VehicleLink.from_args(args) as link:
        link.require(_M.MAV_CMD_COMPONENT_ARM_DISARM, 1, FORCE_ARM_MAGIC if args.force else 0)
        link.wait_until(lambda s: s.armed, what="the HEARTBEAT to report armed")
        print("armed")
    return EXIT_OK


def _disarm(args: argparse.Namespace) -> int:
    with VehicleLink.from_args(args) as link:
        link.require(_M.MAV_CMD_COMPONENT_ARM_DISARM, 0, FORCE_DISARM_MAGIC if args.force else 0)
        link.wait_until(lambda s: not s.armed, what="the HEARTBEAT to report disarmed")
        print("disarmed")
    return EXIT_OK


def _mode(args: argparse.Namespace) -> int:
    number = mode_number(args.name)  # before connecting: a typo needs no vehicle
    with VehicleLink.from_args(args) as link:
        link.set_mode(number)
        print(f"mode {mode_name(number)}")
    return EXIT_OK


def _takeoff(args: argparse.Namespace) -> int:
    alt = args.alt
    if not alt > 0:
        raise UsageError(f"takeoff altitude must be > 0 m, got {alt:g}")
    with VehicleLink.from_args(args) as link:
        if args.arm:
            link.set_mode(mode_number("GUIDED"))
            if not link.state.armed:
                link.require(_M.MAV_CMD_COMPONENT_ARM_DISARM, 1, 0)
                link.wait_until(lambda s: s.armed, what="the HEARTBEAT to report armed")
        result = link.command(_M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, 0, 0, alt)
        if result != _M.MAV_RESULT_ACCEPTED:
            why = link.recent_text()
            hint = (
                "" if link.state.armed else "; the vehicle must be armed in GUIDED (or use --arm)"
            )
            raise GcsError(
                f"NAV_TAKEOFF refused: {result_name(result)}" + (f" ({why})" if why else "") + hint
            )
        if not args.wait:
            print(f"takeoff to {alt:g} m accepted")
            return EXIT_OK
        target = alt - max(0.3, 0.05 * alt)
        link.wait_until(lambda s: s.rel_alt_m >= target, what=f"the vehicle to climb to {alt:g} m")
        print(f"reached {link.state.rel_alt_m:.1f} m")
    return EXIT_OK


def _mode_command(args: argparse.Namespace, command: int, expect: str) -> int:
    number = mode_number(expect)
    with VehicleLink.from_args(args) as link:
        link.require(command)
        link.wait_until(
            lambda s: s.custom_mode == number, what=f"the vehicle to report mode {expect}"
        )
        if not args.wait:
            print(f"mode {expect}")
            return EXIT_OK
        link.wait_until(lambda s: not s.armed, what="the vehicle to land and disarm")
        print(f"landed and disarmed at {link.state.rel_alt_m:.1f} m")
    return EXIT_OK


def _land(args: argparse.Namespace) -> int:
    return _mode_command(args, _M.MAV_CMD_NAV_LAND, "LAND")


def _rtl(args: argparse.Namespace) -> int:
    return _mode_command(args, _M.MAV_CMD_NAV_RETURN_TO_LAUNCH, "RTL")


def _goto(args: argparse.Namespace) -> int:
    lat, lon, alt = args.lat, args.lon, args.alt
    if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0):
        raise UsageError(
            f"latitude must be in [-90, 90] and longitude in [-180, 180]: {lat}, {lon}"
        )
    with VehicleLink.from_args(args) as link:
        result = link.command(
            _M.MAV_CMD_DO_REPOSITION,
            -1, _M.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE, 0, math.nan, lat, lon, alt,
            use_int=True, frame=_M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
        )  # fmt: skip
        if result == _M.MAV_RESULT_UNSUPPORTED:
            # older ArduCopter: a GUIDED position target (no ACK for setpoint messages)
            if link.state.custom_mode != mode_number("GUIDED"):
                raise GcsError("DO_REPOSITION unsupported and the vehicle is not in GUIDED")
            _send_global_target(link, lat, lon, alt)
        elif result != _M.MAV_RESULT_ACCEPTED:
            why = link.recent_text()
            raise GcsError(
                f"DO_REPOSITION refused: {result_name(result)}" + (f" ({why})" if why else "")
            )
        if not args.wait:
            print(f"going to {lat:.7f} {lon:.7f} at {alt:g} m")
            return EXIT_OK

        def there(s: Any) -> bool:
            pos = s.last.get("GLOBAL_POSITION_INT")
            if pos is None:
                return False
            d = horizontal_distance_m(pos.lat * 1e-7, pos.lon * 1e-7, lat, lon)
            slow = math.hypot(pos.vx, pos.vy) / 100.0 <= ARRIVED_SPEED_M_S
            return slow and d <= args.radius and abs(pos.relative_alt / 1000.0 - alt) <= args.radius

        link.wait_until(there, what=f"the vehicle to reach {lat:.7f} {lon:.7f} {alt:g} m")
        pos = link.state.last["GLOBAL_POSITION_INT"]
        d = horizontal_distance_m(pos.lat * 1e-7, pos.lon * 1e-7, lat, lon)
        print(f"arrived: {d:.1f} m from the target at {pos.relative_alt / 1000.0:.1f} m")
    return EXIT_OK


def _send_global_target(link: VehicleLink, lat: float, lon: float, alt: float) -> None:
    mask = 0b0000_1111_1111_1000  # position only
    link.conn.mav.set_position_target_global_int_send(
        0, link.target_system, link.target_component, _M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
        mask, int(round(lat * 1e7)), int(round(lon * 1e7)), alt, 0, 0, 0, 0, 0, 0, 0, 0,
    )  # fmt: skip


def _yaw(args: argparse.Namespace) -> int:
    heading = args.deg if args.relative else args.deg % 360.0
    if args.rate < 0:
        raise UsageError(f"--rate must be >= 0 deg/s, got {args.rate:g}")
    with VehicleLink.from_args(args) as link:
        att = link.wait_for("ATTITUDE", what="ATTITUDE telemetry")
        start_deg = math.degrees(att.yaw) % 360.0
        direction = (1 if heading >= 0 else -1) if args.relative else 0
        link.require(
            _M.MAV_CMD_CONDITION_YAW, abs(heading), args.rate, direction, 1 if args.relative else 0
        )
        target = (start_deg + heading) % 360.0 if args.relative else heading
        if not args.wait:
            print(f"yawing to {target:.1f} deg")
            return EXIT_OK

        def aligned(s: Any) -> bool:
            a = s.last.get("ATTITUDE")
            return a is not None and angle_error_deg(math.degrees(a.yaw), target) <= 3.0

        link.wait_until(aligned, what=f"the heading to reach {target:.1f} deg")
        print(f"heading {math.degrees(link.state.last['ATTITUDE'].yaw) % 360.0:.1f} deg")
    return EXIT_OK


def register(subparsers: Any) -> None:
    """Add the flying commands to the `gcs` command line."""

    def add(name: str, help_text: str, func: Any) -> argparse.ArgumentParser:
        p = subparsers.add_parser(name, help=help_text, description=help_text)
        add_connection_arguments(p)
        p.set_defaults(func=run_guarded(func))
        return p

    p = add("arm", "arm the motors (waits for the armed bit)", _arm)
    p.add_argument("--force", action="store_true", help="skip pre-arm checks (ArduPilot magic)")
    p = add("disarm", "disarm the motors (waits for the armed bit to clear)", _disarm)
    p.add_argument("--force", action="store_true", help="disarm even in flight")
    p = add("mode", "change flight mode (ArduCopter names: GUIDED, LOITER, RTL, ...)", _mode)
    p.add_argument("name", help="mode name, e.g. GUIDED")
    p = add("takeoff", "take off to ALT metres above home (GUIDED, armed)", _takeoff)
    p.add_argument("alt", type=finite_number, metavar="ALT", help="metres above home")
    p.add_argument("--wait", action="store_true", help="until the altitude is reached")
    p.add_argument("--arm", action="store_true", help="switch to GUIDED and arm first")
    p = add("land", "land here (mode LAND)", _land)
    p.add_argument("--wait", action="store_true", help="until landed and disarmed")
    p = add("rtl", "return to launch and land (mode RTL)", _rtl)
    p.add_argument("--wait", action="store_true", help="until landed and disarmed")
    p = add("goto", "fly to LAT LON at ALT metres above home (GUIDED)", _goto)
    p.add_argument("lat", type=finite_number, metavar="LAT", help="degrees")
    p.add_argument("lon", type=finite_number, metavar="LON", help="degrees")
    p.add_argument("alt", type=finite_number, metavar="ALT", help="metres above home")
    p.add_argument(
        "--wait", action="store_true", help="until within --radius of the target and stopped"
    )
    p.add_argument("--radius", type=finite_number, default=1.0, help="arrival radius, m")
    p = add("yaw", "turn to heading DEG (clockwise from north) in GUIDED", _yaw)
    p.add_argument("deg", type=finite_number, metavar="DEG", help="heading, degrees")
    p.add_argument("--rate", type=finite_number, default=0.0, help="deg/s (0 = default)")
    p.add_argument("--relative", action="store_true", help="DEG is a turn from the current heading")
    p.add_argument("--wait", action="store_true", help="until the heading is within 3 deg")
