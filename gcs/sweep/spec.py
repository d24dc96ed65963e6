"""Sweep specifications: a TOML file -> a validated `SweepSpec` -> a list of `RunSpec`.

Why: a sweep is many headless flights that differ in a few parameters; the file says which
flight to fly (`[flight]`), what is the same for every run (`[fixed]`), what varies (`[grid]`,
cartesian, or `[monte_carlo]`, sampled) and which seeds each point is flown with (`[sweep]`).
Every error names the TOML key it is about (`SpecError: grid.ATC_RAT_RLL_P: ...`).

Run parameters (one flat namespace, usable in `[fixed]`, `[grid]` and `[monte_carlo]`):
- fcu parameters by their ArduCopter name (upper case: `ATC_RAT_RLL_P`, `PSC_POSZ_P`, ...),
  wire units, range-checked against the fcu's parameter table;
- `airframe` (preset name or TOML path), `mass_kg` (override) and `mass_scale` (factor on the
  preset's mass) — a payload at the CG: mass changes, inertia does not;
- wind: `wind_n_m_s`, `wind_e_m_s`, `wind_d_m_s` (steady, NED, m/s), `turbulence_w20_m_s`
  (Dryden, MIL-F-8785C intensity), one "1-cosine" gust `gust_n_m_s`, `gust_e_m_s`,
  `gust_d_m_s` (peak, NED, m/s), `gust_start_s`, `gust_duration_s` (script time, s);
- `sensor_noise_scale`: factor on every noise, bias and drift sigma of the sensor models.

Seeds: `[sweep] seeds = N` flies each point with seeds 0..N-1, `seeds = [3, 8]` with those.
Monte Carlo draws its samples from `numpy.random.default_rng([sweep] seed)`, so the same file
expands to the same runs on any machine. A run is the pure input of `flight.run_flight`.
"""

from __future__ import annotations

import itertools
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from gcs.mission_plan import MISSION, PlanError
from gcs.plan_file import read_plan
from gcs.waypoints_file import read_waypoints

SCRIPTS = ("takeoff", "step", "box", "land", "mission")

#: Non-fcu run parameters: name -> (kind, lower bound, upper bound), bounds inclusive.
VEHICLE_PARAMS: dict[str, tuple[str, float, float]] = {
    "airframe": ("str", 0.0, 0.0),
    "mass_kg": ("float", 0.01, 100.0),
    "mass_scale": ("float", 0.1, 10.0),
    "wind_n_m_s": ("float", -50.0, 50.0),
    "wind_e_m_s": ("float", -50.0, 50.0),
    "wind_d_m_s": ("float", -20.0, 20.0),
    "turbulence_w20_m_s": ("float", 0.0, 40.0),
    "gust_n_m_s": ("float", -50.0, 50.0),
    "gust_e_m_s": ("float", -50.0, 50.0),
    "gust_d_m_s": ("float", -20.0, 20.0),
    "gust_start_s": ("float", 0.0, 3600.0),
    "gust_duration_s": ("float", 0.01, 600.0),
    "sensor_noise_scale": ("float", 0.0, 100.0),
}

DISTRIBUTIONS = ("uniform", "normal", "loguniform", "choice")
MAX_RUNS = 1_000_000

Value = float | str


class SpecError(ValueError):
    """A sweep specification is invalid; the message starts with the offending key."""


@dataclass(frozen=True, slots=True)
class MissionPlan:
    """A mission file's items as plain tuples (so a run stays picklable and file-free).

    `items`: (command, frame, p1, p2, p3, p4, x, y, z, autocontinue) per item, seq 1..N;
    `home`: the planned home (lat_deg, lon_deg, alt_amsl_m), or None to fly from the default.
    """

    source: str
    items: tuple[tuple[int, int, float, float, float, float, float, float, float, bool], ...]
    home: tuple[float, float, float] | None


