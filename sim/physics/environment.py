"""Environment and wind settings (frozen dataclasses) plus the ISA density model.

Why separate from the airframe: the same vehicle flies in different air. These are plain
settings; `sim.physics.params.build_params` turns them into the kernel's parameter vector.
Wind is the velocity of the air mass over the ground, NED, m/s ("blowing towards": a north
wind component of +5 moves the air, and a drifting vehicle, northwards).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

STANDARD_GRAVITY_M_S2 = 9.80665
ISA_T0_K = 288.15  # sea-level temperature
ISA_P0_PA = 101325.0  # sea-level pressure
ISA_LAPSE_K_M = 0.0065  # troposphere temperature lapse rate
ISA_R_J_KG_K = 287.05287  # specific gas constant of dry air
ISA_RHO0_KG_M3 = 1.225


def isa_density_kg_m3(altitude_amsl_m: float) -> float:
    """ISA troposphere density at a geopotential altitude (valid below 11 km), kg/m^3."""
    h = min(max(altitude_amsl_m, -1000.0), 11000.0)
    t = ISA_T0_K - ISA_LAPSE_K_M * h
    exponent = STANDARD_GRAVITY_M_S2 / (ISA_R_J_KG_K * ISA_LAPSE_K_M)
    p = ISA_P0_PA * (t / ISA_T0_K) ** exponent
    return p / (ISA_R_J_KG_K * t)


@dataclass(frozen=True, slots=True)
class EnvironmentConfig:
    """Gravity, air, ground and aerodynamic-model switches.

    `air_density_model`: "constant" uses `air_density_kg_m3`; "isa" computes the ISA density
    from the altitude above mean sea level (`home_alt_amsl_m` - NED z) every evaluation.
    The switches exist so analytic tests can isolate one effect (e.g. `rotor_inflow=False`
    makes T = b w^2 and Q = d w^2 exactly, `body_drag=False` gives pure free fall).
    """

    gravity_m_s2: float = STANDARD_GRAVITY_M_S2
    air_density_model: str = "constant"  # "constant" or "isa"
    air_density_kg_m3: float = ISA_RHO0_KG_M3
    home_alt_amsl_m: float = 0.0
    ground: bool = True  # ground plane at NED z = 0 (the CG rests there)
    ground_effect: bool = True  # Cheeseman-Bennett thrust gain near the ground
    ground_effect_max_gain: float = 1.25  # cap: the formula diverges at z = R/4
    rotor_inflow: bool = True  # momentum-theory inflow + blade-element thrust correction
    rotor_drag: bool = True  # hub force H and rolling moment R_m
    body_drag: bool = True  # 1/2 rho C_d A v|v|
    vortex_ring: bool = True  # VRS thrust loss and seeded fluctuation
    vrs_correlation_s: float = 0.05  # correlation time of the VRS thrust fluctuation

    def __post_init__(self) -> None:
        if self.air_density_model not in ("constant", "isa"):
            raise ValueError(
                f"air_density_model must be 'constant' or 'isa', got {self.air_density_model!r}"
            )
        for name in ("gravity_m_s2", "air_density_kg_m3", "vrs_correlation_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"{name} must be finite and > 0, got {value!r}")
        if not (math.isfinite(self.ground_effect_max_gain) and self.ground_effect_max_gain >= 1.0):
            raise ValueError("ground_effect_max_gain must be finite and >= 1")
        if not math.isfinite(self.home_alt_amsl_m):
            raise ValueError("home_alt_amsl_m must be finite")

    def density_at_home_kg_m3(self) -> float:
        """Air density at the home position (z = 0), kg/m^3."""
        if self.air_density_model == "isa":
            return isa_density_kg_m3(self.home_alt_amsl_m)
        return self.air_density_kg_m3


@dataclass(frozen=True, slots=True)
class Gust:
    """A "1-cosine" discrete gust: v(t) = peak (1 - cos(2 pi (t - start) / duration)) / 2.

    The air velocity rises smoothly from 0 to `peak_ned_m_s` at mid-gust and back to 0
    (MIL-F-8785C discrete gust shape, expressed in time rather than distance).
    """

    start_s: float
    duration_s: float
    peak_ned_m_s: tuple[float, float, float]

    def __post_init__(self) -> None:
        if not (math.isfinite(self.start_s) and self.start_s >= 0.0):
            raise ValueError("Gust.start_s must be finite and >= 0")
        if not (math.isfinite(self.duration_s) and self.duration_s > 0.0):
            raise ValueError("Gust.duration_s must be finite and > 0")
        if len(self.peak_ned_m_s) != 3 or not all(math.isfinite(v) for v in self.peak_ned_m_s):
            raise ValueError("Gust.peak_ned_m_s must be 3 finite numbers")


@dataclass(frozen=True, slots=True)
class WindConfig:
    """Steady wind, discrete gusts and Dryden turbulence (MIL-F-8785C, low altitude).

    Turbulence intensity is set the MIL-F-8785C way by `turbulence_w20_m_s`, the mean wind
    speed at 20 ft (6.1 m): light ~7.7 m/s (15 kt), moderate ~15.4 (30 kt), severe ~23 (45 kt);
    0 turns turbulence off. sigma_w = 0.1 W20, sigma_u = sigma_v = sigma_w /
    (0.177 + 0.000823 h)^0.4, L_w = h, L_u = L_v = h / (0.177 + 0.000823 h)^1.2 (h in ft,
    floored at 10 ft). The optional overrides replace those formulas with fixed values.
    The random stream is the vehicle model's seeded generator.
    """

    steady_ned_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    gusts: tuple[Gust, ...] = field(default_factory=tuple)
    turbulence_w20_m_s: float = 0.0
    turbulence_sigma_m_s: float | None = None  # override sigma_u = sigma_v
    turbulence_sigma_w_m_s: float | None = None  # override sigma_w
    turbulence_scale_m: float | None = None  # override L_u = L_v
    turbulence_scale_w_m: float | None = None  # override L_w

    def __post_init__(self) -> None:
        if len(self.steady_ned_m_s) != 3 or not all(math.isfinite(v) for v in self.steady_ned_m_s):
            raise ValueError("steady_ned_m_s must be 3 finite numbers")
        if not (math.isfinite(self.turbulence_w20_m_s) and self.turbulence_w20_m_s >= 0.0):
            raise ValueError("turbulence_w20_m_s must be finite and >= 0")
        for name in (
            "turbulence_sigma_m_s",
            "turbulence_sigma_w_m_s",
            "turbulence_scale_m",
            "turbulence_scale_w_m",
        ):
            value = getattr(self, name)
            if value is not None and not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"{name} must be None or finite and > 0")
        if not all(isinstance(g, Gust) for g in self.gusts):
            raise ValueError("gusts must be Gust instances")

    @property
    def turbulence_on(self) -> bool:
        """True when any turbulence intensity is set."""
        return (
            self.turbulence_w20_m_s > 0.0
            or self.turbulence_sigma_m_s is not None
            or self.turbulence_sigma_w_m_s is not None
        )
