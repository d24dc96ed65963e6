"""Rotor aerodynamics: momentum-theory inflow, blade-element thrust correction, hub loads.

Pure numba kernels (no I/O, no state). Conventions, per rotor:
- `x = V_c / V_h`: climb ratio. V_c is the rotor's speed relative to the air along its
  thrust axis, positive in climb (air enters the disc from above); V_h = sqrt(T / (2 rho A))
  is the hover induced velocity of the current thrust (eq. 15).
- `mu = V_xy / V_h`: in-plane (edgewise) air speed over V_h.
- the induced velocity v_i is positive along the slipstream (down through the disc in hover);
  the functions return v_i / V_h.

Inflow model (v_i / V_h as a function of x and mu):
- climb and level flight, x >= 0: Glauert's forward-flight inflow (eq. 25 read as
  v_i = V_h^2 / sqrt((V cos a)^2 + (V sin a + v_i)^2)), solved by a safeguarded Newton
  iteration with a fixed number of steps. At mu = 0 it is exactly eq. 27 (normal working
  state): v_i / V_h = -x/2 + sqrt(x^2/4 + 1) (0.618 at x = 1).
- axial descent, the empirical branches (`axial_induced_ratio`): vortex-ring state
  -2 <= x < 0 by the polynomial of eq. 29 read (MODEL.md) as
  v_i / V_h = 1 + K1 x + K2 x^2 + K3 x^3 + K4 x^4 (K1..K4 = -1.125, -1.372, -1.718, -0.655;
  peak 2.09 at x = -1.45). The paper prints a leading minus because its V_i is measured
  against the thrust; here v_i is along the slipstream, so the polynomial is positive.
  Windmill state x < -2 by eq. 28: v_i / V_h = -x/2 - sqrt(x^2/4 - 1) (0.5 at x = -2.5).
  The polynomial gives 1.026 at x = -2 where eq. 28 gives 1.0 (a 2.6 % jump), so over
  -2.2 <= x <= -2.0 the value is blended from eq. 28 to eq. 29 with a smoothstep weight
  (C1-continuous; both formulas exact outside the band).
- descent with in-plane speed: the axial value scaled by the level-flight Glauert reduction
  G(0, mu), blended to the full Glauert solution between mu = 0.6 and mu = 1.2 (below
  mu ~ 0.58 the Glauert equation in descent has several roots; above it one). The result is
  continuous in x and mu and equals the axial branches at mu = 0.

Thrust: T = b w^2 (rho / rho_ref) (theta - lambda) / (theta - lambda_0), the blade-element
thrust of an ideally twisted blade, where lambda = (V_c + v_i) / (w R) is the actual inflow
ratio and lambda_0 the hover one; theta - lambda_0 = 4 C_T / (sigma a). In hover in still air
lambda = lambda_0 and the correction is exactly 1. T and v_i are solved together: in climb
and level flight by one Newton iteration on the combined Glauert/blade-element equation
(`_solve_thrust_climb`), in descent by a bracketed Newton/secant iteration on T
(`_solve_thrust`); both deterministic with capped step counts. Torque:
Q = d w^2 (rho / rho_ref) + (T (V_c + v_i) - T_0 v_0) / w, the hover torque plus the change of
ideal induced/climb power.
"""

from __future__ import annotations

import math

from numba import njit

from sim.physics import layout as L

VRS_K1 = -1.125  # eq. 29 coefficients
VRS_K2 = -1.372
VRS_K3 = -1.718
VRS_K4 = -0.655
VRS_KAPPA = 1.0
WINDMILL_BLEND_LO = -2.2  # below: pure eq. 28
WINDMILL_BLEND_HI = -2.0  # above: pure eq. 29
MU_GLAUERT_LO = 0.6  # descent: below this in-plane ratio the axial empirical model rules
MU_GLAUERT_HI = 1.2  # descent: above this the Glauert solution rules
MU_VRS_FADE = 0.6  # the VRS thrust loss / noise fade out by this in-plane ratio
NEWTON_STEPS = 12  # at most; stops earlier once converged to 1e-13
THRUST_STEPS = 8  # at most; stops earlier once converged to 1e-12 of the hover thrust
OMEGA_EPS_RAD_S = 1e-6


