"""One headless flight in-process: sim world + fcu autopilot in lockstep, no sockets.

This module is the ONE documented exception to "sim, fcu and gcs never import each other":
a batch sweep flies thousands of short flights, and running each as three processes talking
MAVLink over loopback would cost more than the flights. So here the sim core (`sim.world`
`SimWorld`: `VehicleModel` physics + `SensorSuite`, with its divergence guard) feeds the fcu core
(`fcu.core.Autopilot`) directly at 400 Hz, the way the HIL link would (same SI samples, same
lockstep order: physics step, sample, one control cycle), at `--speed max` by construction.
Nothing else in `gcs` imports sim or fcu; only `gcs.sweep.flight` does, and only their
public APIs, so core speed-ups reach the sweep for free.

`run_flight(RunSpec) -> RunResult` is a pure function of the run spec (parameters, flight
script, seed): no wall clock, no global RNG, no file I/O, so the same run gives bit-identical
metrics in this process, a worker process or a Ray task on the same platform.
"""

from __future__ import annotations

import functools
import math
import warnings
from dataclasses import dataclass, field, fields, replace

import numpy as np

from fcu.core import Autopilot, CommandResult, CopterMode, ParameterStore
from fcu.core.mission import MissionItem, MissionType
from fcu.core.sensors import (
    make_baro_sample,
    make_battery_sample,
    make_gps_sample,
    make_imu_sample,
    make_mag_sample,
    make_sensor_frame,
    make_truth_sample,
)
from gcs.sweep import metrics as M
from gcs.sweep.scripts import Script, build_script
from gcs.sweep.spec import RunSpec, Value
from sim.geo import CMAC_HOME, GeoPoint
from sim.physics import Airframe, AirframeError, Gust, VehicleModel, WindConfig, load_airframe
from sim.sensors import SensorConfig, SensorSuite
from sim.world import SimWorld

LOOP_HZ = 400
STEP_US = 1_000_000 // LOOP_HZ
DT_S = STEP_US * 1e-6
READY_CHECK_STEPS = 40  # test pre-arm readiness every 0.1 s of sim time
BATTERY_PERIOD_US = 100_000  # battery sample to the fcu at 10 Hz, as the HIL link does
SENSOR_RNG_OFFSET = 1000  # sensor generator seed = run seed + 1000 (physics uses the seed)
RELATIVE_ALT_FRAMES = frozenset({3, 6, 10, 11})  # *_RELATIVE_ALT(_INT) and terrain frames
AMSL_FRAMES = frozenset({0, 5})
NOISE_FIELD_WORDS = ("noise", "bias", "walk", "vib", "drift")
STEP_TAIL_S = 1.0  # the step's final value is the mean of its last second


@dataclass(slots=True)
class RunResult:
    """Outcome of one run: its identity, metrics (see `metrics.METRIC_NAMES`), and why it failed.

    `error` is "" for a flown run; otherwise the run could not be set up or flown (bad
    parameter value, estimator never ready, a command refused) and metrics are NaN. `series`
    holds the recorded arrays (script time `t_s`, `pos_ned_m`, ...) when the run asked for them.
    """

    run_id: int
    seed: int
    params: tuple[tuple[str, Value], ...]
    metrics: dict[str, float | bool | str]
    error: str = ""
    series: dict[str, np.ndarray] | None = field(default=None, compare=False)

    def param(self, name: str, default: Value | None = None) -> Value | None:
        """Value of run parameter `name`, or `default`."""
        return dict(self.params).get(name, default)


# ---- validation used by gcs.sweep.spec ---------------------------------------------------------
def check_fcu_param(name: str, value: float) -> str | None:
    """Why `value` is not acceptable for fcu parameter `name` (unknown, out of range, not an
    integer for an integer parameter), or None."""
    if name not in _default_store():
        return f"unknown fcu parameter {name!r}"
    try:
        ParameterStore().set(name, value, save=False)
    except ValueError as exc:
        text = str(exc)
        return text.removeprefix(f"{name}: ")
    return None


def check_airframe(name: str) -> str | None:
    """Why airframe `name` (preset or TOML path) cannot be loaded, or None."""
    try:
        _airframe(name)
    except (AirframeError, OSError, ValueError) as exc:
        return str(exc)
    return None


