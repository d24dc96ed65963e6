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
(`_solve_thrust_climb`), in descent below the Glauert blend by a bracketed Newton iteration on
V_h = sqrt(T / (2 rho A)) with the analytic slope of the axial/empirical inflow
(`_solve_descent_vh`: it starts from the hover value without a square root), and otherwise
by a bracketed Newton/secant iteration on T (`_solve_thrust_general`; secant steps where the
Glauert blend rules, mu > 0.6); all deterministic with capped step counts, stopping as soon as
the next step would be below the tolerance (quadratic convergence: about 2-3 steps). Torque:
Q = d w^2 (rho / rho_ref) + (T (V_c + v_i) - T_0 v_0) / w, the hover torque plus the change of
ideal induced/climb power.

Speed: this runs 16 times per RK4 sub-step (4 rotors x 4 stages). The derivative solves the
four rotors in lockstep (`sim.physics.rotor_lanes.rotor_loads4`: one Newton step of every
rotor per round, bit for bit these per-rotor solvers' arithmetic); `rotor_loads` /
`rotor_loads_with` are the one-rotor reference the lanes are tested against.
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
THRUST_STEPS = 12  # at most; stops earlier once converged to 1e-12 of the hover thrust
# Newton (quadratic) steps are accepted once a step is below this fraction of the scale: the
# error left after it is ~ (step / scale)^2 <= 1e-14 of it, the iterations' 1e-13 / 1e-12.
NEWTON_ACCEPT = 1e-7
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


@njit(cache=True, inline="always")
def vrs_severity(x: float, mu: float) -> float:
    """0..1 strength of the vortex-ring state: sin^2(pi x / 2) on -2 < x < 0, faded by mu.

    The fade 1 - smoothstep(mu / MU_VRS_FADE) is taken first: where it is exactly 0 (forward
    flight, mu >= MU_VRS_FADE) the severity is exactly 0 without the sin().
    """
    if x >= 0.0 or x <= -2.0:
        return 0.0
    fade = 1.0 - smoothstep(mu / MU_VRS_FADE)
    if fade == 0.0:
        return 0.0
    s = math.sin(0.5 * math.pi * x)
    return s * s * fade


@njit(cache=True, inline="always")
def ground_effect_gain(
    height_m: float, radius_m: float, inplane_m_s: float, v_i_m_s: float, max_gain: float
) -> float:
    """Cheeseman-Bennett thrust gain T_IGE / T_OGE = 1 / (1 - (R/4z)^2 / (1 + (V/v_i)^2)).

    `height_m` is the rotor disc height above the ground; the gain is capped at `max_gain`
    (the formula diverges at z = R/4) and is 1 far from the ground.
    """
    if height_m <= 0.0:
        return max_gain
    # k = (R / 4z)^2 / (1 + (V / v_i)^2) = num / den with num = R^2 v_i^2 and
    # den = 16 z^2 (v_i^2 + V^2), so the gain 1 / (1 - k) = den / (den - num): one division.
    # The cap 1 / (1 - k) >= max_gain reads max_gain num >= (max_gain - 1) den (den > num > 0).
    r2 = radius_m * radius_m
    z2 = 16.0 * height_m * height_m
    if v_i_m_s > 0.0:
        vi2 = v_i_m_s * v_i_m_s
        num = r2 * vi2
        den = z2 * (vi2 + inplane_m_s * inplane_m_s)
    else:
        num = r2
        den = z2
    if max_gain * num >= (max_gain - 1.0) * den:
        return max_gain
    return den / (den - num)


@njit(cache=True)
def axial_induced_slope(x: float) -> float:
    """d(v_i / V_h) / dx of `axial_induced_ratio` for x < 0 (VRS, blend and windmill)."""
    d_poly = VRS_K1 + x * (2.0 * VRS_K2 + x * (3.0 * VRS_K3 + x * 4.0 * VRS_K4))
    if x >= WINDMILL_BLEND_HI:
        return d_poly
    root = math.sqrt(max(0.25 * x * x - 1.0, 0.0))
    d_wind = -0.5 - 0.25 * x / root if root > 0.0 else -math.inf
    if x <= WINDMILL_BLEND_LO:
        return d_wind
    span = WINDMILL_BLEND_HI - WINDMILL_BLEND_LO
    t = (x - WINDMILL_BLEND_LO) / span
    w = smoothstep(t)
    dw = 6.0 * t * (1.0 - t) / span
    return dw * (vrs_polynomial_ratio(x) - windmill_ratio(x)) + w * d_poly + (1.0 - w) * d_wind


@njit(cache=True)
def _thrust_residual(thrust, t0, v_c, v_inplane, inv_tip, inv_two_rho_a, theta, inv_margin0):
    """F(T) = T - T_bet(lambda(v_i(T))), v_i, and dv_i/dT (NaN where only a secant is known).

    Zero at the consistent thrust. dv_i/dT is analytic for descent (v_c < 0) below the
    Glauert blend (mu <= MU_GLAUERT_LO), where v_i = V_h r(x) G(mu) with r the axial ratio and
    G the level-flight Glauert reduction (G^4 + mu^2 G^2 = 1):
    dv_i/dV_h = G (r - x r'(x)) + r mu^2 G / (2 G^2 + mu^2), dV_h/dT = 1 / (4 rho A V_h).
    """
    t_iter = max(thrust, 1e-6 * t0)
    v_h = math.sqrt(t_iter * inv_two_rho_a)  # eq. 15
    inv_vh = 1.0 / v_h
    x = v_c * inv_vh
    mu = v_inplane * inv_vh
    if x < 0.0 and mu <= MU_GLAUERT_LO:
        g = 1.0 if mu == 0.0 else glauert_induced_ratio(0.0, mu)
        r = axial_induced_ratio(x)
        v_i = v_h * (r * g)
        dvi_dt = math.nan
        if thrust > 1e-6 * t0:
            m2 = mu * mu
            dvi_dvh = g * (r - x * axial_induced_slope(x)) + r * m2 * g / (2.0 * g * g + m2)
            dvi_dt = dvi_dvh * 0.5 * inv_two_rho_a * inv_vh
    else:
        v_i = v_h * induced_velocity_ratio(x, mu)
        dvi_dt = math.nan
    f = thrust - t0 * (theta - (v_c + v_i) * inv_tip) * inv_margin0
    return f, v_i, dvi_dt


@njit(cache=True, inline="always")
def _solve_thrust_climb(t0, v_h0, v_c, v_inplane, inv_tip, inv_two_rho_a, theta, inv_margin0):
    """Climb / level / forward flight (V_c >= 0): one Newton iteration on v_i directly.

    Glauert (eq. 25) and the blade-element thrust combine into
    F(v) = v sqrt(V_xy^2 + (V_c + v)^2) - t0 (theta - (V_c + v) / wR) / (margin0 2 rho A) = 0,
    convex and increasing in v with F(v_h0) >= 0, so Newton from the hover value v_h0 falls
    monotonically onto the unique root. Still air hover returns (t0, v_h0) exactly.
    """
    if v_c == 0.0 and v_inplane == 0.0:
        return t0, v_h0
    k = t0 * inv_margin0 * inv_two_rho_a
    k_tip = k * inv_tip
    v2 = v_inplane * v_inplane
    v = v_h0
    accept = NEWTON_ACCEPT * v_h0  # error after such a step: ~ step^2 / (2 v) <= 5e-15 v
    for _ in range(NEWTON_STEPS):
        s = v_c + v
        s2 = v2 + s * s
        big_s = math.sqrt(s2)
        f = v * big_s - k * (theta - s * inv_tip)
        # f / f', f' = S + v s / S + k / wR
        v_new = max(v - f * big_s / (s2 + v * s + k_tip * big_s), 0.0)
        if abs(v_new - v) <= accept:
            v = v_new
            break
        v = v_new
    return t0 * (theta - (v_c + v) * inv_tip) * inv_margin0, v


@njit(cache=True, inline="always")
def _solve_thrust(t0, v_h0, v_c, v_inplane, inv_tip, inv_two_rho_a, theta, inv_margin0):
    """Thrust consistent with blade-element inflow and momentum-theory induced velocity.

    Climb and level flight (V_c >= 0): `_solve_thrust_climb`. Descent: `_solve_descent_vh`
    (Newton on V_h, below the Glauert blend), else `_solve_thrust_general` (Newton/secant on
    T, any in-plane speed). Returns (thrust, v_i, V_h): V_h = sqrt(T / (2 rho A)) when the
    solver knows it without a square root, else 0.0. Exactly (t0, v_h0) in hover in still
    air.
    """
    hi = t0 * (theta - v_c * inv_tip) * inv_margin0
    if hi <= 0.0:
        return 0.0, 0.0, 0.0  # climbing faster than the blades can push air: no thrust
    if v_c >= 0.0:
        thrust, v_i = _solve_thrust_climb(
            t0, v_h0, v_c, v_inplane, inv_tip, inv_two_rho_a, theta, inv_margin0
        )
        return thrust, v_i, 0.0
    thrust, v_i, v_h = _solve_descent_vh(
        t0, v_h0, v_c, v_inplane, inv_tip, inv_two_rho_a, theta, inv_margin0, hi
    )
    if thrust >= 0.0:
        return thrust, v_i, v_h
    thrust, v_i = _solve_thrust_general(
        t0, v_h0, v_c, v_inplane, inv_tip, inv_two_rho_a, theta, inv_margin0
    )
    return thrust, v_i, 0.0


DESCENT_RUNNING = 0
DESCENT_DONE = 1
DESCENT_LEFT = 2  # the iterate left the region (mu > MU_GLAUERT_LO)


@njit(cache=True)
def descent_vh_step(
    u, inv_u, lo, hi_u, t0, v_c, v_inplane, inv_tip, theta, inv_margin0, c_a, accept
):
    """One Newton step of `_solve_descent_vh` (and of the rotor lanes' descent solve, which is
    why it is a function of its own: both run exactly this arithmetic) from the iterate
    u = V_h (1 / u = inv_u) in the bracket [lo, hi_u]: (status, u, inv_u, lo, hi_u, thrust,
    v_i), status one of DESCENT_RUNNING (u, inv_u: the next iterate), DESCENT_DONE (u = V_h of
    the solution, thrust and v_i its loads) or DESCENT_LEFT (`_solve_thrust_general` must
    decide)."""
    mu = v_inplane * inv_u
    if mu > MU_GLAUERT_LO:
        return DESCENT_LEFT, u, inv_u, lo, hi_u, 0.0, 0.0
    k_slope = t0 * inv_margin0 * inv_tip
    x = v_c * inv_u
    r = axial_induced_ratio(x)
    if mu == 0.0:
        g = 1.0
        extra = 0.0
    else:
        m2 = mu * mu
        s = math.sqrt(m2 * m2 + 4.0)
        g = math.sqrt(0.5 * (s - m2))
        extra = r * m2 * g / s
    v_i = u * (r * g)
    dvi_du = g * (r - x * axial_induced_slope(x)) + extra
    f = c_a * u * u - t0 * (theta - (v_c + v_i) * inv_tip) * inv_margin0
    if f > 0.0:
        hi_u = u
    else:
        lo = u
    slope = 2.0 * c_a * u + k_slope * dvi_du
    den = u * slope - f  # u_new = u - f / slope = den / slope, 1 / u_new = slope / den
    if slope > 0.0 and den > 0.0:
        u_new = den / slope
        inv_new = slope / den
        step = u_new - u
        if abs(step) <= accept:
            return DESCENT_DONE, u_new, inv_new, lo, hi_u, c_a * u_new * u_new, v_i + dvi_du * step
        if lo < u_new < hi_u:
            return DESCENT_RUNNING, u_new, inv_new, lo, hi_u, 0.0, 0.0
    u = 0.5 * (lo + hi_u)
    return DESCENT_RUNNING, u, 1.0 / u, lo, hi_u, 0.0, 0.0


@njit(cache=True, inline="always")
def _solve_descent_vh(t0, v_h0, v_c, v_inplane, inv_tip, inv_two_rho_a, theta, inv_margin0, hi):
    """Descent (V_c < 0) below the Glauert blend: safeguarded Newton on u = V_h (eq. 15).

    The same equation as `_solve_thrust_general` with u as the unknown: T = 2 rho A u^2 and
    v_i = u r(V_c / u) G(V_xy / u) (r the axial ratio of eq. 28/29, G the level-flight Glauert
    reduction, G^4 + mu^2 G^2 = 1), F(u) = 2 rho A u^2 - t0 (theta - (V_c + v_i) / wR) / margin0,
    F'(u) = 4 rho A u + t0 / (wR margin0) dv_i/du, dv_i/du = G (r - x r'(x)) + r mu^2 G / s with
    s = sqrt(mu^4 + 4) = 2 G^2 + mu^2. Why: it starts at the hover value u = v_h0 with no square
    root and needs one square root less per step than iterating on T (two in axial flow
    fewer). Bracket [1e-3 v_h0, sqrt(hi / (2 rho A))] (T between 1e-6 t0 and the zero-inflow
    bound `hi`); a step leaving it bisects; a step below NEWTON_ACCEPT / 2 of v_h0 is the
    last (T within ~1e-14 of the root, as in `_solve_thrust_general`). Returns (T, v_i, u),
    or (-1, 0, 0) when an iterate leaves the region (mu > MU_GLAUERT_LO) or the steps run out:
    the caller then solves with `_solve_thrust_general`.
    """
    c_a = 1.0 / inv_two_rho_a  # 2 rho A
    lo = 1e-3 * v_h0
    hi_u = math.sqrt(hi * inv_two_rho_a)
    u = v_h0
    if u >= hi_u:
        u = hi_u
    inv_u = 1.0 / u
    accept = 0.5 * NEWTON_ACCEPT * v_h0
    for _ in range(THRUST_STEPS):
        status, u, inv_u, lo, hi_u, thrust, v_i = descent_vh_step(
            u, inv_u, lo, hi_u, t0, v_c, v_inplane, inv_tip, theta, inv_margin0, c_a, accept
        )
        if status == DESCENT_DONE:
            return thrust, v_i, u
        if status == DESCENT_LEFT:
            break
    return -1.0, 0.0, 0.0


@njit(cache=True)
def _solve_thrust_general(t0, v_h0, v_c, v_inplane, inv_tip, inv_two_rho_a, theta, inv_margin0):
    """Descent thrust, any in-plane speed: the general solver behind `_solve_thrust`.

    Safeguarded Newton on F(T) = T - t0 (theta - lambda(T)) / (theta - lambda_0), bracketed
    by [0, t0 (theta - V_c / wR) / margin0] (v_i >= 0 bounds lambda below). The slope is
    analytic where `_thrust_residual` knows it (axial/empirical inflow), else a secant (the
    first one from the hover scaling v_i ~ sqrt(T)). At most THRUST_STEPS steps; a Newton step
    below NEWTON_ACCEPT t0 is the last (T and v_i taken at its end, v_i to first order: both
    within ~1e-14 of the root), a secant step below 1e-12 t0 too.
    Exactly t0 in hover in still air (F(t0) == 0 there). Returns (thrust, v_i).
    """
    hi = t0 * (theta - v_c * inv_tip) * inv_margin0
    lo = 0.0
    thrust = min(t0, hi)
    f, v_i, dvi_dt = _thrust_residual(
        thrust, t0, v_c, v_inplane, inv_tip, inv_two_rho_a, theta, inv_margin0
    )
    k_slope = t0 * inv_margin0 * inv_tip  # dF/dT = 1 + k_slope dv_i/dT
    t_prev = -1.0
    f_prev = 0.0
    for _ in range(THRUST_STEPS):
        if f == 0.0:
            return thrust, v_i
        if f > 0.0:
            hi = thrust
        else:
            lo = thrust
        newton = dvi_dt == dvi_dt  # not NaN: analytic slope
        if newton:
            slope = 1.0 + k_slope * dvi_dt
        elif t_prev >= 0.0 and f != f_prev:
            slope = (f - f_prev) / (thrust - t_prev)
        else:  # the hover scaling v_i ~ sqrt(T)
            slope = 1.0 + k_slope * v_i / (2.0 * max(thrust, 1e-6 * t0))
        if slope > 0.0:
            t_new = thrust - f / slope
        else:
            t_new = 0.5 * (lo + hi)
            newton = False
        step = t_new - thrust
        if newton and abs(step) <= NEWTON_ACCEPT * t0:
            return t_new, v_i + dvi_dt * step
        converged = abs(step) <= 1e-12 * t0
        # safeguard: a step leaving the bracket bisects it, unless it is already below the
        # tolerance (a sub-ulp secant step can sit on the bracket's edge; bisecting then
        # would throw the converged thrust away)
        if not converged and not (lo < t_new < hi):
            t_new = 0.5 * (lo + hi)
        t_prev = thrust
        f_prev = f
        thrust = t_new
        f, v_i, dvi_dt = _thrust_residual(
            thrust, t0, v_c, v_inplane, inv_tip, inv_two_rho_a, theta, inv_margin0
        )
        if converged:
            break
    return thrust, v_i


@njit(cache=True)
def rotor_constants(rho: float, p):
    """Per-evaluation constants of the rotor model at air density rho (kg/m^3), all rotors.

    Returns (rho_ratio, 1 / (2 rho A), c_vh, 1 / margin0, 1 / R): the hover induced velocity
    is v_h0 = c_vh w (eq. 15 with T = b w^2 rho_ratio), so lambda_0 = c_vh / R and the
    blade-element margin theta - lambda_0 do not depend on the rotor speed.
    """
    rho_ratio = rho / p[L.P_RHO_REF]
    inv_two_rho_a = 1.0 / (2.0 * rho * p[L.P_AREA])
    c_vh = math.sqrt(p[L.P_B] * rho_ratio * inv_two_rho_a)
    inv_r = 1.0 / p[L.P_RADIUS]
    inv_margin0 = 1.0 / (p[L.P_THETA] - c_vh * inv_r)
    return rho_ratio, inv_two_rho_a, c_vh, inv_margin0, inv_r


@njit(cache=True, inline="always")
def rotor_loads_with(
    omega: float,
    vx: float,
    vy: float,
    vz: float,
    rc,
    p,
    vrs_on: bool,
    vrs_noise: float,
    ge_height_m: float,
    ge_on: bool,
    ge_max: float,
):
    """`rotor_loads` with the density-dependent constants `rc` = `rotor_constants(rho, p)`
    computed once for all four rotors (the derivative's hot path)."""
    if omega < OMEGA_EPS_RAD_S:
        return 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    rho_ratio, inv_two_rho_a, c_vh, inv_margin0, inv_r = rc
    w2 = omega * omega
    inv_w = 1.0 / omega
    t0 = p[L.P_B] * w2 * rho_ratio  # eq. 8 thrust in hover, still air
    q0 = p[L.P_D] * w2 * rho_ratio
    v_inplane = math.sqrt(vx * vx + vy * vy)
    v_c = -vz  # climb speed along the thrust axis (thrust is along -z FRD)
    v_i = 0.0
    severity = 0.0
    if p[L.P_INFLOW] > 0.5:
        inv_tip = inv_w * inv_r
        v_h0 = omega * c_vh  # eq. 15 at the hover thrust of this speed
        thrust, v_i, v_h = _solve_thrust(
            t0, v_h0, v_c, v_inplane, inv_tip, inv_two_rho_a, p[L.P_THETA], inv_margin0
        )
        torque = q0 + (thrust * (v_c + v_i) - t0 * v_h0) * inv_w
        if vrs_on and v_c < 0.0:  # the vortex-ring state needs descent (x < 0)
            if v_h <= 0.0:
                v_h = math.sqrt(max(thrust, 1e-6 * t0) * inv_two_rho_a)
            inv_vh = 1.0 / v_h
            severity = vrs_severity(v_c * inv_vh, v_inplane * inv_vh)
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
    k_r = p[L.P_ROLL_MOM] * thrust * inv_w
    return thrust, torque, -k_h * vx, -k_h * vy, k_r * vx, k_r * vy, v_i, severity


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
    return rotor_loads_with(
        omega,
        vx,
        vy,
        vz,
        rotor_constants(rho, p),
        p,
        vrs_on,
        vrs_noise,
        ge_height_m,
        ge_on,
        ge_max,
    )
