"""`gcs demo paper`: fly the paper's demonstration against the running stack, then plot it.

The paper (Kisilowski 2020, §4) shows a simulated flight: climb and hold, yaw, pitch and roll
manoeuvres, and the controller's answer to a disturbance. This command flies the same programme
through MAVLink as any ground station would:

1. wait for the pre-arm checks, GUIDED, arm, take off to `--alt` and hold it (`--hold` s);
2. yaw: a GUIDED position target at the hover point with the heading turned by `--yaw` deg;
3. pitch, then roll: GUIDED attitude targets (SET_ATTITUDE_TARGET, thrust 0.5 = hold altitude)
   of `--tilt` deg for `--tilt-time` s each, then back to the position target;
4. disturbance: SIM_DIST_FX (the paper's W, body-forward force in N, eq. 8-9) set through the
   fcu's parameter link for `--dist-time` s during hover, then cleared;
5. LAND, wait for disarm; then the paper's figure set (`logs.plots.plot_recording`) from the
   stack's MCAP recording (`--record FILE`, default the newest file in `flights/`).

Every phase is timed in *sim* time (ATTITUDE.time_boot_ms), so the programme is the same at
`--speed 1` and `--speed max`; setpoints are streamed at `STREAM_HZ` of wall time. Each phase
prints what the vehicle did (altitude held, heading reached, largest tilt, displacement).
"""

from __future__ import annotations

import argparse
import math
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from gcs.connection import (
    EXIT_OK,
    GcsError,
    UsageError,
    VehicleLink,
    add_connection_arguments,
    mode_number,
    run_guarded,
)
from gcs.fly_commands import angle_error_deg, finite_number
from gcs.param_client import ParamClient

_M = mavlink2
STREAM_HZ = 25.0
POSITION_MASK = 0x9F8  # SET_POSITION_TARGET_LOCAL_NED: position + yaw (no velocity/accel/yaw rate)
ATTITUDE_MASK = 0b0000_0111  # SET_ATTITUDE_TARGET: attitude + thrust, body rates ignored
FLUSH_WAIT_S = 2.0  # the recorder flushes at least once a second


def quaternion_wxyz(roll_rad: float, pitch_rad: float, yaw_rad: float) -> list[float]:
    """ZYX Euler angles -> unit quaternion (w, x, y, z), body FRD -> world NED."""
    cr, sr = math.cos(roll_rad / 2), math.sin(roll_rad / 2)
    cp, sp = math.cos(pitch_rad / 2), math.sin(pitch_rad / 2)
    cy, sy = math.cos(yaw_rad / 2), math.sin(yaw_rad / 2)
    return [
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    ]


def newest_recording(folder: Path) -> Path:
    """The most recently modified `.mcap` in `folder`; GcsError if there is none."""
    files = (
        sorted(folder.glob("*.mcap"), key=lambda p: p.stat().st_mtime) if folder.is_dir() else []
    )
    if not files:
        raise GcsError(
            f"no recording in {folder}/ (start the stack with recording on, or pass --record FILE)"
        )
    return files[-1]