@functools.cache
def _default_store() -> ParameterStore:
    return ParameterStore()


@functools.cache
def _airframe(name: str) -> Airframe:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return load_airframe(name)


# ---- building the vehicle ----------------------------------------------------------------------
def build_airframe(run: RunSpec) -> Airframe:
    """The run's airframe: preset `airframe` with `mass_kg` or `mass_scale` (inertia kept)."""
    af = _airframe(str(run.param("airframe", "kisilowski2020")))
    mass = run.param("mass_kg")
    scale = run.param("mass_scale")
    if mass is not None:
        af = replace(af, mass_kg=float(mass))
    elif scale is not None:
        af = replace(af, mass_kg=af.mass_kg * float(scale))
    return af


def build_wind(run: RunSpec, *, gust_offset_s: float | None = None) -> WindConfig:
    """Steady wind, Dryden turbulence and, given the script's start in sim time
    `gust_offset_s`, the run's gust (its `gust_start_s` counts from the script start)."""
    steady = tuple(float(run.param(k, 0.0)) for k in ("wind_n_m_s", "wind_e_m_s", "wind_d_m_s"))
    peak = tuple(float(run.param(k, 0.0)) for k in ("gust_n_m_s", "gust_e_m_s", "gust_d_m_s"))
    gusts: tuple[Gust, ...] = ()
    if gust_offset_s is not None and any(v != 0.0 for v in peak):
        gusts = (
            Gust(
                start_s=float(run.param("gust_start_s", 0.0)) + gust_offset_s,
                duration_s=float(run.param("gust_duration_s", 2.0)),
                peak_ned_m_s=peak,  # type: ignore[arg-type]
            ),
        )
    return WindConfig(
        steady_ned_m_s=steady,  # type: ignore[arg-type]
        gusts=gusts,
        turbulence_w20_m_s=float(run.param("turbulence_w20_m_s", 0.0)),
    )


def scaled_sensor_config(scale: float) -> SensorConfig:
    """Default sensor models with every noise, bias, walk, vibration and drift sigma x `scale`."""
    base = SensorConfig()
    if scale == 1.0:
        return base
    parts = {}
    for f in fields(base):
        sub = getattr(base, f.name)
        changes = {
            g.name: getattr(sub, g.name) * scale
            for g in fields(sub)
            if any(w in g.name for w in NOISE_FIELD_WORDS)
            and "tau" not in g.name
            and isinstance(getattr(sub, g.name), float)
        }
        parts[f.name] = replace(sub, **changes)
    return SensorConfig(**parts)


