"""Airframe presets: frozen dataclasses loaded from TOML files in `sim/airframes/`.

Why data files: every number in a preset carries a comment saying where it came from, and a
user can copy a file and fly their own vehicle (`load_airframe("path/to/mine.toml")`).
Loading validates every field (missing key, wrong type, non-positive mass or inertia) and the
physical plausibility of the rotor: the figure of merit implied by b, d and the radius must be
below 1, and the thrust coefficient must be below 1 (real propellers: 0.01-0.02).
All quantities SI. Motor order and spin follow ArduCopter (see `FRAME_LAYOUTS`).
"""

from __future__ import annotations

import itertools
import math
import tomllib
import warnings
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

AIRFRAME_DIR = Path(__file__).resolve().parent.parent / "airframes"
RHO_SEA_LEVEL_KG_M3 = 1.225  # ISA sea level: the density at which b and d are quoted
THRUST_COEFF_WARN = 0.05  # C_T above this is far outside real propellers (0.01-0.02)
THRUST_COEFF_MAX = 1.0  # C_T above this is refused as absurd
TIP_MACH_MAX = 1.0  # rotor tip speed at omega_max must stay subsonic

# ArduCopter motor order. Each entry: (angle from the nose in degrees, clockwise seen from
# above; spin +1 = CCW seen from above, -1 = CW). Source: ArduPilot AP_MotorsMatrix.cpp,
# setup_quad_matrix(): quad X motors 1..4 at 45, -135, -45, 135 deg with CCW, CCW, CW, CW;
# quad PLUS motors 1..4 at 90, -90, 0, 180 deg with CCW, CCW, CW, CW.
FRAME_LAYOUTS: dict[str, tuple[tuple[float, int], ...]] = {
    "X": ((45.0, 1), (-135.0, 1), (-45.0, -1), (135.0, -1)),
    "+": ((90.0, 1), (-90.0, 1), (0.0, -1), (180.0, -1)),
}


class AirframeError(ValueError):
    """An airframe file is missing a field, has a wrong type or is physically implausible."""


@dataclass(frozen=True, slots=True)
class RotorParams:
    """One rotor (all four are identical). b and d are quoted at sea-level density."""

    radius_m: float
    thrust_coeff_n_s2: float  # b: T = b w^2 in hover, still air
    torque_coeff_nm_s2: float  # d: Q = d w^2 in hover, still air
    inertia_kg_m2: float  # J_r: propeller + motor bell about the spin axis
    solidity: float  # blade area / disc area
    lift_slope_per_rad: float  # blade section lift-curve slope
    hub_drag_s_m: float  # H = -k T v_inplane
    rolling_moment_coeff: float  # R_m = -s k T v_inplane / w
    vrs_thrust_loss: float  # mean thrust loss at the centre of the vortex-ring state
    vrs_thrust_noise: float  # thrust fluctuation std at the centre of the vortex-ring state
    omega_max_rad_s: float  # rotor speed at full command, full battery, hover load

    @property
    def disc_area_m2(self) -> float:
        """Rotor disc area A = pi r^2, m^2."""
        return math.pi * self.radius_m**2

    @property
    def thrust_coefficient(self) -> float:
        """Non-dimensional C_T = b / (rho A R^2) at sea-level density."""
        return self.thrust_coeff_n_s2 / (RHO_SEA_LEVEL_KG_M3 * self.disc_area_m2 * self.radius_m**2)

    @property
    def torque_coefficient(self) -> float:
        """Non-dimensional C_Q = d / (rho A R^3) at sea-level density."""
        return self.torque_coeff_nm_s2 / (
            RHO_SEA_LEVEL_KG_M3 * self.disc_area_m2 * self.radius_m**3
        )

    @property
    def figure_of_merit(self) -> float:
        """Hover figure of merit FM = (C_T^{3/2} / sqrt 2) / C_Q (ideal / actual power)."""
        return (self.thrust_coefficient**1.5 / math.sqrt(2.0)) / self.torque_coefficient


