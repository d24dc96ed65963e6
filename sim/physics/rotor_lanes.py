"""The four rotors' aerodynamic loads solved in lockstep: `rotor_aero.rotor_loads_with` x 4.

Why: the induced-velocity solves (eq. 15, 25-29 with the blade-element thrust) are Newton
iterations whose steps are a chain of square roots and divisions. Solved one rotor after the
other, each rotor's chain waits on itself (latency-bound, ~60 cycles a step); solved four
lanes at a time, one Newton step of every unconverged rotor per round, the CPU overlaps the
four independent chains. Each lane does exactly the arithmetic of the scalar path (same
start, same steps, same stopping test, same fallback), so the loads are bit for bit those of
`rotor_loads_with` per rotor (tests/unit/sim/test_physics_rotor_lanes.py holds them equal).

Seam: the derivative writes each rotor's speed, hub air velocity (FRD), VRS fluctuation and
disc height into the lane rows of its output vector `y` (`layout.Y_L_*`, rotor i at + i),
calls `rotor_loads4`, and reads thrust, torque and v_i (`Y_THRUST`, `Y_ROTOR_Q`,
`Y_INDUCED_V`), hub forces and rolling-moment magnitudes (`Y_L_HFX`.. `Y_L_RMY`) back.
Pure: no I/O, no state beyond `y`.
"""

from __future__ import annotations

import math

from numba import njit

from sim.physics import layout as L
from sim.physics.rotor_aero import (
    DESCENT_DONE,
    DESCENT_LEFT,
    NEWTON_ACCEPT,
    NEWTON_STEPS,
    OMEGA_EPS_RAD_S,
    THRUST_STEPS,
    _solve_thrust_general,
    descent_vh_step,
    ground_effect_gain,
    vrs_severity,
)

# lane modes (y[Y_L_MODE + i])
LANE_STOPPED = 0.0  # rotor speed below OMEGA_EPS_RAD_S: no loads at all
LANE_DONE = 1.0  # thrust and v_i known (closed form, or a Newton iteration converged)
LANE_CLIMB = 2.0  # Newton on v_i running (`_solve_thrust_climb`)
LANE_DESCENT = 3.0  # Newton on V_h running (`_solve_descent_vh`)
LANE_GENERAL = 4.0  # descent Newton left its region: `_solve_thrust_general` decides
LANE_FIXED = 5.0  # inflow model off: T = b w^2, Q = d w^2
assert NEWTON_STEPS == THRUST_STEPS  # one lockstep round count serves both iterations