@dataclass(frozen=True, slots=True)
class FlightSpec:
    """The scripted flight every run flies (see `scripts.build_script`). SI units."""

    script: str
    alt_m: float = 5.0
    duration_s: float | None = None  # None: the script's own default
    step_ned_m: tuple[float, float, float] = (0.0, 0.0, -1.0)
    step_yaw_deg: float = 0.0
    step_at_s: float | None = None  # None: alt_m / 2.5 + 4 s (takeoff done and settled)
    side_m: float = 5.0
    leg_s: float = 6.0
    hover_s: float | None = None  # land: hover before LAND; None: alt_m / 2.5 + 4 s
    mission: MissionPlan | None = None
    ready_timeout_s: float = 15.0
    crash_speed_m_s: float = 3.0
    crash_tilt_deg: float = 60.0
    settle_band_frac: float = 0.02
    settle_band_min: float = 0.05


@dataclass(frozen=True, slots=True)
class RunSpec:
    """One flight: its index in the sweep, seed, parameter values and the flight to fly."""

    run_id: int
    seed: int
    params: tuple[tuple[str, Value], ...]
    flight: FlightSpec
    record_series: bool = False

    def param(self, name: str, default: Value | None = None) -> Value | None:
        """Value of run parameter `name`, or `default`."""
        for key, value in self.params:
            if key == name:
                return value
        return default


@dataclass(frozen=True, slots=True)
class Distribution:
    """A Monte-Carlo distribution: `kind` in DISTRIBUTIONS with its arguments."""

    kind: str
    args: tuple[Value, ...]

    def sample(self, rng: np.random.Generator) -> Value:
        """One draw from `rng` (always consumes exactly one generator call)."""
        if self.kind == "uniform":
            return float(rng.uniform(float(self.args[0]), float(self.args[1])))
        if self.kind == "normal":
            return float(rng.normal(float(self.args[0]), float(self.args[1])))
        if self.kind == "loguniform":
            lo, hi = math.log(float(self.args[0])), math.log(float(self.args[1]))
            return float(math.exp(rng.uniform(lo, hi)))
        index = int(rng.integers(0, len(self.args)))
        return self.args[index]


@dataclass(frozen=True, slots=True)
class SweepSpec:
    """A whole sweep: flight, fixed values, grid or Monte-Carlo, seeds."""

    name: str
    flight: FlightSpec
    fixed: tuple[tuple[str, Value], ...] = ()
    grid: tuple[tuple[str, tuple[Value, ...]], ...] = ()
    monte_carlo: tuple[tuple[str, Distribution], ...] = ()
    samples: int = 0
    seeds: tuple[int, ...] = (0,)
    sampler_seed: int = 0
    record_series: bool = False
    source_text: str = field(default="", compare=False)

    @property
    def swept(self) -> tuple[str, ...]:
        """Names of the parameters that vary across runs (grid or Monte-Carlo)."""
        return tuple(k for k, _ in self.grid) + tuple(k for k, _ in self.monte_carlo)

    @property
    def n_points(self) -> int:
        """Parameter points (grid cells or samples), each flown once per seed."""
        if self.monte_carlo:
            return self.samples
        return math.prod(len(v) for _, v in self.grid) if self.grid else 1

    def points(self) -> list[tuple[tuple[str, Value], ...]]:
        """Swept parameter values per point (fixed values excluded), deterministic order."""
        if self.monte_carlo:
            rng = np.random.default_rng(self.sampler_seed)
            return [
                tuple((name, dist.sample(rng)) for name, dist in self.monte_carlo)
                for _ in range(self.samples)
            ]
        if not self.grid:
            return [()]
        names = [k for k, _ in self.grid]
        return [
            tuple(zip(names, combo, strict=True))
            for combo in itertools.product(*(v for _, v in self.grid))
        ]

    def runs(self) -> list[RunSpec]:
        """Every run: points x seeds, point-major, numbered from 0."""
        out: list[RunSpec] = []
        swept = set(self.swept)
        fixed = tuple((k, v) for k, v in self.fixed if k not in swept)
        for point in self.points():
            for seed in self.seeds:
                out.append(RunSpec(len(out), seed, fixed + point, self.flight, self.record_series))
        return out