@njit(cache=True)
def smoothstep(t: float) -> float:
    """3 t^2 - 2 t^3 clamped to [0, 1]: a C1 blend weight."""
    if t <= 0.0:
        return 0.0
    if t >= 1.0:
        return 1.0
    return t * t * (3.0 - 2.0 * t)


@njit(cache=True)
def climb_ratio(x: float) -> float:
    """Eq. 27, normal working state: v_i / V_h = -x/2 + sqrt(x^2/4 + 1)."""
    return -0.5 * x + math.sqrt(0.25 * x * x + 1.0)


@njit(cache=True)
def windmill_ratio(x: float) -> float:
    """Eq. 28, windmill brake state (x <= -2): v_i / V_h = -x/2 - sqrt(x^2/4 - 1)."""
    return -0.5 * x - math.sqrt(max(0.25 * x * x - 1.0, 0.0))


@njit(cache=True)
def vrs_polynomial_ratio(x: float) -> float:
    """Eq. 29 as corrected in MODEL.md: v_i / V_h = kappa + K1 x + K2 x^2 + K3 x^3 + K4 x^4."""
    return VRS_KAPPA + x * (VRS_K1 + x * (VRS_K2 + x * (VRS_K3 + x * VRS_K4)))


@njit(cache=True)
def axial_induced_ratio(x: float) -> float:
    """v_i / V_h in purely axial flow for climb ratio x = V_c / V_h (all three states)."""
    if x >= 0.0:
        return climb_ratio(x)
    if x >= WINDMILL_BLEND_HI:
        return vrs_polynomial_ratio(x)
    if x <= WINDMILL_BLEND_LO:
        return windmill_ratio(x)
    w = smoothstep((x - WINDMILL_BLEND_LO) / (WINDMILL_BLEND_HI - WINDMILL_BLEND_LO))
    return w * vrs_polynomial_ratio(x) + (1.0 - w) * windmill_ratio(x)


@njit(cache=True)
def glauert_induced_ratio(x: float, mu: float) -> float:
    """Root of v sqrt(mu^2 + (x + v)^2) = 1 (eq. 25 normalised by V_h), v = v_i / V_h.

    Safeguarded Newton on the bracket (0, v_hi] with v_hi = min(eq. 27 value, 1/mu): both
    are upper bounds of the root. Unique root for x >= 0 or mu > 0.58; fixed step count.
    """
    if x == 0.0:  # level flight: v^4 + mu^2 v^2 - 1 = 0 in closed form (1 at mu = 0)
        m2 = mu * mu
        return math.sqrt(0.5 * (math.sqrt(m2 * m2 + 4.0) - m2))
    hi = climb_ratio(x)
    if mu > 0.0:
        hi = min(hi, 1.0 / mu)
    lo = 0.0
    v = hi
    for _ in range(NEWTON_STEPS):
        s = x + v
        r = math.sqrt(mu * mu + s * s)
        g = v * r - 1.0
        if g == 0.0:
            return v
        if g > 0.0:
            hi = v
        else:
            lo = v
        dg = r + v * s / r if r > 0.0 else 1.0
        v_new = v - g / dg if dg > 0.0 else 0.5 * (lo + hi)
        if not (lo < v_new < hi):
            v_new = 0.5 * (lo + hi)
        if abs(v_new - v) <= 1e-13 * v_new:
            return v_new  # converged (deterministic: depends only on the inputs)
        v = v_new
    return v


@njit(cache=True)
def induced_velocity_ratio(x: float, mu: float) -> float:
    """v_i / V_h for climb ratio x = V_c / V_h and in-plane ratio mu = V_xy / V_h >= 0."""
    if x >= 0.0:
        return glauert_induced_ratio(x, mu)
    ratio = axial_induced_ratio(x) * glauert_induced_ratio(0.0, mu)
    w = smoothstep((mu - MU_GLAUERT_LO) / (MU_GLAUERT_HI - MU_GLAUERT_LO))
    if w > 0.0:
        ratio = (1.0 - w) * ratio + w * glauert_induced_ratio(x, mu)
    return ratio


@njit(cache=True)
def vrs_severity(x: float, mu: float) -> float:
    """0..1 strength of the vortex-ring state: sin^2(pi x / 2) on -2 < x < 0, faded by mu."""
    if x >= 0.0 or x <= -2.0:
        return 0.0
    s = math.sin(0.5 * math.pi * x)
    return s * s * (1.0 - smoothstep(mu / MU_VRS_FADE))