@dataclass(frozen=True, slots=True)
class MotorParams:
    """Brushless motor + ESC. `model` "dc" (eq. 10-11, default) or "first_order" (tau lag)."""

    model: str
    ke_v_s_rad: float  # K_e = K_q (SI units make them equal)
    resistance_ohm: float
    inductance_h: float  # 0: current is algebraic (electrical pole far above 1 kHz)
    friction_nm_s_rad: float  # viscous friction torque per rad/s
    tau_up_s: float  # first-order model only
    tau_down_s: float  # first-order model only


@dataclass(frozen=True, slots=True)
class BatteryParams:
    """Battery pack: OCV(state of charge) per cell x cells, minus I R_int."""

    cells: int
    capacity_ah: float  # math.inf: never discharges (ideal source for analytic tests)
    internal_resistance_ohm: float
    avionics_current_a: float
    ocv_soc: tuple[float, ...]  # ascending 0..1
    ocv_v_per_cell: tuple[float, ...]

    @property
    def full_voltage_v(self) -> float:
        """Open-circuit voltage of the full pack, V."""
        return self.cells * self.ocv_v_per_cell[-1]

    def open_circuit_voltage_v(self, soc: float) -> float:
        """Open-circuit pack voltage at a state of charge (0..1), linear interpolation, V."""
        return self.cells * float(np.interp(soc, self.ocv_soc, self.ocv_v_per_cell))


@dataclass(frozen=True, slots=True)
class Airframe:
    """A complete vehicle description. Frozen: use `dataclasses.replace` to vary it."""

    name: str
    description: str
    frame: str  # "X" or "+" (ArduCopter motor order, see FRAME_LAYOUTS)
    mass_kg: float
    inertia_kg_m2: tuple[float, float, float]  # Ixx, Iyy, Izz about FRD principal axes
    arm_length_m: float  # CG to rotor axis
    rotor_height_m: float  # h: hub above the CG
    drag_coefficient: float  # body C_d
    drag_area_m2: float  # reference area for C_d
    ground_friction: float  # Coulomb friction coefficient with the ground
    rotor_height_landed_m: float  # rotor disc above the ground when landed (ground effect)
    rotor: RotorParams
    motor: MotorParams
    battery: BatteryParams
    paper_kp: float | None = None  # the paper's one-axis-rig PID gains (sec. 4), if given
    paper_ki: float | None = None
    warnings: tuple[str, ...] = ()
    source: str = ""

    @property
    def rotor_positions_frd_m(self) -> np.ndarray:
        """Hub positions relative to the CG, shape (4, 3), FRD, m (z = -h: above the CG)."""
        out = np.empty((4, 3))
        for i, (angle_deg, _spin) in enumerate(FRAME_LAYOUTS[self.frame]):
            a = math.radians(angle_deg)
            out[i] = (
                self.arm_length_m * math.cos(a),
                self.arm_length_m * math.sin(a),
                -self.rotor_height_m,
            )
        return out

    @property
    def spin_directions(self) -> np.ndarray:
        """+1 CCW seen from above, -1 CW, per motor in ArduCopter order."""
        return np.array([s for _a, s in FRAME_LAYOUTS[self.frame]], dtype=np.float64)

    @property
    def hover_rotor_speed_rad_s(self) -> float:
        """Rotor speed at which 4 b w^2 = m g (sea level, standard gravity), rad/s."""
        return math.sqrt(self.mass_kg * 9.80665 / (4.0 * self.rotor.thrust_coeff_n_s2))


def list_airframes() -> list[str]:
    """Names of the bundled presets (TOML files in `sim/airframes/`), sorted."""
    return sorted(p.stem for p in AIRFRAME_DIR.glob("*.toml"))