# ---- loading ---------------------------------------------------------------------------------
def load_spec(path: str | Path) -> SweepSpec:
    """Read and validate a sweep TOML file (SpecError naming the key on any problem)."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise SpecError(f"cannot read sweep spec {str(p)!r}: {exc.strerror or exc}") from None
    except UnicodeDecodeError:
        raise SpecError(f"{p}: not UTF-8 text") from None
    return parse_spec(text, base_dir=p.parent, source=str(p))


def parse_spec(text: str, *, base_dir: str | Path = ".", source: str = "<spec>") -> SweepSpec:
    """Validate sweep TOML text; relative mission paths resolve against `base_dir`."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SpecError(f"{source}: not valid TOML: {exc}") from None
    _only(data, "", ("sweep", "flight", "fixed", "grid", "monte_carlo"))
    sweep = _table(data, "sweep")
    _only(sweep, "sweep", ("name", "seeds", "seed", "record_series"))
    flight = _flight(_table(data, "flight", required=True), Path(base_dir))
    fixed = tuple(_param_value(f"fixed.{k}", k, v) for k, v in _table(data, "fixed").items())
    grid_t, mc_t = _table(data, "grid"), _table(data, "monte_carlo")
    if grid_t and mc_t:
        raise SpecError("grid, monte_carlo: give one of [grid] or [monte_carlo], not both")
    grid: list[tuple[str, tuple[Value, ...]]] = []
    for key, values in grid_t.items():
        where = f"grid.{key}"
        if not isinstance(values, list) or not values:
            raise SpecError(f"{where}: must be a non-empty list of values, got {values!r}")
        grid.append((key, tuple(_param_value(where, key, v)[1] for v in values)))
    samples = 0
    mc: list[tuple[str, Distribution]] = []
    if mc_t:
        samples = _int(mc_t.get("samples"), "monte_carlo.samples", lo=1)
        for key, value in mc_t.items():
            if key != "samples":
                mc.append((key, _distribution(f"monte_carlo.{key}", key, value)))
        if not mc:
            raise SpecError("monte_carlo: give at least one parameter distribution")
    seeds = _seeds(sweep.get("seeds", 1))
    name = sweep.get("name", Path(source).stem if source != "<spec>" else "sweep")
    if not isinstance(name, str) or not name:
        raise SpecError(f"sweep.name: must be a non-empty string, got {name!r}")
    record = sweep.get("record_series", False)
    if not isinstance(record, bool):
        raise SpecError(f"sweep.record_series: must be true or false, got {record!r}")
    spec = SweepSpec(
        name=name,
        flight=flight,
        fixed=fixed,
        grid=tuple(grid),
        monte_carlo=tuple(mc),
        samples=samples,
        seeds=seeds,
        sampler_seed=_int(sweep.get("seed", 0), "sweep.seed", lo=0),
        record_series=record,
        source_text=text,
    )
    n = spec.n_points * len(seeds)
    if n > MAX_RUNS:
        raise SpecError(f"grid: {n} runs is more than the {MAX_RUNS} a sweep may hold")
    _check_mass(spec)
    return spec


def _check_mass(spec: SweepSpec) -> None:
    names = {k for k, _ in spec.fixed} | set(spec.swept)
    if "mass_kg" in names and "mass_scale" in names:
        raise SpecError("mass_scale: give mass_kg or mass_scale, not both")


# ---- pieces ----------------------------------------------------------------------------------
def _table(data: dict[str, Any], key: str, *, required: bool = False) -> dict[str, Any]:
    value = data.get(key)
    if value is None:
        if required:
            raise SpecError(f"{key}: missing table [{key}]")
        return {}
    if not isinstance(value, dict):
        raise SpecError(f"{key}: must be a table [{key}], got {value!r}")
    return value


def _only(table: dict[str, Any], where: str, allowed: tuple[str, ...]) -> None:
    for key in table:
        if key not in allowed:
            name = f"{where}.{key}" if where else key
            raise SpecError(f"{name}: unknown key (expected one of {', '.join(allowed)})")