@njit(cache=True)
def ground_effect_gain(
    height_m: float, radius_m: float, inplane_m_s: float, v_i_m_s: float, max_gain: float
) -> float:
    """Cheeseman-Bennett thrust gain T_IGE / T_OGE = 1 / (1 - (R/4z)^2 / (1 + (V/v_i)^2)).

    `height_m` is the rotor disc height above the ground; the gain is capped at `max_gain`
    (the formula diverges at z = R/4) and is 1 far from the ground.
    """
    if height_m <= 0.0:
        return max_gain
    k = radius_m / (4.0 * height_m)
    k = k * k
    if v_i_m_s > 0.0:
        ratio = inplane_m_s / v_i_m_s
        k = k / (1.0 + ratio * ratio)
    if k >= 1.0 - 1.0 / max_gain:
        return max_gain
    return 1.0 / (1.0 - k)


@njit(cache=True)
def _thrust_residual(thrust, t0, v_c, v_inplane, tip_speed, two_rho_a, theta, margin0):
    """F(T) = T - T_bet(lambda(v_i(T))) and v_i: zero at the consistent thrust."""
    t_iter = max(thrust, 1e-6 * t0)
    v_h = math.sqrt(t_iter / two_rho_a)  # eq. 15
    v_i = v_h * induced_velocity_ratio(v_c / v_h, v_inplane / v_h)
    lam = (v_c + v_i) / tip_speed
    return thrust - t0 * (theta - lam) / margin0, v_i


@njit(cache=True)
def _solve_thrust_climb(t0, v_c, v_inplane, tip_speed, two_rho_a, theta, margin0):
    """Climb / level / forward flight (V_c >= 0): one Newton iteration on v_i directly.

    Glauert (eq. 25) and the blade-element thrust combine into
    F(v) = v sqrt(V_xy^2 + (V_c + v)^2) - t0 (theta - (V_c + v) / wR) / (margin0 2 rho A) = 0,
    convex and increasing in v with F(v_h0) >= 0, so Newton from the hover value v_h0 falls
    monotonically onto the unique root. Still air hover returns (t0, v_h0) exactly.
    """
    v_h0 = math.sqrt(t0 / two_rho_a)
    if v_c == 0.0 and v_inplane == 0.0:
        return t0, v_h0
    k = t0 / (margin0 * two_rho_a)
    v = v_h0
    for _ in range(NEWTON_STEPS):
        s = v_c + v
        big_s = math.sqrt(v_inplane * v_inplane + s * s)
        f = v * big_s - k * (theta - s / tip_speed)
        df = big_s + v * s / big_s + k / tip_speed
        v_new = max(v - f / df, 0.0)
        if abs(v_new - v) <= 1e-13 * v_h0:
            v = v_new
            break
        v = v_new
    return t0 * (theta - (v_c + v) / tip_speed) / margin0, v


@njit(cache=True)
def _solve_thrust(t0, v_c, v_inplane, tip_speed, two_rho_a, theta, margin0):
    """Thrust consistent with blade-element inflow and momentum-theory induced velocity.

    Safeguarded Newton/secant on F(T) = T - t0 (theta - lambda(T)) / (theta - lambda_0),
    bracketed by [0, t0 (theta - V_c / wR) / margin0] (v_i >= 0 bounds lambda below).
    The first slope is analytic (exact for Glauert inflow in climb / level flight), later
    ones are secants. At most THRUST_STEPS steps, stopping once |dT| < 1e-12 t0.
    Exactly t0 in hover in still air (F(t0) == 0 there). Returns (thrust, v_i).
    """
    hi = t0 * (theta - v_c / tip_speed) / margin0
    if hi <= 0.0:
        return 0.0, 0.0  # climbing faster than the blades can push air: no thrust
    if v_c >= 0.0:
        return _solve_thrust_climb(t0, v_c, v_inplane, tip_speed, two_rho_a, theta, margin0)
    lo = 0.0
    thrust = min(t0, hi)
    f, v_i = _thrust_residual(thrust, t0, v_c, v_inplane, tip_speed, two_rho_a, theta, margin0)
    t_prev = -1.0
    f_prev = 0.0
    for _ in range(THRUST_STEPS):
        if f == 0.0:
            return thrust, v_i
        if f > 0.0:
            hi = thrust
        else:
            lo = thrust
        if t_prev >= 0.0 and f != f_prev:
            slope = (f - f_prev) / (thrust - t_prev)
        else:
            t_iter = max(thrust, 1e-6 * t0)
            if v_c >= 0.0:  # Glauert: d v_i / dT = 1 / (2 rho A (S + v_i (V_c + v_i) / S))
                s = v_c + v_i
                big_s = math.sqrt(v_inplane * v_inplane + s * s)
                dvi = 1.0 / (two_rho_a * (big_s + v_i * s / big_s))
            else:  # descent: the hover scaling v_i ~ sqrt(T)
                dvi = v_i / (2.0 * t_iter)
            slope = 1.0 + t0 / margin0 * dvi / tip_speed
        t_new = thrust - f / slope if slope > 0.0 else 0.5 * (lo + hi)
        if not (lo < t_new < hi):
            t_new = 0.5 * (lo + hi)
        t_prev = thrust
        f_prev = f
        converged = abs(t_new - thrust) <= 1e-12 * t0
        thrust = t_new
        f, v_i = _thrust_residual(thrust, t0, v_c, v_inplane, tip_speed, two_rho_a, theta, margin0)
        if converged:
            break
    return thrust, v_i


