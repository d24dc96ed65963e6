"""`sim` command line: serve the HIL lockstep simulator, list airframes, linearize about hover.

    sim [serve] [--airframe NAME|FILE] [--port 4560] [--unix PATH] [--speed 1|N|max] ...
    sim airframes
    sim linearize --airframe NAME [--out fig.png]
    sim json [--port 9002] [--airframe NAME] [--home LAT,LON,ALT] [--speed 1|N|max]  (ArduPilot)

`--stop-at S` (parameter SIM_STOP_AT): pause the world like Gazebo's pause, at an exact sim time.
The sim takes no step after sim time S (the last HIL_SENSOR has time_usec = S) but keeps
answering PARAM_*; setting SIM_STOP_AT to a later time, or 0, resumes. With a lockstep autopilot
that forwards PARAM_SET of SIM_* names (ours does), a test can stop at t, send GCS commands,
and resume: the commands take effect at exactly t and the flight is bit-identical run to run.

Bad arguments exit with status 2 and a one-line reason; SIGINT/SIGTERM end `serve` with 0.
"""

from __future__ import annotations

import argparse
import math
import sys
import warnings
from collections.abc import Sequence

import numpy as np

from sim.geo import CMAC_HOME, GeoPoint, parse_home
from sim.pacing import PacedClock, parse_speed
from sim.sensors import SensorConfig, SensorSuite
from sim.sim_params import STOP_AT_MAX_S, SimParams
from sim.world import SimWorld, step_us_for_rate, substeps_per_step

SUBCOMMANDS = ("serve", "airframes", "linearize", "json")
DEFAULT_AIRFRAME = "kisilowski2020"


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not (math.isfinite(value) and value > 0.0):
        raise argparse.ArgumentTypeError(f"must be > 0, got {text!r}")
    return value


def _nonneg_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not (math.isfinite(value) and value >= 0.0):
        raise argparse.ArgumentTypeError(f"must be >= 0, got {text!r}")
    return value


def _stop_at(text: str) -> float:
    value = _nonneg_float(text)
    if value > STOP_AT_MAX_S:
        raise argparse.ArgumentTypeError(f"must be <= {STOP_AT_MAX_S:g} s, got {text!r}")
    return value


def _finite_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"must be finite, got {text!r}")
    return value