def _number(
    value: Any,
    where: str,
    *,
    lo: float | None = None,
    hi: float | None = None,
    strict_lo: bool = False,
) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise SpecError(f"{where}: must be a finite number, got {value!r}")
    v = float(value)
    if lo is not None and (v < lo or (strict_lo and v == lo)):
        raise SpecError(f"{where}: must be {'>' if strict_lo else '>='} {lo:g}, got {v:g}")
    if hi is not None and v > hi:
        raise SpecError(f"{where}: must be <= {hi:g}, got {v:g}")
    return v


def _int(value: Any, where: str, *, lo: int | None = None) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise SpecError(f"{where}: must be an integer, got {value!r}")
    if lo is not None and value < lo:
        raise SpecError(f"{where}: must be >= {lo}, got {value}")
    return value


def _seeds(value: Any) -> tuple[int, ...]:
    if isinstance(value, int) and not isinstance(value, bool):
        n = _int(value, "sweep.seeds", lo=1)
        return tuple(range(n))
    if not isinstance(value, list) or not value:
        raise SpecError(f"sweep.seeds: must be a count N >= 1 or a list of seeds, got {value!r}")
    seeds = tuple(_int(s, "sweep.seeds", lo=0) for s in value)
    if len(set(seeds)) != len(seeds):
        raise SpecError(f"sweep.seeds: seeds repeat: {list(seeds)}")
    return seeds


def _vec3(value: Any, where: str) -> tuple[float, float, float]:
    if not isinstance(value, list) or len(value) != 3:
        raise SpecError(f"{where}: must be a list of 3 numbers [north, east, down], got {value!r}")
    return (_number(value[0], where), _number(value[1], where), _number(value[2], where))


def _flight(t: dict[str, Any], base_dir: Path) -> FlightSpec:
    allowed = tuple(FlightSpec.__dataclass_fields__)
    _only(t, "flight", allowed)
    script = t.get("script")
    if script not in SCRIPTS:
        raise SpecError(f"flight.script: must be one of {', '.join(SCRIPTS)}, got {script!r}")
    kw: dict[str, Any] = {"script": script}
    positive = ("alt_m", "duration_s", "side_m", "leg_s", "ready_timeout_s", "crash_speed_m_s")
    for key in positive:
        if key in t:
            kw[key] = _number(t[key], f"flight.{key}", lo=0.0, strict_lo=True)
    for key in ("step_at_s", "hover_s", "settle_band_min"):
        if key in t:
            kw[key] = _number(t[key], f"flight.{key}", lo=0.0)
    if "alt_m" in kw and kw["alt_m"] > 500.0:
        raise SpecError(f"flight.alt_m: must be <= 500 m, got {kw['alt_m']:g}")
    if "duration_s" in kw and kw["duration_s"] > 3600.0:
        raise SpecError(f"flight.duration_s: must be <= 3600 s, got {kw['duration_s']:g}")
    if "crash_tilt_deg" in t:
        kw["crash_tilt_deg"] = _number(
            t["crash_tilt_deg"], "flight.crash_tilt_deg", lo=1.0, hi=180.0
        )
    if "settle_band_frac" in t:
        kw["settle_band_frac"] = _number(
            t["settle_band_frac"], "flight.settle_band_frac", lo=0.0, hi=1.0
        )
    if "step_ned_m" in t:
        kw["step_ned_m"] = _vec3(t["step_ned_m"], "flight.step_ned_m")
    if "step_yaw_deg" in t:
        kw["step_yaw_deg"] = _number(t["step_yaw_deg"], "flight.step_yaw_deg", lo=-180.0, hi=180.0)
    if (
        script == "step"
        and kw.get("step_ned_m", (0.0, 0.0, -1.0)) == (0.0, 0.0, 0.0)
        and (kw.get("step_yaw_deg", 0.0) == 0.0)
    ):
        raise SpecError("flight.step_ned_m: a step script needs a non-zero step or step_yaw_deg")
    if script == "mission":
        if "mission" not in t:
            raise SpecError("flight.mission: script 'mission' needs mission = \"file.plan\"")
        kw["mission"] = _mission(t["mission"], base_dir)
    elif "mission" in t:
        raise SpecError(f"flight.mission: only used with script = 'mission', not {script!r}")
    return FlightSpec(**kw)