def load_airframe(name_or_path: str | Path, *, force: bool = False) -> Airframe:
    """Load and validate a preset by name (`"iris"`) or a TOML file path.

    Raises `AirframeError` naming the offending field. An implausible rotor (figure of merit
    >= 1, thrust coefficient >= 1, supersonic tip) is refused unless `force=True`, in which
    case the problems become warnings. Soft problems (e.g. the default preset's C_T = 0.43)
    are emitted with `warnings.warn` and kept in `Airframe.warnings`.
    """
    path = _resolve(name_or_path)
    try:
        with path.open("rb") as f:
            data = tomllib.load(f)
    except tomllib.TOMLDecodeError as exc:
        raise AirframeError(f"{path}: not valid TOML: {exc}") from exc
    airframe = airframe_from_dict(data, source=str(path))
    hard, soft = plausibility_problems(airframe)
    if hard and not force:
        raise AirframeError(
            f"airframe {airframe.name!r} is physically implausible: "
            + "; ".join(hard)
            + " (pass force=True to load it anyway)"
        )
    notes = tuple(soft) + tuple(f"forced: {h}" for h in hard)
    for note in notes:
        warnings.warn(f"airframe {airframe.name!r}: {note}", stacklevel=2)
    return _replace_warnings(airframe, notes)


def _replace_warnings(airframe: Airframe, notes: tuple[str, ...]) -> Airframe:
    return replace(airframe, warnings=notes)


def _resolve(name_or_path: str | Path) -> Path:
    if not isinstance(name_or_path, str | Path):
        raise AirframeError(f"airframe must be a name or a path, got {type(name_or_path).__name__}")
    text = str(name_or_path)
    candidate = Path(text)
    if candidate.suffix == ".toml" or candidate.parent != Path("."):
        if not candidate.is_file():
            raise AirframeError(f"airframe file not found: {candidate}")
        return candidate
    preset = AIRFRAME_DIR / f"{text}.toml"
    if not preset.is_file():
        raise AirframeError(f"unknown airframe {text!r}; presets: {', '.join(list_airframes())}")
    return preset


def plausibility_problems(airframe: Airframe) -> tuple[list[str], list[str]]:
    """(hard, soft) physical-plausibility problems of an airframe's rotor and motor."""
    r = airframe.rotor
    hard: list[str] = []
    soft: list[str] = []
    ct, fm = r.thrust_coefficient, r.figure_of_merit
    if fm >= 1.0:
        hard.append(f"rotor: figure of merit implied by b, d and radius is {fm:.3g} (must be < 1)")
    if ct >= THRUST_COEFF_MAX:
        hard.append(f"rotor.thrust_coeff_n_s2: implied thrust coefficient C_T = {ct:.3g} is absurd")
    elif ct > THRUST_COEFF_WARN:
        soft.append(
            f"rotor: implied thrust coefficient C_T = {ct:.2f} (real propellers 0.01-0.02); "
            "the rotor is an idealised thrust source"
        )
    tip_mach = r.omega_max_rad_s * r.radius_m / 343.0
    if tip_mach >= TIP_MACH_MAX:
        hard.append(f"rotor.omega_max_rad_s: tip Mach {tip_mach:.2f} at omega_max (must be < 1)")
    w_hover = airframe.hover_rotor_speed_rad_s
    if w_hover >= r.omega_max_rad_s:
        hard.append(
            f"rotor.omega_max_rad_s: {r.omega_max_rad_s:g} rad/s cannot hover "
            f"(hover needs {w_hover:.0f} rad/s)"
        )
    return hard, soft


# ---- parsing -----------------------------------------------------------------------------