# ---- the flight ----------------------------------------------------------------------------
class _Flight:
    """Sim world + autopilot of one run, stepped together (internal to `run_flight`)."""

    def __init__(self, run: RunSpec, script: Script) -> None:
        self.run = run
        self.script = script
        af = build_airframe(run)
        home = GeoPoint(*CMAC_HOME)
        if script.mission is not None and script.mission.home is not None:
            home = GeoPoint(*script.mission.home)
        self.model = VehicleModel(af, seed=run.seed, wind=build_wind(run), spawn_alt_m=0.0)
        cfg = scaled_sensor_config(float(run.param("sensor_noise_scale", 1.0)))
        rng = np.random.default_rng(run.seed + SENSOR_RNG_OFFSET)
        self.sensors = SensorSuite(cfg, rng, home)
        self.world = SimWorld(self.model, self.sensors, step_us=STEP_US, on_divergence=None)
        self.params = ParameterStore()
        f = self.sensors.mag_field_ned_gauss
        self.params.set("COMPASS_DEC", math.atan2(float(f[1]), float(f[0])), save=False)
        for name, value in run.params:
            if name.isupper():
                self.params.set(name, float(value), save=False)
        self.truth_on = self.params.get("AHRS_EKF_TYPE") == 10
        self.ap = Autopilot(self.params, frame="+" if af.frame == "+" else "X")
        self.cmd: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0)
        self.state = self.world.state

    def step(self) -> None:
        """One 2.5 ms lockstep cycle: physics + sensors (sim), then one control cycle (fcu)."""
        state, r = self.world.step(self.cmd)
        self.state = state
        t = self.world.time_us
        # the samples are built positionally (fcu.core.sensors.make_*: the same frozen
        # records without the dataclass __init__, a few µs per cycle less)
        gps = None
        if r.gps_updated and r.gps is not None:
            g = r.gps
            gps = make_gps_sample(g.measured_at_us, g.fix_type, g.lat_deg, g.lon_deg,
                                  g.alt_amsl_m, g.vel_ned_m_s, g.eph_m, g.epv_m,
                                  g.satellites)  # fmt: skip
        truth = None
        if self.truth_on:
            geo = self.sensors.frame.ned_to_geodetic(state.pos_ned_m)
            truth = make_truth_sample(
                t,
                tuple(float(v) for v in state.q_wxyz),
                tuple(float(v) for v in state.omega_frd_rad_s),
                geo.lat_deg,
                geo.lon_deg,
                geo.alt_amsl_m,
                tuple(float(v) for v in state.vel_ned_m_s),
                tuple(float(v) for v in state.specific_force_frd_m_s2),
            )
        battery = baro = mag = None
        if t % BATTERY_PERIOD_US == 0:
            battery = make_battery_sample(
                t,
                float(state.battery_voltage_v),
                float(state.battery_current_a),
                100.0 * float(state.battery_soc),
            )
        if r.baro_updated:
            baro = make_baro_sample(t, r.baro.pressure_pa, r.baro.temperature_c)
        if r.mag_updated:
            mag = make_mag_sample(t, r.mag.field_frd_gauss)
        imu = make_imu_sample(t, r.imu.accel_frd_m_s2, r.imu.gyro_frd_rad_s)
        frame = make_sensor_frame(t, imu, baro, mag, gps, battery, truth)
        self.cmd = self.ap.step(frame).motor_cmd_norm

    def ready(self) -> bool:
        """Pre-arm checks pass and the attitude estimate has settled (> 2 s old)."""
        ap = self.ap
        return (
            ap.status.health.horiz_pos_ok
            and ap.estimator.attitude.age_s > 2.0
            and not ap.prearm_failures()
        )

    def execute(self, kind: str, args: tuple[float, ...]) -> str:
        """Apply one script command; returns "" or why the autopilot refused it."""
        ap = self.ap
        if kind == "guided":
            res = ap.set_mode(CopterMode.GUIDED)
        elif kind == "arm":
            res = ap.arm()
        elif kind == "takeoff":
            res = ap.takeoff(args[0])
        elif kind == "goto":
            yaw = None if math.isnan(args[3]) else args[3]
            res = ap.set_guided_position((args[0], args[1], args[2]), yaw)
        elif kind == "land":
            res = ap.set_mode(CopterMode.LAND)
        elif kind == "mission":
            plan = self.script.mission
            assert plan is not None
            items = [
                MissionItem(c, fr, p1, p2, p3, p4, x, y, z, ac)
                for c, fr, p1, p2, p3, p4, x, y, z, ac in plan.items
            ]
            result = ap.replace_plan(MissionType.MISSION, items)
            return "" if int(result) == 0 else f"mission upload refused ({result!r})"
        elif kind == "start_mission":
            res = ap.start_mission()
        else:
            return f"unknown script command {kind!r}"
        if res is CommandResult.ACCEPTED:
            return ""
        texts = "; ".join(t for _, t in ap.drain_statustext())
        return f"{kind} refused ({res.name}){': ' + texts if texts else ''}"

    def mission_target(self, seq: int, last: np.ndarray) -> np.ndarray:
        """NED position (m, from home) of mission item `seq` (1..N), or `last` if it has none."""
        plan = self.script.mission
        if plan is None or not 1 <= seq <= len(plan.items):
            return last
        cmd, frame, *_, x, y, z, _ac = plan.items[seq - 1]
        home = self.sensors.home
        if cmd == 22:  # NAV_TAKEOFF: climb over the current spot
            n, e = (last[0], last[1]) if np.all(np.isfinite(last)) else (0.0, 0.0)
            return np.array([n, e, -z])
        if cmd == 20:  # NAV_RETURN_TO_LAUNCH
            return np.array([0.0, 0.0, 0.0])
        if frame not in RELATIVE_ALT_FRAMES | AMSL_FRAMES:
            return last
        alt = z if frame in AMSL_FRAMES else home.alt_amsl_m + z
        if x == 0.0 and y == 0.0:
            if not np.all(np.isfinite(last)):
                return last
            down = 0.0 if cmd == 21 else -(alt - home.alt_amsl_m)
            return np.array([last[0], last[1], down])
        ned = self.sensors.frame.geodetic_to_ned(GeoPoint(x, y, alt))
        if cmd == 21:  # NAV_LAND at a location: the target is the ground there
            ned = np.array([ned[0], ned[1], 0.0])
        return np.asarray(ned, dtype=float)