class DemoFlight:
    """The demonstration programme on one link; timing in the vehicle's sim time."""

    def __init__(self, link: VehicleLink, *, say: Callable[[str], None] = print) -> None:
        self.link = link
        self.say = say
        self.hover_ned_m = (0.0, 0.0, 0.0)
        self.hover_yaw_rad = 0.0

    # -- time and telemetry ------------------------------------------------------------------
    def sim_time_s(self) -> float:
        msgs = [self.link.state.last.get(k) for k in ("ATTITUDE", "GLOBAL_POSITION_INT")]
        stamps = [m.time_boot_ms for m in msgs if m is not None]
        return max(stamps) / 1000.0 if stamps else math.nan

    def run_for(self, sim_s: float, each: Callable[[], None] | None = None) -> list[Any]:
        """Read telemetry for `sim_s` of sim time, calling `each` at STREAM_HZ (wall)."""
        self.link.wait_for("ATTITUDE", what="ATTITUDE telemetry")
        start = self.sim_time_s()
        seen: list[Any] = []
        next_send = 0.0
        silent_since = time.monotonic()
        while self.sim_time_s() - start < sim_s:
            now = time.monotonic()
            if each is not None and now >= next_send:
                each()
                next_send = now + 1.0 / STREAM_HZ
            msg = self.link.recv(0.02)
            if msg is None:
                if time.monotonic() - silent_since > self.link.timeout_s:
                    raise GcsError("sim time stopped advancing (vehicle silent)")
                continue
            silent_since = time.monotonic()
            if msg.get_type() in ("ATTITUDE", "LOCAL_POSITION_NED", "GLOBAL_POSITION_INT"):
                seen.append(msg)
        return seen

    def local_ned(self) -> tuple[float, float, float]:
        m = self.link.wait_for("LOCAL_POSITION_NED", what="LOCAL_POSITION_NED")
        return (m.x, m.y, m.z)

    # -- setpoints -----------------------------------------------------------------------------
    def hold_position(self, yaw_rad: float | None = None) -> None:
        x, y, z = self.hover_ned_m
        yaw = self.hover_yaw_rad if yaw_rad is None else yaw_rad
        self.link.conn.mav.set_position_target_local_ned_send(
            0, self.link.target_system, self.link.target_component, _M.MAV_FRAME_LOCAL_NED,
            POSITION_MASK, x, y, z, 0, 0, 0, 0, 0, 0, yaw, 0,
        )  # fmt: skip

    def attitude(self, roll_rad: float, pitch_rad: float) -> None:
        q = quaternion_wxyz(roll_rad, pitch_rad, self.hover_yaw_rad)
        self.link.conn.mav.set_attitude_target_send(
            0, self.link.target_system, self.link.target_component, ATTITUDE_MASK, q, 0, 0, 0, 0.5
        )

    # -- phases --------------------------------------------------------------------------------
    def takeoff_and_hold(self, alt_m: float, hold_s: float) -> None:
        link = self.link
        bit = _M.MAV_SYS_STATUS_PREARM_CHECK
        link.wait_for(
            "SYS_STATUS",
            lambda m: m.onboard_control_sensors_health & bit,
            what="the pre-arm checks to pass (EKF, GPS)",
        )
        link.set_mode(mode_number("GUIDED"))
        link.require(_M.MAV_CMD_COMPONENT_ARM_DISARM, 1, 0)
        link.wait_until(lambda s: s.armed, what="armed")
        link.require(_M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, 0, 0, alt_m)
        t0 = self.sim_time_s()
        link.wait_until(lambda s: s.rel_alt_m >= alt_m - 0.3, what=f"the climb to {alt_m:g} m")
        self.say(f"climb: {alt_m:g} m reached after {self.sim_time_s() - t0:.1f} s")
        samples = self.run_for(hold_s)
        alts = [m.relative_alt / 1000.0 for m in samples if m.get_type() == "GLOBAL_POSITION_INT"]
        if alts:
            err = max(abs(a - alt_m) for a in alts)
            self.say(f"hold: {hold_s:g} s at {alt_m:g} m, largest altitude error {err:.2f} m")
        self.hover_ned_m = self.local_ned()
        self.hover_yaw_rad = link.wait_for("ATTITUDE", what="ATTITUDE").yaw

    def yaw_manoeuvre(self, yaw_deg: float, settle_s: float) -> None:
        target = self.hover_yaw_rad + math.radians(yaw_deg)
        samples = self.run_for(settle_s, lambda: self.hold_position(target))
        yaws = [math.degrees(m.yaw) for m in samples if m.get_type() == "ATTITUDE"]
        final = yaws[-1] if yaws else math.nan
        err = angle_error_deg(final, math.degrees(target))
        self.say(f"yaw: turned {yaw_deg:+g} deg, heading error after {settle_s:g} s {err:.1f} deg")
        self.hover_yaw_rad = target

    def tilt_manoeuvre(self, axis: str, tilt_deg: float, tilt_s: float, settle_s: float) -> None:
        tilt = math.radians(tilt_deg)
        roll, pitch = (tilt, 0.0) if axis == "roll" else (0.0, -tilt)  # nose down = forward
        samples = self.run_for(tilt_s, lambda: self.attitude(roll, pitch))
        angles = [
            math.degrees(m.roll if axis == "roll" else m.pitch)
            for m in samples
            if m.get_type() == "ATTITUDE"
        ]
        peak = max(angles, key=abs) if angles else math.nan
        self.hover_ned_m = (*self.local_ned()[:2], self.hover_ned_m[2])
        self.run_for(settle_s, self.hold_position)
        self.say(f"{axis}: {tilt_deg:g} deg target for {tilt_s:g} s, peak {peak:+.1f} deg")

    def disturbance(self, force_n: float, dist_s: float, settle_s: float) -> None:
        params = ParamClient(self.link)
        start = self.local_ned()
        result = params.set("SIM_DIST_FX", force_n)
        if not result.accepted:
            raise GcsError(f"SIM_DIST_FX refused: {result.reason}")
        try:
            samples = self.run_for(dist_s, self.hold_position)
        finally:
            params.set("SIM_DIST_FX", 0.0)
        moved = [
            math.dist((m.x, m.y, m.z), start)
            for m in samples
            if m.get_type() == "LOCAL_POSITION_NED"
        ]
        self.run_for(settle_s, self.hold_position)
        end = math.dist(self.local_ned(), self.hover_ned_m)
        self.say(
            f"disturbance: {force_n:g} N forward for {dist_s:g} s, largest displacement "
            f"{max(moved, default=math.nan):.2f} m, {end:.2f} m off the hover point after "
            f"{settle_s:g} s"
        )

    def land(self) -> None:
        self.link.set_mode(mode_number("LAND"))
        self.link.wait_until(lambda s: not s.armed, what="landing and disarm")
        self.say("land: landed and disarmed")