_SECTION_KEYS = {
    "body": (
        "mass_kg",
        "inertia_kg_m2",
        "arm_length_m",
        "rotor_height_m",
        "drag_coefficient",
        "drag_area_m2",
    ),
    "rotor": (
        "radius_m",
        "thrust_coeff_n_s2",
        "torque_coeff_nm_s2",
        "inertia_kg_m2",
        "solidity",
        "lift_slope_per_rad",
        "hub_drag_s_m",
        "rolling_moment_coeff",
        "vrs_thrust_loss",
        "vrs_thrust_noise",
        "omega_max_rad_s",
    ),
    "motor": (
        "model",
        "ke_v_s_rad",
        "resistance_ohm",
        "inductance_h",
        "friction_nm_s_rad",
        "tau_up_s",
        "tau_down_s",
    ),
    "battery": (
        "cells",
        "capacity_ah",
        "internal_resistance_ohm",
        "avionics_current_a",
        "ocv_soc",
        "ocv_v_per_cell",
    ),
    "ground": ("friction_coeff", "rotor_height_landed_m"),
}

_POSITIVE = {
    "body.mass_kg",
    "body.arm_length_m",
    "rotor.radius_m",
    "rotor.thrust_coeff_n_s2",
    "rotor.torque_coeff_nm_s2",
    "rotor.inertia_kg_m2",
    "rotor.solidity",
    "rotor.lift_slope_per_rad",
    "rotor.omega_max_rad_s",
    "motor.ke_v_s_rad",
    "motor.resistance_ohm",
    "motor.tau_up_s",
    "motor.tau_down_s",
    "battery.capacity_ah",
}
_NON_NEGATIVE = {
    "body.rotor_height_m",
    "body.drag_coefficient",
    "body.drag_area_m2",
    "rotor.hub_drag_s_m",
    "rotor.rolling_moment_coeff",
    "rotor.vrs_thrust_noise",
    "motor.inductance_h",
    "motor.friction_nm_s_rad",
    "battery.internal_resistance_ohm",
    "battery.avionics_current_a",
    "ground.friction_coeff",
    "ground.rotor_height_landed_m",
}