def _nan_metrics() -> dict[str, float | bool | str]:
    out: dict[str, float | bool | str] = {name: math.nan for name in M.METRIC_NAMES}
    out["crash"] = False
    out["crash_reason"] = ""
    return out


def run_flight(run: RunSpec) -> RunResult:
    """Fly one run headless and measure it (see `metrics` for each metric's definition).

    Pure function of `run`: same RunSpec -> bit-identical RunResult on any backend (same
    platform). Never raises for a bad run: the reason goes to `RunResult.error`.
    """
    try:
        script = build_script(run.flight)
        flight = _Flight(run, script)
    except (ValueError, TypeError, AirframeError) as exc:
        return RunResult(run.run_id, run.seed, run.params, _nan_metrics(), f"setup: {exc}")
    try:
        return _fly(run, script, flight)
    except Exception as exc:  # a fault in a core must cost one row, not the whole sweep
        why = f"flight: {type(exc).__name__}: {exc}"
        return RunResult(run.run_id, run.seed, run.params, _nan_metrics(), why)


def _fly(run: RunSpec, script: Script, fl: _Flight) -> RunResult:
    f = run.flight
    ready_steps = round(f.ready_timeout_s * LOOP_HZ)
    for i in range(ready_steps):
        fl.step()
        if (i + 1) % READY_CHECK_STEPS == 0 and fl.ready():
            break
    else:
        why = "; ".join(fl.ap.prearm_failures()) or "attitude not settled"
        return RunResult(
            run.run_id,
            run.seed,
            run.params,
            _nan_metrics(),
            f"estimator not ready after {f.ready_timeout_s:g} s: {why}",
        )
    if any(run.param(k, 0.0) != 0.0 for k in ("gust_n_m_s", "gust_e_m_s", "gust_d_m_s")):
        fl.model.set_wind(build_wind(run, gust_offset_s=fl.model.time_s))
    n = round(script.duration_s * LOOP_HZ)
    t_s = (np.arange(n) + 1) * DT_S
    pos = np.zeros((n, 3))
    vel = np.zeros((n, 3))
    quat = np.zeros((n, 4))
    target = np.full((n, 3), math.nan)
    power = np.zeros(n)
    ground = np.zeros(n, dtype=bool)
    commands = sorted(script.commands, key=lambda c: c.at_s)
    cmd_steps = [round(c.at_s * LOOP_HZ) for c in commands]
    tgt_steps = [round(t * LOOP_HZ) for t, _ in script.targets]
    ci = ti = 0
    cur_target = np.full(3, math.nan)
    cos_limit = math.cos(math.radians(f.crash_tilt_deg))
    armed_once = False
    errors: list[str] = []
    k = 0
    while k < n:
        while ci < len(commands) and cmd_steps[ci] <= k:
            err = fl.execute(commands[ci].kind, commands[ci].args)
            if err:
                errors.append(f"t={commands[ci].at_s:g} s: {err}")
            ci += 1
        if errors:
            break  # a refused command: the rest would not be the scripted flight
        while ti < len(script.targets) and tgt_steps[ti] <= k:
            cur_target = np.asarray(script.targets[ti][1], dtype=float)
            ti += 1
        if script.mission_targets and fl.ap.armed:
            cur_target = fl.mission_target(fl.ap.mission_progress[0], cur_target)
        fl.step()
        s = fl.state
        q = s.q_wxyz
        pos[k] = s.pos_ned_m
        vel[k] = s.vel_ned_m_s
        quat[k] = q
        target[k] = cur_target
        power[k] = float(s.battery_voltage_v) * float(s.battery_current_a)
        ground[k] = bool(s.on_ground)
        k += 1
        if fl.world.divergences or 1.0 - 2.0 * (q[1] * q[1] + q[2] * q[2]) < cos_limit:
            break  # crashed: the rest of the flight says nothing more
        armed = fl.ap.armed
        armed_once = armed_once or armed
        if script.stop_when_disarmed and armed_once and not armed:
            break
    sl = slice(0, k)
    series = {
        "t_s": t_s[sl],
        "pos_ned_m": pos[sl],
        "vel_ned_m_s": vel[sl],
        "q_wxyz": quat[sl],
        "target_ned_m": target[sl],
        "power_w": power[sl],
        "on_ground": ground[sl],
    }
    result_metrics = flight_metrics(series, script, run, fl.world.divergences)
    return RunResult(
        run.run_id,
        run.seed,
        run.params,
        result_metrics,
        "; ".join(errors),
        series if run.record_series else None,
    )