def _paper(args: argparse.Namespace) -> int:
    for name in ("alt", "hold", "tilt_time", "dist_time"):
        if not getattr(args, name) > 0:
            raise UsageError(f"--{name.replace('_', '-')} must be > 0")
    if not 0 < args.tilt <= 30:
        raise UsageError(f"--tilt must be in (0, 30] deg, got {args.tilt:g}")
    record = Path(args.record) if args.record else None
    if record is not None and not record.is_file():
        raise GcsError(f"{record}: no such recording")
    with VehicleLink.from_args(args) as link:
        if link.state.armed:
            raise GcsError("the vehicle is already armed: land it first")
        demo = DemoFlight(link)
        demo.takeoff_and_hold(args.alt, args.hold)
        demo.yaw_manoeuvre(args.yaw, args.settle)
        demo.tilt_manoeuvre("pitch", args.tilt, args.tilt_time, args.settle)
        demo.tilt_manoeuvre("roll", args.tilt, args.tilt_time, args.settle)
        demo.disturbance(args.force, args.dist_time, args.settle)
        demo.land()
    if args.no_plots:
        return EXIT_OK
    time.sleep(FLUSH_WAIT_S)  # let the fcu's recorder flush the landing
    path = record or newest_recording(Path(args.flights_dir))
    return _plot(path, Path(args.out) if args.out else None)


def _plot(path: Path, out: Path | None) -> int:
    from logs.plots import plot_recording  # matplotlib only when plotting
    from logs.reader import RecordingError, open_recording

    out_dir = out or path.with_name(path.stem + "_paper")
    try:
        report = plot_recording(open_recording(path), out_dir)
    except (RecordingError, OSError, ValueError) as exc:
        raise GcsError(f"{path}: cannot plot: {exc}") from None
    for written in report.written:
        print(written)
    for name, why in report.skipped.items():
        print(f"skipped {name}: {why}")
    if not report.written:
        raise GcsError(f"{path}: no figure could be drawn")
    print(f"{len(report.written)} figures in {out_dir} (from {path})")
    return EXIT_OK


def register(subparsers: Any) -> None:
    """Add `demo paper` to the `gcs` command line."""
    p = subparsers.add_parser("demo", help="guided tours against the running stack")
    sub = p.add_subparsers(dest="demo_command", metavar="DEMO")
    sub.required = True
    q = sub.add_parser(
        "paper",
        help="fly the paper's demonstration (climb, hold, yaw, pitch, roll, disturbance) "
        "and draw its figures",
        description=__doc__.split("\n\n")[1] if __doc__ else None,
    )
    add_connection_arguments(q)
    q.add_argument("--alt", type=finite_number, default=10.0, help="hover altitude, m")
    q.add_argument("--hold", type=finite_number, default=8.0, help="hold time, s (sim)")
    q.add_argument("--yaw", type=finite_number, default=90.0, help="yaw turn, deg")
    q.add_argument("--tilt", type=finite_number, default=10.0, help="pitch/roll target, deg")
    q.add_argument("--tilt-time", type=finite_number, default=2.0, help="s (sim) per tilt")
    q.add_argument("--settle", type=finite_number, default=5.0, help="s (sim) after each step")
    q.add_argument("--force", type=finite_number, default=3.0, help="disturbance SIM_DIST_FX, N")
    q.add_argument("--dist-time", type=finite_number, default=3.0, help="disturbance s (sim)")
    q.add_argument(
        "--record", metavar="FILE", help="the stack's MCAP (default: newest in flights/)"
    )
    q.add_argument("--flights-dir", default="flights", help="where the stack records")
    q.add_argument("--out", metavar="DIR", help="figure folder (default RECORD_paper)")
    q.add_argument("--no-plots", action="store_true", help="fly only")
    q.set_defaults(func=run_guarded(_paper))