def _number(value: Any, key: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise AirframeError(f"{key}: expected a number, got {type(value).__name__} {value!r}")
    v = float(value)
    if math.isnan(v):
        raise AirframeError(f"{key}: is NaN")
    if key in _POSITIVE and not v > 0.0:
        raise AirframeError(f"{key}: must be > 0, got {v:g}")
    if key in _NON_NEGATIVE and not v >= 0.0:
        raise AirframeError(f"{key}: must be >= 0, got {v:g}")
    if math.isinf(v) and key != "battery.capacity_ah":
        raise AirframeError(f"{key}: must be finite")
    return v


def _numbers(value: Any, key: str, length: int | None = None) -> tuple[float, ...]:
    if not isinstance(value, list):
        raise AirframeError(f"{key}: expected an array of numbers, got {type(value).__name__}")
    if length is not None and len(value) != length:
        raise AirframeError(f"{key}: expected {length} numbers, got {len(value)}")
    return tuple(_number(v, f"{key}[{i}]") for i, v in enumerate(value))


def _section(data: dict[str, Any], name: str) -> dict[str, Any]:
    if name not in data:
        raise AirframeError(f"{name}: missing section [{name}]")
    sec = data[name]
    if not isinstance(sec, dict):
        raise AirframeError(f"{name}: expected a table, got {type(sec).__name__}")
    for key in _SECTION_KEYS[name]:
        if key not in sec:
            raise AirframeError(f"{name}.{key}: missing key")
    return sec


def airframe_from_dict(data: dict[str, Any], *, source: str = "") -> Airframe:
    """Build and validate an `Airframe` from parsed TOML (no plausibility check)."""
    if not isinstance(data, dict):
        raise AirframeError("airframe: expected a table at the top level")
    for key in ("name", "frame"):
        if key not in data:
            raise AirframeError(f"{key}: missing key")
        if not isinstance(data[key], str):
            raise AirframeError(f"{key}: expected a string, got {type(data[key]).__name__}")
    if data["frame"] not in FRAME_LAYOUTS:
        raise AirframeError(f"frame: must be one of {sorted(FRAME_LAYOUTS)}, got {data['frame']!r}")
    description = data.get("description", "")
    if not isinstance(description, str):
        raise AirframeError("description: expected a string")

    body = _section(data, "body")
    inertia = _numbers(body["inertia_kg_m2"], "body.inertia_kg_m2", 3)
    for i, v in enumerate(inertia):
        if not v > 0.0:
            raise AirframeError(f"body.inertia_kg_m2[{i}]: must be > 0, got {v:g}")
    ixx, iyy, izz = inertia
    if ixx + iyy < izz * (1 - 1e-9) or ixx + izz < iyy * (1 - 1e-9) or iyy + izz < ixx * (1 - 1e-9):
        raise AirframeError("body.inertia_kg_m2: violates the triangle inequality of a rigid body")

    rs = _section(data, "rotor")
    rotor = RotorParams(**{k: _number(rs[k], f"rotor.{k}") for k in _SECTION_KEYS["rotor"]})
    if not 0.0 <= rotor.vrs_thrust_loss < 1.0:
        raise AirframeError("rotor.vrs_thrust_loss: must be in [0, 1)")

    ms = _section(data, "motor")
    if ms["model"] not in ("dc", "first_order"):
        raise AirframeError(f"motor.model: must be 'dc' or 'first_order', got {ms['model']!r}")
    motor = MotorParams(
        model=ms["model"],
        **{k: _number(ms[k], f"motor.{k}") for k in _SECTION_KEYS["motor"] if k != "model"},
    )

    bs = _section(data, "battery")
    cells = bs["cells"]
    if isinstance(cells, bool) or not isinstance(cells, int) or cells < 1:
        raise AirframeError(f"battery.cells: expected a positive integer, got {cells!r}")
    soc = _numbers(bs["ocv_soc"], "battery.ocv_soc")
    ocv = _numbers(bs["ocv_v_per_cell"], "battery.ocv_v_per_cell", len(soc))
    if not 2 <= len(soc) <= 16:
        raise AirframeError("battery.ocv_soc: needs 2..16 points")
    if soc[0] != 0.0 or soc[-1] != 1.0 or any(b <= a for a, b in itertools.pairwise(soc)):
        raise AirframeError("battery.ocv_soc: must rise strictly from 0 to 1")
    if any(v <= 0 for v in ocv):
        raise AirframeError("battery.ocv_v_per_cell: voltages must be > 0")
    battery = BatteryParams(
        cells=cells,
        capacity_ah=_number(bs["capacity_ah"], "battery.capacity_ah"),
        internal_resistance_ohm=_number(
            bs["internal_resistance_ohm"], "battery.internal_resistance_ohm"
        ),
        avionics_current_a=_number(bs["avionics_current_a"], "battery.avionics_current_a"),
        ocv_soc=soc,
        ocv_v_per_cell=ocv,
    )

    gs = _section(data, "ground")
    paper = data.get("paper", {})
    if not isinstance(paper, dict):
        raise AirframeError("paper: expected a table")
    kp = _number(paper["kp"], "paper.kp") if "kp" in paper else None
    ki = _number(paper["ki"], "paper.ki") if "ki" in paper else None

    return Airframe(
        name=data["name"],
        description=description,
        frame=data["frame"],
        mass_kg=_number(body["mass_kg"], "body.mass_kg"),
        inertia_kg_m2=(ixx, iyy, izz),
        arm_length_m=_number(body["arm_length_m"], "body.arm_length_m"),
        rotor_height_m=_number(body["rotor_height_m"], "body.rotor_height_m"),
        drag_coefficient=_number(body["drag_coefficient"], "body.drag_coefficient"),
        drag_area_m2=_number(body["drag_area_m2"], "body.drag_area_m2"),
        ground_friction=_number(gs["friction_coeff"], "ground.friction_coeff"),
        rotor_height_landed_m=_number(gs["rotor_height_landed_m"], "ground.rotor_height_landed_m"),
        rotor=rotor,
        motor=motor,
        battery=battery,
        paper_kp=kp,
        paper_ki=ki,
        source=source,
    )