def flight_metrics(
    series: dict[str, np.ndarray], script: Script, run: RunSpec, divergences: int
) -> dict[str, float | bool | str]:
    """Every metric of a recorded flight (pure; see `metrics` for the definitions).

    Overshoot and settling time are measured on the script's step (`Script.response`) the
    classical way: from the measured value at the step command to the final value (mean of the
    step window's last second), so a steady offset of the navigation solution (GPS drift moves
    the hover point by tens of cm) does not count as overshoot or keep the step from settling.
    The offset is in `final_dist_m` instead. NaN when the window was cut short (crash, landed)
    or the response covered less than half the commanded step (it never really stepped).
    """
    f = run.flight
    t, pos, vel, q = series["t_s"], series["pos_ned_m"], series["vel_ned_m_s"], series["q_wxyz"]
    target, ground = series["target_ned_m"], series["on_ground"]
    tilt = M.tilt_deg(q)
    max_tilt = float(np.max(tilt)) if tilt.size else 0.0
    impact = M.impact_speed_m_s(vel, ground)
    reason = M.crash_reason(
        max_tilt,
        impact,
        divergences,
        tilt_limit_deg=f.crash_tilt_deg,
        impact_limit_m_s=f.crash_speed_m_s,
    )
    rms_3d, rms_v = M.tracking_rms_m(pos, target)
    overshoot = settle = math.nan
    resp = script.response
    if resp is not None:
        w = (t > resp.t0_s) & (t <= resp.t1_s + 0.5 * DT_S)
        if np.any(w):
            if resp.kind == "pos":
                sig = pos[w] @ np.asarray(resp.axis_ned)
            else:
                yaw = np.unwrap(M.yaw_rad(q[w]))
                sig = yaw - yaw[0]
            complete = t[w][-1] >= resp.t1_s - DT_S
            start = float(sig[0])
            final = M.final_value(t[w], sig, tail_s=STEP_TAIL_S)
            if complete and abs(final - start) >= 0.5 * abs(resp.target - resp.start):
                overshoot = M.overshoot_pct(sig, start, final)
                band_min = f.settle_band_min if resp.kind == "pos" else math.radians(1.0)
                settle = M.settling_time_s(
                    t[w],
                    sig,
                    start,
                    final,
                    resp.t0_s,
                    band_frac=f.settle_band_frac,
                    band_min=band_min,
                )
    return {
        "crash": bool(reason),
        "crash_reason": reason,
        "track_rms_3d_m": rms_3d,
        "track_rms_vert_m": rms_v,
        "overshoot_pct": overshoot,
        "settling_time_s": settle,
        "energy_j": M.energy_j(t, series["power_w"]),
        "max_tilt_deg": max_tilt,
        "max_speed_m_s": M.max_speed_m_s(vel),
        "final_dist_m": M.final_distance_m(pos, target),
        "flight_time_s": M.flight_time_s(t, ground),
    }