@njit(cache=True)
def rotor_loads(
    omega: float,
    vx: float,
    vy: float,
    vz: float,
    rho: float,
    p,
    vrs_on: bool,
    vrs_noise: float,
    ge_height_m: float,
    ge_on: bool,
    ge_max: float,
):
    """Aerodynamic loads of one rotor from its hub's air-relative velocity (rotor frame = FRD).

    `vx, vy, vz`: hub velocity relative to the air, body FRD, m/s (vz > 0: descending).
    Returns (thrust_n, torque_nm, hub_fx_n, hub_fy_n, roll_mx_nm, roll_my_nm, v_i_m_s,
    vrs_severity). The rolling moment and hub force still need the rotor's spin sign for
    R_m: the caller multiplies (roll_mx, roll_my) by -spin.
    """
    if omega < OMEGA_EPS_RAD_S:
        return 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    rho_ratio = rho / p[L.P_RHO_REF]
    w2 = omega * omega
    t0 = p[L.P_B] * w2 * rho_ratio  # eq. 8 thrust in hover, still air
    q0 = p[L.P_D] * w2 * rho_ratio
    v_inplane = math.sqrt(vx * vx + vy * vy)
    v_c = -vz  # climb speed along the thrust axis (thrust is along -z FRD)
    two_rho_a = 2.0 * rho * p[L.P_AREA]
    v_i = 0.0
    severity = 0.0
    if p[L.P_INFLOW] > 0.5:
        tip_speed = omega * p[L.P_RADIUS]
        v_h0 = math.sqrt(t0 / two_rho_a)  # eq. 15 at the hover thrust of this speed
        lam0 = v_h0 / tip_speed
        theta = p[L.P_THETA]
        margin0 = theta - lam0
        thrust, v_i = _solve_thrust(t0, v_c, v_inplane, tip_speed, two_rho_a, theta, margin0)
        v_h = math.sqrt(max(thrust, 1e-6 * t0) / two_rho_a)
        torque = q0 + (thrust * (v_c + v_i) - t0 * v_h0) / omega
        if vrs_on:
            severity = vrs_severity(v_c / v_h, v_inplane / v_h)
            if severity > 0.0:
                thrust *= (1.0 - p[L.P_VRS_LOSS] * severity) * (
                    1.0 + p[L.P_VRS_NOISE] * severity * vrs_noise
                )
                thrust = max(thrust, 0.0)
    else:
        thrust = t0
        torque = q0
    if ge_on:
        thrust *= ground_effect_gain(ge_height_m, p[L.P_RADIUS], v_inplane, v_i, ge_max)
    # hub force: opposes the in-plane air velocity, proportional to thrust (eq. 1-6 H_x, H_y)
    k_h = p[L.P_HUB_DRAG] * thrust
    # rolling moment magnitude k T v / w (advancing-blade lift), sign applied by the caller
    k_r = p[L.P_ROLL_MOM] * thrust / omega
    return thrust, torque, -k_h * vx, -k_h * vy, k_r * vx, k_r * vy, v_i, severity