def _mission(value: Any, base_dir: Path) -> MissionPlan:
    if not isinstance(value, str) or not value:
        raise SpecError(f"flight.mission: must be a file path, got {value!r}")
    path = Path(value)
    if not path.is_absolute():
        path = base_dir / path
    try:
        plan = read_waypoints(path) if path.suffix == ".waypoints" else read_plan(path)
    except (OSError, PlanError) as exc:
        raise SpecError(f"flight.mission: {exc}") from None
    items = tuple(
        (
            i.command,
            i.frame,
            i.param1,
            i.param2,
            i.param3,
            i.param4,
            i.x,
            i.y,
            i.z,
            bool(i.autocontinue),
        )
        for i in plan.items_of(MISSION)
    )
    if not items:
        raise SpecError(f"flight.mission: {path} holds no mission items")
    home = None
    try:
        h = plan.home_item()
        if math.isfinite(h.x) and math.isfinite(h.y) and (h.x, h.y) != (0.0, 0.0):
            home = (float(h.x), float(h.y), float(h.z))
    except (PlanError, AttributeError, IndexError):
        home = None
    return MissionPlan(str(path), items, home)


def _param_value(where: str, name: Any, value: Any) -> tuple[str, Value]:
    """Check one run-parameter value; returns (name, value as float or str)."""
    if not isinstance(name, str):
        raise SpecError(f"{where}: parameter names must be strings")
    if name in VEHICLE_PARAMS:
        kind, lo, hi = VEHICLE_PARAMS[name]
        if kind == "str":
            if not isinstance(value, str) or not value:
                raise SpecError(f"{where}: must be an airframe name or path, got {value!r}")
            from gcs.sweep.flight import check_airframe

            problem = check_airframe(value)
            if problem:
                raise SpecError(f"{where}: {problem}")
            return name, value
        return name, _number(value, where, lo=lo, hi=hi)
    if name == "seed":
        raise SpecError(f"{where}: seeds are set by [sweep] seeds, not as a parameter")
    if name.isupper():
        v = _number(value, where)
        from gcs.sweep.flight import check_fcu_param

        problem = check_fcu_param(name, v)
        if problem:
            raise SpecError(f"{where}: {problem}")
        return name, v
    known = ", ".join(VEHICLE_PARAMS)
    raise SpecError(
        f"{where}: unknown parameter (fcu parameters are upper case ArduCopter names; "
        f"vehicle parameters are {known})"
    )


def _distribution(where: str, name: str, value: Any) -> Distribution:
    if not isinstance(value, dict) or len(value) != 1:
        raise SpecError(
            f"{where}: must be one distribution, e.g. {{ uniform = [0.1, 0.2] }} "
            f"(one of {', '.join(DISTRIBUTIONS)}), got {value!r}"
        )
    ((kind, args),) = value.items()
    if kind not in DISTRIBUTIONS:
        raise SpecError(
            f"{where}: unknown distribution {kind!r} (one of {', '.join(DISTRIBUTIONS)})"
        )
    if not isinstance(args, list) or not args:
        raise SpecError(f"{where}.{kind}: must be a non-empty list, got {args!r}")
    if kind == "choice":
        return Distribution(kind, tuple(_param_value(where, name, v)[1] for v in args))
    if len(args) != 2:
        raise SpecError(f"{where}.{kind}: must be [a, b], got {args!r}")
    a, b = (_number(v, f"{where}.{kind}") for v in args)
    if kind == "normal":
        if b < 0.0:
            raise SpecError(f"{where}.normal: standard deviation must be >= 0, got {b:g}")
        _param_value(where, name, a)
    else:
        if b < a:
            raise SpecError(f"{where}.{kind}: needs low <= high, got [{a:g}, {b:g}]")
        if kind == "loguniform" and a <= 0.0:
            raise SpecError(f"{where}.loguniform: bounds must be > 0, got {a:g}")
        _param_value(where, name, a)
        _param_value(where, name, b)
    return Distribution(kind, (a, b))