@njit(cache=True)
def rotor_loads4(y, rc, p, vrs_on: bool, ge_on: bool) -> None:
    """Loads of the four rotors from their lane inputs in y (see the module doc). Pure.

    `rc` = `rotor_constants(rho, p)`. Lane i gets the numbers of
    `rotor_loads_with(y[Y_L_W+i], y[Y_L_VX+i], y[Y_L_VY+i], y[Y_L_VZ+i], rc, p, vrs_on,
    y[Y_L_NOISE+i], y[Y_L_GE_H+i], ge_on, p[P_GE_MAX])`.
    """
    rho_ratio, inv_two_rho_a, c_vh, inv_margin0, inv_r = rc
    b = p[L.P_B]
    d = p[L.P_D]
    theta = p[L.P_THETA]
    inflow = p[L.P_INFLOW] > 0.5
    c_a = 1.0 / inv_two_rho_a  # 2 rho A
    # ---- set up each lane: the scalar path up to its iteration ------------------------
    running = 0
    for i in range(4):
        omega = y[L.Y_L_W + i]
        if omega < OMEGA_EPS_RAD_S:
            y[L.Y_L_MODE + i] = LANE_STOPPED
            continue
        vx = y[L.Y_L_VX + i]
        vy = y[L.Y_L_VY + i]
        w2 = omega * omega
        t0 = b * w2 * rho_ratio  # eq. 8 thrust in hover, still air
        y[L.Y_L_T0 + i] = t0
        y[L.Y_L_INV_W + i] = 1.0 / omega
        v_inplane = math.sqrt(vx * vx + vy * vy)
        y[L.Y_L_VIP + i] = v_inplane
        v_c = -y[L.Y_L_VZ + i]  # climb speed along the thrust axis (thrust along -z FRD)
        y[L.Y_L_VC + i] = v_c
        y[L.Y_L_VH + i] = 0.0
        if not inflow:
            y[L.Y_L_MODE + i] = LANE_FIXED
            continue
        inv_tip = y[L.Y_L_INV_W + i] * inv_r
        v_h0 = omega * c_vh  # eq. 15 at the hover thrust of this speed
        y[L.Y_L_VH0 + i] = v_h0
        hi = t0 * (theta - v_c * inv_tip) * inv_margin0
        if hi <= 0.0:  # climbing faster than the blades can push air: no thrust
            y[L.Y_L_MODE + i] = LANE_DONE
            y[L.Y_THRUST + i] = 0.0
            y[L.Y_INDUCED_V + i] = 0.0
        elif v_c >= 0.0:
            if v_c == 0.0 and v_inplane == 0.0:  # hover in still air: exact
                y[L.Y_L_MODE + i] = LANE_DONE
                y[L.Y_THRUST + i] = t0
                y[L.Y_INDUCED_V + i] = v_h0
            else:
                y[L.Y_L_MODE + i] = LANE_CLIMB
                y[L.Y_L_IT + i] = v_h0
                running += 1
        else:
            y[L.Y_L_MODE + i] = LANE_DESCENT
            hi_u = math.sqrt(hi * inv_two_rho_a)
            u = v_h0
            if u >= hi_u:
                u = hi_u
            y[L.Y_L_IT + i] = u
            y[L.Y_L_INV + i] = 1.0 / u
            y[L.Y_L_LO + i] = 1e-3 * v_h0
            y[L.Y_L_HI + i] = hi_u
            running += 1
    # ---- lockstep: one Newton step of every running lane per round --------------------
    # (the step functions take and return scalars: no array argument, so no reference
    # counting between the lanes' arithmetic)
    for _ in range(NEWTON_STEPS):
        if running == 0:
            break
        for i in range(4):
            mode = y[L.Y_L_MODE + i]
            if mode == LANE_CLIMB:
                t0 = y[L.Y_L_T0 + i]
                k = t0 * inv_margin0 * inv_two_rho_a
                v_ip = y[L.Y_L_VIP + i]
                v_new, done = _climb_step(
                    y[L.Y_L_IT + i],
                    y[L.Y_L_VC + i],
                    v_ip * v_ip,
                    k,
                    y[L.Y_L_INV_W + i] * inv_r,
                    theta,
                    NEWTON_ACCEPT * y[L.Y_L_VH0 + i],
                )
                y[L.Y_L_IT + i] = v_new
                if done:
                    y[L.Y_L_MODE + i] = LANE_DONE
                    _climb_finish(y, i, theta, inv_margin0, inv_r)
                    running -= 1
            elif mode == LANE_DESCENT:
                t0 = y[L.Y_L_T0 + i]
                inv_tip = y[L.Y_L_INV_W + i] * inv_r
                status, u, inv_u, lo, hi_u, thrust, v_i = descent_vh_step(
                    y[L.Y_L_IT + i],
                    y[L.Y_L_INV + i],
                    y[L.Y_L_LO + i],
                    y[L.Y_L_HI + i],
                    t0,
                    y[L.Y_L_VC + i],
                    y[L.Y_L_VIP + i],
                    inv_tip,
                    theta,
                    inv_margin0,
                    c_a,
                    0.5 * NEWTON_ACCEPT * y[L.Y_L_VH0 + i],
                )
                y[L.Y_L_IT + i] = u
                y[L.Y_L_INV + i] = inv_u
                y[L.Y_L_LO + i] = lo
                y[L.Y_L_HI + i] = hi_u
                if status == DESCENT_DONE:
                    y[L.Y_L_MODE + i] = LANE_DONE
                    y[L.Y_THRUST + i] = thrust
                    y[L.Y_INDUCED_V + i] = v_i
                    y[L.Y_L_VH + i] = u
                    running -= 1
                elif status == DESCENT_LEFT:
                    y[L.Y_L_MODE + i] = LANE_GENERAL
                    running -= 1
    # ---- finish each lane: the scalar path after its iteration ------------------------
    radius = p[L.P_RADIUS]
    ge_max = p[L.P_GE_MAX]
    hub_drag = p[L.P_HUB_DRAG]
    roll_mom = p[L.P_ROLL_MOM]
    vrs_loss = p[L.P_VRS_LOSS]
    vrs_noise_k = p[L.P_VRS_NOISE]
    for i in range(4):
        mode = y[L.Y_L_MODE + i]
        if mode == LANE_STOPPED:
            y[L.Y_THRUST + i] = 0.0
            y[L.Y_ROTOR_Q + i] = 0.0
            y[L.Y_INDUCED_V + i] = 0.0
            y[L.Y_L_HFX + i] = 0.0
            y[L.Y_L_HFY + i] = 0.0
            y[L.Y_L_RMX + i] = 0.0
            y[L.Y_L_RMY + i] = 0.0
            continue
        omega = y[L.Y_L_W + i]
        t0 = y[L.Y_L_T0 + i]
        inv_w = y[L.Y_L_INV_W + i]
        v_inplane = y[L.Y_L_VIP + i]
        v_c = y[L.Y_L_VC + i]
        w2 = omega * omega
        q0 = d * w2 * rho_ratio
        v_i = 0.0
        if mode == LANE_FIXED:
            thrust = t0
            torque = q0
        else:
            inv_tip = inv_w * inv_r
            v_h0 = y[L.Y_L_VH0 + i]
            if mode == LANE_CLIMB:  # ran out of steps: take the last iterate
                _climb_finish(y, i, theta, inv_margin0, inv_r)
            elif mode != LANE_DONE:  # descent out of steps (LANE_DESCENT) or LANE_GENERAL
                thrust, v_i = _solve_thrust_general(
                    t0, v_h0, v_c, v_inplane, inv_tip, inv_two_rho_a, theta, inv_margin0
                )
                y[L.Y_THRUST + i] = thrust
                y[L.Y_INDUCED_V + i] = v_i
                y[L.Y_L_VH + i] = 0.0
            thrust = y[L.Y_THRUST + i]
            v_i = y[L.Y_INDUCED_V + i]
            torque = q0 + (thrust * (v_c + v_i) - t0 * v_h0) * inv_w
            if vrs_on and v_c < 0.0:  # the vortex-ring state needs descent (x < 0)
                v_h = y[L.Y_L_VH + i]
                if v_h <= 0.0:
                    v_h = math.sqrt(max(thrust, 1e-6 * t0) * inv_two_rho_a)
                inv_vh = 1.0 / v_h
                severity = vrs_severity(v_c * inv_vh, v_inplane * inv_vh)
                if severity > 0.0:
                    thrust *= (1.0 - vrs_loss * severity) * (
                        1.0 + vrs_noise_k * severity * y[L.Y_L_NOISE + i]
                    )
                    thrust = max(thrust, 0.0)
        if ge_on:
            thrust *= ground_effect_gain(y[L.Y_L_GE_H + i], radius, v_inplane, v_i, ge_max)
        # hub force: opposes the in-plane air velocity, proportional to thrust (eq. 1-6)
        k_h = hub_drag * thrust
        # rolling moment magnitude k T v / w (advancing-blade lift), sign applied by the caller
        k_r = roll_mom * thrust * inv_w
        vx = y[L.Y_L_VX + i]
        vy = y[L.Y_L_VY + i]
        y[L.Y_THRUST + i] = thrust
        y[L.Y_ROTOR_Q + i] = torque
        y[L.Y_INDUCED_V + i] = v_i
        y[L.Y_L_HFX + i] = -k_h * vx
        y[L.Y_L_HFY + i] = -k_h * vy
        y[L.Y_L_RMX + i] = k_r * vx
        y[L.Y_L_RMY + i] = k_r * vy


@njit(cache=True)
def _climb_step(v, v_c, v2, k, inv_tip, theta, accept):
    """One step of `rotor_aero._solve_thrust_climb` from the iterate v: (v_new, converged)."""
    s = v_c + v
    s2 = v2 + s * s
    big_s = math.sqrt(s2)
    f = v * big_s - k * (theta - s * inv_tip)
    # f / f', f' = S + v s / S + k / wR
    v_new = max(v - f * big_s / (s2 + v * s + k * inv_tip * big_s), 0.0)
    return v_new, abs(v_new - v) <= accept


@njit(cache=True)
def _climb_finish(y, i: int, theta: float, inv_margin0: float, inv_r: float) -> None:
    """Thrust of the climb iterate on lane i (the return of `_solve_thrust_climb`)."""
    v = y[L.Y_L_IT + i]
    inv_tip = y[L.Y_L_INV_W + i] * inv_r
    y[L.Y_THRUST + i] = y[L.Y_L_T0 + i] * (theta - (y[L.Y_L_VC + i] + v) * inv_tip) * inv_margin0
    y[L.Y_INDUCED_V + i] = v
