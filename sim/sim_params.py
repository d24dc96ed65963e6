"""SIM_* parameters: the simulator's run-time knobs, served over the HIL link.

Names follow ArduPilot's SITL parameters where one exists (SIM_WIND_SPD, SIM_GPS_DISABLE, ...);
the paper's disturbance vector W (eq. 8-9) is SIM_DIST_FX/FY/FZ (N, body FRD) and
SIM_DIST_MX/MY/MZ (N m, body FRD). Their ranges are what a real disturbance rig (tether pull,
pulley and weight, fan) can put on a multirotor up to the heaviest stock airframe (2.5 kg):
+-50 N is twice that airframe's weight, about the drag of a 30 m/s gust on a 0.1 m^2 frame;
+-5 N m is that force at a 0.1 m lever, several times the roll authority of such a vehicle.
Small airframes can still be spun past the physical rate limit at these values (5 N m on a
crazyflie is ~3e5 rad/s^2); `sim.world` then resets the vehicle instead of dying.
Units are the wire units ArduPilot uses (deg, deg/s, mGauss, ms); the sim converts them to SI
when it applies them. One declaration per parameter, never renamed (new ones are appended, so
PARAM indices never move). SIM_STOP_AT pauses the world at an exact sim time (see `sim.world`).
A PARAM_SET outside [min, max] is clamped; a non-finite value is refused (the reply carries
the unchanged value).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

#: Largest SIM_STOP_AT: the wire carries it as float32, whose resolution (one ulp) stays below
#: one 400 Hz step (2500 µs) up to 32768 s; `sim.world.stop_step_for` snaps within half an ulp.
STOP_AT_MAX_S = 32768.0
#: Largest |SIM_DIST_F*|, N, and |SIM_DIST_M*|, N m: what a disturbance rig can do (module doc).
DIST_FORCE_MAX_N = 50.0
DIST_MOMENT_MAX_NM = 5.0


@dataclass(frozen=True, slots=True)
class SimParamSpec:
    """One parameter: name (<= 16 chars), default, range, unit, one-line doc."""

    name: str
    default: float
    min: float
    max: float
    unit: str
    doc: str


SIM_PARAM_SPECS: tuple[SimParamSpec, ...] = (
    SimParamSpec("SIM_WIND_SPD", 0.0, 0.0, 50.0, "m/s", "steady wind speed"),
    SimParamSpec("SIM_WIND_DIR", 0.0, 0.0, 360.0, "deg", "direction the wind comes from (0 = N)"),
    SimParamSpec("SIM_WIND_TURB", 0.0, 0.0, 10.0, "m/s", "Dryden turbulence intensity (sigma)"),
    SimParamSpec("SIM_WIND_DIR_Z", 0.0, -90.0, 90.0, "deg", "wind elevation, + = air moving up"),
    SimParamSpec("SIM_GPS_DISABLE", 0.0, 0.0, 1.0, "", "1 = GPS reports no fix"),
    SimParamSpec("SIM_GPS_LAG_MS", 120.0, 0.0, 2000.0, "ms", "GPS latency"),
    SimParamSpec("SIM_ACC_RND", 0.05, 0.0, 10.0, "m/s/s", "accelerometer white noise sigma"),
    SimParamSpec("SIM_GYR_RND", 0.1, 0.0, 100.0, "deg/s", "gyro white noise sigma"),
    SimParamSpec("SIM_BARO_RND", 0.1, 0.0, 10.0, "m", "barometer noise sigma as altitude"),
    SimParamSpec("SIM_MAG_RND", 3.0, 0.0, 1000.0, "mGauss", "magnetometer white noise sigma"),
    SimParamSpec("SIM_SPEEDUP", 1.0, 0.0, 1000.0, "", "real-time factor, 0 = as fast as possible"),
    SimParamSpec(
        "SIM_DIST_FX",
        0.0,
        -DIST_FORCE_MAX_N,
        DIST_FORCE_MAX_N,
        "N",
        "disturbance force W, body forward",
    ),
    SimParamSpec(
        "SIM_DIST_FY",
        0.0,
        -DIST_FORCE_MAX_N,
        DIST_FORCE_MAX_N,
        "N",
        "disturbance force W, body right",
    ),
    SimParamSpec(
        "SIM_DIST_FZ",
        0.0,
        -DIST_FORCE_MAX_N,
        DIST_FORCE_MAX_N,
        "N",
        "disturbance force W, body down",
    ),
    SimParamSpec(
        "SIM_DIST_MX",
        0.0,
        -DIST_MOMENT_MAX_NM,
        DIST_MOMENT_MAX_NM,
        "N.m",
        "disturbance moment W, roll",
    ),
    SimParamSpec(
        "SIM_DIST_MY",
        0.0,
        -DIST_MOMENT_MAX_NM,
        DIST_MOMENT_MAX_NM,
        "N.m",
        "disturbance moment W, pitch",
    ),
    SimParamSpec(
        "SIM_DIST_MZ",
        0.0,
        -DIST_MOMENT_MAX_NM,
        DIST_MOMENT_MAX_NM,
        "N.m",
        "disturbance moment W, yaw",
    ),
    SimParamSpec(
        "SIM_STOP_AT", 0.0, 0.0, STOP_AT_MAX_S, "s", "hold the world at this sim time, 0 = never"
    ),
)

_SPECS = {spec.name: spec for spec in SIM_PARAM_SPECS}
assert all(len(name) <= 16 for name in _SPECS)


class SimParamError(ValueError):
    """Unknown parameter name or unusable value."""


class SimParams:
    """Current values of every SIM_* parameter, in declaration order (= PARAM index)."""

    def __init__(self, initial: dict[str, float] | None = None) -> None:
        self._values = {spec.name: spec.default for spec in SIM_PARAM_SPECS}
        for name, value in (initial or {}).items():
            self.set(name, value)

    @staticmethod
    def spec(name: str) -> SimParamSpec:
        """The declaration of `name`, or SimParamError."""
        try:
            return _SPECS[name]
        except KeyError:
            raise SimParamError(f"unknown simulator parameter {name!r}") from None

    def names(self) -> list[str]:
        """All names, index order."""
        return [spec.name for spec in SIM_PARAM_SPECS]

    def __len__(self) -> int:
        return len(SIM_PARAM_SPECS)

    def index_of(self, name: str) -> int:
        """PARAM_VALUE index of `name`."""
        self.spec(name)
        return self.names().index(name)

    def name_at(self, index: int) -> str:
        """Name at PARAM index `index`, or SimParamError."""
        if not 0 <= index < len(SIM_PARAM_SPECS):
            raise SimParamError(f"parameter index {index} out of range 0..{len(self) - 1}")
        return SIM_PARAM_SPECS[index].name

    def get(self, name: str) -> float:
        """Current value (wire units)."""
        self.spec(name)
        return self._values[name]

    def set(self, name: str, value: float) -> float:
        """Set `name` (clamped to its range); returns the value now in force."""
        spec = self.spec(name)
        try:
            number = float(value)
        except (TypeError, ValueError):
            raise SimParamError(f"{name}: value must be a number, got {value!r}") from None
        if not math.isfinite(number):
            raise SimParamError(f"{name}: value must be finite, got {value!r}")
        number = min(spec.max, max(spec.min, number))
        self._values[name] = number
        return number

    def as_dict(self) -> dict[str, float]:
        """Snapshot of every value."""
        return dict(self._values)