def _port(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a port number: {text!r}") from None
    if not 0 <= value <= 65535:
        raise argparse.ArgumentTypeError(f"port must be 0..65535, got {value}")
    return value


def _speed(text: str) -> float | None:
    try:
        return parse_speed(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _home(text: str) -> GeoPoint:
    try:
        return parse_home(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _gust(text: str) -> tuple[float, float, float]:
    parts = text.split(",")
    try:
        values = [float(p) for p in parts]
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"gust must be SPEED_M_S,DURATION_S,START_S numbers, got {text!r}"
        ) from None
    if len(values) != 3 or not all(math.isfinite(v) for v in values):
        raise argparse.ArgumentTypeError(f"gust must be SPEED_M_S,DURATION_S,START_S, got {text!r}")
    speed, duration, start = values
    if duration <= 0.0 or start < 0.0:
        raise argparse.ArgumentTypeError(f"gust duration must be > 0 and start >= 0, got {text!r}")
    return speed, duration, start


def build_parser() -> argparse.ArgumentParser:
    """The argparse tree of `sim` (serve is the default subcommand)."""
    parser = argparse.ArgumentParser(
        prog="sim",
        description="quadsitl simulator: paper-based quadcopter physics behind a PX4 "
        "simulator_mavlink HIL lockstep server. Without a subcommand, runs `serve`.",
        epilog="serve --stop-at S: pause the world like Gazebo's pause, at an exact sim time: "
        "after sim time S no step is taken (the last HIL_SENSOR has time_usec = S), the sim "
        "keeps answering PARAM_*, and PARAM_SET SIM_STOP_AT to a later time (or 0) resumes. "
        "See `sim serve --help` for every option.",
    )
    sub = parser.add_subparsers(dest="command", metavar="{serve,airframes,linearize,json}")

    serve = sub.add_parser("serve", help="run the HIL lockstep server (default)")
    serve.add_argument("--airframe", default=DEFAULT_AIRFRAME, help="preset name or TOML file")
    serve.add_argument(
        "--force-airframe", action="store_true", help="load an implausible airframe anyway"
    )
    serve.add_argument(
        "--home",
        type=_home,
        default=GeoPoint(*CMAC_HOME),
        metavar="LAT,LON,ALT",
        help="home position: deg, deg, m AMSL (default ArduPilot CMAC %(default)s)",
    )
    serve.add_argument(
        "--spawn-alt", type=_nonneg_float, default=0.0, metavar="M", help="start height above home"
    )
    serve.add_argument(
        "--spawn-motors",
        choices=("hover", "stopped"),
        default="hover",
        help="rotor speed at a mid-air spawn: trimmed for hover (default) or stopped",
    )
    serve.add_argument("--seed", type=int, default=0, help="seed of every random process")
    serve.add_argument(
        "--speed", type=_speed, default=1.0, metavar="1|N|max", help="real-time factor or max"
    )
    serve.add_argument(
        "--pace-quantum-ms",
        type=_nonneg_float,
        default=10.0,
        metavar="MS",
        help="paced speeds: run the steps of each MS of sim time back to back, then sleep "
        "(one wake-up per quantum; sim time leads the wall by < MS); 0 = pace every step",
    )
    serve.add_argument(
        "--stop-at",
        type=_stop_at,
        default=0.0,
        metavar="S",
        help="pause the world like Gazebo's pause, at an exact sim time: hold after sim time S "
        "(s; 0 = never) while still answering PARAM_*; PARAM_SET SIM_STOP_AT later or 0 resumes",
    )
    serve.add_argument("--bind", default="127.0.0.1", help="listen address (default loopback)")
    serve.add_argument("--port", type=_port, default=4560, help="TCP port; 0 = pick a free one")
    serve.add_argument(
        "--unix",
        metavar="PATH",
        default=None,
        help="also listen on a Unix-domain stream socket at PATH (same protocol; the first "
        "autopilot on either is served; removed at exit; a non-socket PATH is refused)",
    )
    serve.add_argument(
        "--physics-rate",
        type=_positive_float,
        default=1000.0,
        metavar="HZ",
        help="RK4 rate, rounded up to whole sub-steps per sensor step",
    )
    serve.add_argument(
        "--sensor-rate",
        type=_positive_float,
        default=400.0,
        metavar="HZ",
        help="HIL_SENSOR (lockstep step, IMU) rate",
    )
    serve.add_argument("--baro-rate", type=_positive_float, default=50.0, metavar="HZ")
    serve.add_argument("--mag-rate", type=_positive_float, default=100.0, metavar="HZ")
    serve.add_argument("--gps-rate", type=_positive_float, default=10.0, metavar="HZ")
    serve.add_argument(
        "--truth-rate",
        type=_positive_float,
        default=100.0,
        metavar="HZ",
        help="HIL_STATE_QUATERNION rate",
    )
    serve.add_argument("--gps-lag-ms", type=_nonneg_float, default=120.0, metavar="MS")
    serve.add_argument(
        "--ideal-sensors", action="store_true", help="no sensor noise, bias or drift"
    )
    serve.add_argument("--wind-speed", type=_nonneg_float, default=0.0, metavar="M_S")
    serve.add_argument(
        "--wind-dir",
        type=_finite_float,
        default=0.0,
        metavar="DEG",
        help="direction the wind comes from, deg (0 = north)",
    )
    serve.add_argument(
        "--turbulence",
        type=_nonneg_float,
        default=0.0,
        metavar="M_S",
        help="Dryden turbulence intensity",
    )
    serve.add_argument(
        "--gust",
        type=_gust,
        action="append",
        default=[],
        metavar="SPEED,DURATION,START",
        help="1-cosine gust along the wind direction (m/s, s, s); repeatable",
    )
    serve.add_argument("--rig", choices=("roll", "pitch", "yaw"), help="one-axis test rig")
    serve.add_argument(
        "--reset-on-connect",
        action="store_true",
        help="put the vehicle back at the spawn point when an autopilot (re)connects",
    )
    serve.add_argument("--sysid", type=int, default=1, help="MAVLink system id of the sim")
    serve.add_argument("--compid", type=int, default=51, help="MAVLink component id of the sim")

    sub.add_parser("airframes", help="list airframe presets with mass and hover throttle")

    # ---- `sim json`: ArduPilot's JSON SITL interface (sim/json_server.py) ----------------
    js = sub.add_parser(
        "json", help="serve ArduPilot's JSON SITL interface (arducopter --model JSON)"
    )
    js.add_argument("--airframe", default=DEFAULT_AIRFRAME, help="preset name or TOML file")
    js.add_argument("--force-airframe", action="store_true")
    js.add_argument("--home", type=_home, default=GeoPoint(*CMAC_HOME), metavar="LAT,LON,ALT")
    js.add_argument("--speed", type=_speed, default=1.0, metavar="1|N|max")
    js.add_argument("--bind", default="127.0.0.1", help="listen address (default loopback)")
    js.add_argument("--port", type=_port, default=9002, help="UDP port; 0 = pick a free one")
    js.add_argument("--seed", type=int, default=0, help="seed of every random process")
    js.add_argument("--spawn-alt", type=_nonneg_float, default=0.0, metavar="M")
    js.add_argument("--spawn-motors", choices=("hover", "stopped"), default="hover")
    js.add_argument("--physics-rate", type=_positive_float, default=1000.0, metavar="HZ")

    lin = sub.add_parser("linearize", help="A, B about hover and the impulse comparison")
    lin.add_argument("--airframe", default=DEFAULT_AIRFRAME, help="preset name or TOML file")
    lin.add_argument("--force-airframe", action="store_true")
    lin.add_argument(
        "--channel",
        default="roll",
        choices=("thrust", "roll", "pitch", "yaw"),
        help="input channel of the impulse",
    )
    lin.add_argument("--amplitude", type=_finite_float, default=0.05, help="impulse amplitude")
    lin.add_argument("--duration", type=_positive_float, default=2.0, metavar="S")
    lin.add_argument("--out", metavar="PNG", help="write the comparison plot here")
    return parser


def _load_airframe(name: str, force: bool):
    from sim.physics import AirframeError, load_airframe

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            airframe = load_airframe(name, force=force)
        except (AirframeError, FileNotFoundError, OSError) as exc:
            raise SystemExit(f"sim: error: airframe: {exc}") from None
    for w in caught:
        print(f"sim: warning: {w.message}", file=sys.stderr, flush=True)
    return airframe


def _fail(message: str) -> int:
    print(f"sim: error: {message}", file=sys.stderr, flush=True)
    return 2


def cmd_serve(args: argparse.Namespace) -> int:
    """Build the world and serve autopilots until SIGINT/SIGTERM."""
    from sim.hil_messages import HilEncoder
    from sim.hil_server import HilServer, HilSession, StreamRates
    from sim.physics import VehicleModel
    from sim.wind_params import WindBinding

    try:
        step_us = step_us_for_rate(args.sensor_rate)
        substeps = substeps_per_step(args.physics_rate, step_us)
        encoder = HilEncoder(args.sysid, args.compid)
        rates = StreamRates(truth_hz=args.truth_rate)
        base = SensorConfig.noiseless() if args.ideal_sensors else SensorConfig()
        from dataclasses import replace

        sensor_config = replace(
            base,
            imu=replace(base.imu, rate_hz=args.sensor_rate),
            baro=replace(base.baro, rate_hz=args.baro_rate),
            mag=replace(base.mag, rate_hz=args.mag_rate),
            gps=replace(base.gps, rate_hz=args.gps_rate, lag_ms=args.gps_lag_ms),
        )
    except ValueError as exc:
        return _fail(str(exc))
    try:
        airframe = _load_airframe(args.airframe, args.force_airframe)
    except SystemExit as exc:
        print(exc, file=sys.stderr, flush=True)
        return 2
    physics_rate_hz = substeps / (step_us * 1e-6)
    wind = WindBinding(gusts=tuple(args.gust))
    params = SimParams(
        {
            "SIM_WIND_SPD": args.wind_speed,
            "SIM_WIND_DIR": args.wind_dir % 360.0,
            "SIM_WIND_TURB": args.turbulence,
            "SIM_SPEEDUP": 0.0 if args.speed is None else args.speed,
            "SIM_STOP_AT": args.stop_at,
        }
    )
    try:
        model = VehicleModel(
            airframe,
            wind=wind.config(params),
            seed=args.seed,
            spawn_alt_m=args.spawn_alt,
            physics_rate_hz=physics_rate_hz,
            rig_axis=args.rig,
        )
    except ValueError as exc:
        return _fail(str(exc))
    wind.model = model
    sensors = SensorSuite(sensor_config, np.random.default_rng([args.seed, 0x5E45]), args.home)
    from sim.world import sensor_param_values

    for name, value in sensor_param_values(sensors).items():
        params.set(name, value)
    world = SimWorld(
        model,
        sensors,
        step_us=step_us,
        params=params,
        spawn_alt_m=args.spawn_alt,
        spawn_motors_stopped=args.spawn_motors == "stopped",
        apply_wind=wind.apply,
    )
    session = HilSession(world, encoder=encoder, rates=rates)
    if args.unix is not None and not args.unix.strip():
        return _fail("--unix needs a path")
    try:
        server = HilServer(
            session,
            bind=args.bind,
            port=args.port,
            unix_path=args.unix,
            speed=args.speed,
            # --speed max: the exact per-step clock, as before (it paces the real-time stream
            # while no autopilot answers in lockstep); quanta are for paced speeds
            clock=PacedClock(1.0, quantum_us=0)
            if args.speed is None
            else PacedClock(args.speed, quantum_us=round(args.pace_quantum_ms * 1000.0)),
            reset_on_connect=args.reset_on_connect,
        )
    except ValueError as exc:
        return _fail(f"--unix: {exc}")
    except OSError as exc:
        where = f"{args.bind}:{args.port}" + (f" and unix:{args.unix}" if args.unix else "")
        return _fail(f"cannot listen on {where}: {exc.strerror or exc}")
    server.install_signal_handlers()
    print(
        f"sim: airframe {airframe.name} (frame {airframe.frame}), {1e6 / step_us:g} Hz steps "
        f"x {substeps} RK4 sub-steps ({physics_rate_hz:g} Hz physics), "
        f"speed {'max' if args.speed is None else args.speed}"
        + (f", holds at t={args.stop_at:g} s (SIM_STOP_AT)" if args.stop_at > 0.0 else ""),
        file=sys.stderr,
        flush=True,
    )
    server.announce()
    server.serve_forever()
    return 0


def cmd_airframes(args: argparse.Namespace) -> int:
    """Print every preset with its mass and hover throttle."""
    from sim.physics import AirframeError, VehicleModel, list_airframes, load_airframe

    print(f"{'airframe':<24} {'frame':<5} {'mass kg':>8} {'hover thr':>9}  notes")
    for name in list_airframes():
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            try:
                airframe = load_airframe(name)
                note = ""
            except AirframeError:
                airframe = load_airframe(name, force=True)
                note = "implausible: needs --force-airframe"
            hover = VehicleModel(airframe).hover_throttle()
        print(f"{name:<24} {airframe.frame:<5} {airframe.mass_kg:>8.3f} {hover:>9.3f}  {note}")
    return 0


def cmd_linearize(args: argparse.Namespace) -> int:
    """Print A and B about hover and the linear vs nonlinear impulse comparison."""
    from sim.physics import impulse_response_comparison, linearize_hover

    try:
        airframe = _load_airframe(args.airframe, args.force_airframe)
    except SystemExit as exc:
        print(exc, file=sys.stderr, flush=True)
        return 2
    a, b, _x0, u0 = linearize_hover(airframe)
    np.set_printoptions(precision=4, suppress=True, linewidth=160)
    from sim.physics.linearize import STATE_NAMES

    print(f"airframe {airframe.name}: hover input u0 = {np.asarray(u0)}")
    print("states: " + " ".join(STATE_NAMES) + "; inputs: ESC command of motors 1..4")
    print(f"A ({a.shape[0]}x{a.shape[1]}):\n{a}")
    print(f"B ({b.shape[0]}x{b.shape[1]}):\n{b}")
    result = impulse_response_comparison(airframe, args.channel, args.amplitude, args.duration)
    summary = getattr(result, "summary", None)
    print(summary() if callable(summary) else result)
    if args.out:
        from sim.physics import render_impulse_comparison

        render_impulse_comparison(result, args.out)
        print(f"wrote {args.out}")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the `sim` console script and `python -m sim`."""
    args_list = list(sys.argv[1:] if argv is None else argv)
    if not args_list or (args_list[0] not in SUBCOMMANDS and args_list[0] not in ("-h", "--help")):
        args_list.insert(0, "serve")
    parser = build_parser()
    args = parser.parse_args(args_list)
    if args.command == "airframes":
        return cmd_airframes(args)
    if args.command == "linearize":
        return cmd_linearize(args)
    if args.command == "json":
        from sim.json_server import cmd_json

        return cmd_json(args)
    return cmd_serve(args)


if __name__ == "__main__":
    raise SystemExit(main())
