"""Build the kernel's flat parameter vector from an Airframe + EnvironmentConfig + WindConfig.

Done once per model (and again when wind or the disturbance W changes); the kernel then only
reads `p[P_...]` (index constants in `sim.physics.layout`). Units SI.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from sim.physics import layout as L
from sim.physics.airframe import RHO_SEA_LEVEL_KG_M3, Airframe
from sim.physics.environment import EnvironmentConfig, WindConfig

RIG_AXES = {"roll": 0, "pitch": 1, "yaw": 2}
FRICTION_STIFFNESS_PER_STEP = 0.25  # regularised friction: (mu g / v_eps) dt <= this


def collective_parameter(airframe: Airframe) -> float:
    """theta_eff = lambda_0 + 4 C_T / (sigma a): blade-element thrust ~ (theta - lambda).

    For an ideally twisted blade C_T = (sigma a / 4)(theta_tip - lambda); lambda_0 =
    sqrt(C_T / 2) is the hover inflow ratio. Dimensionless (rad).
    """
    r = airframe.rotor
    ct = r.thrust_coefficient
    return math.sqrt(ct / 2.0) + 4.0 * ct / (r.solidity * r.lift_slope_per_rad)


def build_params(
    airframe: Airframe,
    environment: EnvironmentConfig,
    wind: WindConfig,
    *,
    physics_rate_hz: float = 1000.0,
    rig_axis: str | None = None,
    rig_pos_ned_m: Sequence[float] = (0.0, 0.0, 0.0),
    disturbance_force_frd_n: Sequence[float] = (0.0, 0.0, 0.0),
    disturbance_torque_frd_nm: Sequence[float] = (0.0, 0.0, 0.0),
) -> np.ndarray:
    """The parameter vector p (length N_PARAM) for `sim.physics.dynamics.step`."""
    p = np.zeros(L.N_PARAM)
    env = environment
    p[L.P_MASS] = airframe.mass_kg
    p[L.P_IXX], p[L.P_IYY], p[L.P_IZZ] = airframe.inertia_kg_m2
    p[L.P_GRAVITY] = env.gravity_m_s2
    p[L.P_RHO_REF] = RHO_SEA_LEVEL_KG_M3
    p[L.P_RHO] = env.air_density_kg_m3
    p[L.P_ISA] = 1.0 if env.air_density_model == "isa" else 0.0
    p[L.P_HOME_ALT] = env.home_alt_amsl_m
    p[L.P_CDA] = airframe.drag_coefficient * airframe.drag_area_m2 if env.body_drag else 0.0
    pos = airframe.rotor_positions_frd_m
    p[L.P_ROTOR_X : L.P_ROTOR_X + 4] = pos[:, 0]
    p[L.P_ROTOR_Y : L.P_ROTOR_Y + 4] = pos[:, 1]
    p[L.P_ROTOR_H] = airframe.rotor_height_m
    p[L.P_SPIN : L.P_SPIN + 4] = airframe.spin_directions
    r = airframe.rotor
    p[L.P_B] = r.thrust_coeff_n_s2
    p[L.P_D] = r.torque_coeff_nm_s2
    p[L.P_RADIUS] = r.radius_m
    p[L.P_AREA] = r.disc_area_m2
    p[L.P_JR] = r.inertia_kg_m2
    p[L.P_THETA] = collective_parameter(airframe)
    p[L.P_HUB_DRAG] = r.hub_drag_s_m if env.rotor_drag else 0.0
    p[L.P_ROLL_MOM] = r.rolling_moment_coeff if env.rotor_drag else 0.0
    vrs = env.vortex_ring and env.rotor_inflow
    p[L.P_VRS_LOSS] = r.vrs_thrust_loss if vrs else 0.0
    p[L.P_VRS_NOISE] = r.vrs_thrust_noise if vrs else 0.0
    p[L.P_VRS_TAU] = env.vrs_correlation_s
    p[L.P_INFLOW] = 1.0 if env.rotor_inflow else 0.0
    mot = airframe.motor
    p[L.P_MOTOR_MODEL] = 0.0 if mot.model == "dc" else 1.0
    p[L.P_KE] = mot.ke_v_s_rad
    p[L.P_RM] = mot.resistance_ohm
    p[L.P_LM] = mot.inductance_h
    p[L.P_FRICTION] = mot.friction_nm_s_rad
    p[L.P_TAU_UP] = mot.tau_up_s
    p[L.P_TAU_DOWN] = mot.tau_down_s
    p[L.P_WMAX] = r.omega_max_rad_s
    bat = airframe.battery
    p[L.P_CELLS] = bat.cells
    p[L.P_CAPACITY] = bat.capacity_ah * 3600.0
    p[L.P_RINT] = bat.internal_resistance_ohm
    p[L.P_I_AVIONICS] = bat.avionics_current_a
    n = len(bat.ocv_soc)
    p[L.P_OCV_N] = n
    p[L.P_OCV_SOC : L.P_OCV_SOC + n] = bat.ocv_soc
    p[L.P_OCV_V : L.P_OCV_V + n] = bat.ocv_v_per_cell
    p[L.P_GROUND] = 1.0 if env.ground else 0.0
    p[L.P_GROUND_MU] = airframe.ground_friction
    p[L.P_GEAR_H] = airframe.rotor_height_landed_m
    p[L.P_GE] = 1.0 if env.ground_effect else 0.0
    p[L.P_GE_MAX] = env.ground_effect_max_gain
    dt = 1.0 / physics_rate_hz
    g = env.gravity_m_s2
    mu = airframe.ground_friction
    p[L.P_V_EPS] = max(0.02, mu * g * dt / FRICTION_STIFFNESS_PER_STEP)
    arm = airframe.arm_length_m
    p[L.P_R_EPS] = max(
        0.02, mu * g * airframe.mass_kg * arm * dt / (airframe.inertia_kg_m2[2] * 0.25)
    )
    set_wind_params(p, wind)
    set_disturbance_params(p, disturbance_force_frd_n, disturbance_torque_frd_nm)
    if rig_axis is None:
        p[L.P_RIG_AXIS] = -1.0
    else:
        if rig_axis not in RIG_AXES:
            raise ValueError(
                f"rig_axis must be None or one of {sorted(RIG_AXES)}, got {rig_axis!r}"
            )
        p[L.P_RIG_AXIS] = RIG_AXES[rig_axis]
    p[L.P_RIG_POS : L.P_RIG_POS + 3] = _vec3(rig_pos_ned_m, "rig_pos_ned_m")
    # reciprocals for the derivative (multiplying is ~5x cheaper than dividing)
    with np.errstate(divide="ignore"):  # a zero gives inf, as the division would
        for inv, value in (
            (L.P_INV_MASS, L.P_MASS),
            (L.P_INV_IXX, L.P_IXX),
            (L.P_INV_IYY, L.P_IYY),
            (L.P_INV_IZZ, L.P_IZZ),
            (L.P_INV_JR, L.P_JR),
            (L.P_INV_RM, L.P_RM),
        ):
            p[inv] = np.float64(1.0) / p[value]
    return p


def set_wind_params(p: np.ndarray, wind: WindConfig) -> None:
    """Write the wind section of p in place (steady wind, gusts, turbulence)."""
    if len(wind.gusts) > L.GUST_MAX:
        raise ValueError(f"at most {L.GUST_MAX} gusts are supported, got {len(wind.gusts)}")
    p[L.P_WIND : L.P_WIND + 3] = wind.steady_ned_m_s
    p[L.P_TURB_ON] = 1.0 if wind.turbulence_on else 0.0
    p[L.P_TURB_W20] = wind.turbulence_w20_m_s
    p[L.P_TURB_SIGMA] = wind.turbulence_sigma_m_s or 0.0
    p[L.P_TURB_SIGMA_W] = wind.turbulence_sigma_w_m_s or 0.0
    p[L.P_TURB_L] = wind.turbulence_scale_m or 0.0
    p[L.P_TURB_L_W] = wind.turbulence_scale_w_m or 0.0
    if wind.turbulence_on and wind.turbulence_w20_m_s == 0.0:
        # sigma overrides alone: the missing one follows the MIL-F-8785C low-altitude ratio
        # at 20 ft (sigma_uv / sigma_w = 1 / (0.177 + 0.000823 * 20)^0.4 = 1.93)
        ratio = 1.0 / (0.177 + 0.000823 * 20.0) ** 0.4
        if p[L.P_TURB_SIGMA] == 0.0:
            p[L.P_TURB_SIGMA] = p[L.P_TURB_SIGMA_W] * ratio
        if p[L.P_TURB_SIGMA_W] == 0.0:
            p[L.P_TURB_SIGMA_W] = p[L.P_TURB_SIGMA] / ratio
    p[L.P_GUST_N] = len(wind.gusts)
    p[L.P_GUST : L.P_GUST + L.GUST_MAX * L.GUST_STRIDE] = 0.0
    for k, gust in enumerate(wind.gusts):
        base = L.P_GUST + k * L.GUST_STRIDE
        p[base] = gust.start_s
        p[base + 1] = gust.duration_s
        p[base + 2 : base + 5] = gust.peak_ned_m_s


def set_disturbance_params(
    p: np.ndarray, force_frd_n: Sequence[float], torque_frd_nm: Sequence[float]
) -> None:
    """Write the paper's disturbance vector W (body force and torque) into p in place."""
    p[L.P_DIST_F : L.P_DIST_F + 3] = _vec3(force_frd_n, "force_frd_n")
    p[L.P_DIST_M : L.P_DIST_M + 3] = _vec3(torque_frd_nm, "torque_frd_nm")


def _vec3(value: Sequence[float], name: str) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be 3 numbers, got {value!r}") from exc
    if arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be 3 finite numbers, got {value!r}")
    return arr
