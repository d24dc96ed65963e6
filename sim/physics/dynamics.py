"""The physics step: 6-DOF Newton-Euler rigid body + DC motors + battery + rotor aero + ground.

Pure numba kernels over flat float64 vectors (index constants in `sim.physics.layout`): no
I/O, no clock, no global RNG. Randomness (Dryden turbulence, vortex-ring thrust fluctuation)
enters only through the `noise` argument, standard-normal draws that the caller takes from
an explicit seeded `numpy.random.Generator`; the filter states live in the state vector, so
the same seed and inputs give a bit-identical trajectory.

One step (`step_into`): classic fixed-step RK4 over the continuous states x[0:22] with the
motor command held, then once per step: quaternion renormalised, rotor speeds clamped >= 0,
turbulence and VRS noise filters advanced (exact AR(1) discretisation), ground contact
resolved. Frames: world NED, body FRD, quaternion (w, x, y, z) body -> world. Each derivative
solves the four rotors' inflow in lockstep (`sim.physics.rotor_lanes`, through lane rows of the
output vector): bit for bit the per-rotor solve, with the four Newton chains overlapped.

Equations (paper numbering, Kisilowski et al. 2020):
- forces, eq. 21/23: m a = R (sum_i (H_xi, H_yi, -T_i) + W_F) + m g e_D - 1/2 rho C_d A v|v|
- moments, eq. 22/24 and eq. 1-6: I w_dot = sum_i r_i x F_i + R_m,i + reaction_i + W_M
  - w x (I w + h_r), with the rotor angular momentum h_r = -J_r Omega_r e_z (FRD),
  Omega_r = sum_i s_i w_i computed from the motor states every evaluation (it is 0 in
  balanced hover). The reaction yaw torque of motor i on the body is s_i (K I_i - B w_i)
  = s_i (Q_i + J_r w_dot_i), which contains the paper's "inertial counter torque".
- motors, eq. 10-11: V_i = c_i V_batt = R_a I_i + K_e w_i (+ L dI/dt),
  J_r dw_i/dt = K_q I_i - Q_i - B w_i. The ESC freewheels (no regenerative braking): I >= 0.
- battery: V_batt = cells OCV(soc) - R_int (sum_i c_i I_i + I_avionics) (the ESCs are ideal
  buck converters, so the battery sees c_i I_i), soc = 1 - charge / capacity.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, types

from sim.physics import layout as L
from sim.physics.borrow import borrow
from sim.physics.rotor_aero import rotor_constants
from sim.physics.rotor_lanes import rotor_loads4

SQRT3 = math.sqrt(3.0)
FT_PER_M = 1.0 / 0.3048
ISA_T0 = 288.15
ISA_LAPSE = 0.0065
ISA_RHO0 = 1.225
ISA_EXP = 9.80665 / (287.05287 * 0.0065) - 1.0  # density exponent (g M / R L) - 1
DRYDEN_MIN_AIRSPEED_M_S = 1.0  # Taylor's frozen-turbulence speed floor (hover)
N_WORK = max(L.N_STATE, L.N_OUT)


@njit(cache=True)
def air_density(z_ned_m: float, p) -> float:
    """Air density at NED height z: constant, or ISA troposphere at home AMSL - z, kg/m^3."""
    if p[L.P_ISA] < 0.5:
        return p[L.P_RHO]
    h = p[L.P_HOME_ALT] - z_ned_m
    h = min(max(h, -1000.0), 11000.0)
    return ISA_RHO0 * (1.0 - ISA_LAPSE * h / ISA_T0) ** ISA_EXP


@njit(cache=True)
def open_circuit_voltage(soc: float, p) -> float:
    """Battery pack open-circuit voltage at state of charge soc (piecewise linear), V."""
    n = int(p[L.P_OCV_N])
    s = min(max(soc, 0.0), 1.0)
    v = p[L.P_OCV_V + n - 1]
    for k in range(1, n):
        s1 = p[L.P_OCV_SOC + k]
        if s <= s1:
            s0 = p[L.P_OCV_SOC + k - 1]
            v0 = p[L.P_OCV_V + k - 1]
            v1 = p[L.P_OCV_V + k]
            v = v0 + (v1 - v0) * (s - s0) / (s1 - s0)
            break
    return p[L.P_CELLS] * v


@njit(cache=True)
def dryden_sigma_scale(altitude_m: float, p):
    """MIL-F-8785C low-altitude Dryden (sigma_uv, sigma_w, L_uv, L_w) at a height, SI."""
    h_ft = min(max(altitude_m * FT_PER_M, 10.0), 1000.0)
    base = 0.177 + 0.000823 * h_ft
    sigma_w = 0.1 * p[L.P_TURB_W20]
    base_04 = base**0.4  # one pow: base^1.2 = (base^0.4)^3
    sigma_uv = sigma_w / base_04
    l_w = h_ft / FT_PER_M
    l_uv = h_ft / (base_04 * base_04 * base_04) / FT_PER_M
    if p[L.P_TURB_SIGMA] > 0.0:
        sigma_uv = p[L.P_TURB_SIGMA]
    if p[L.P_TURB_SIGMA_W] > 0.0:
        sigma_w = p[L.P_TURB_SIGMA_W]
    if p[L.P_TURB_L] > 0.0:
        l_uv = p[L.P_TURB_L]
    if p[L.P_TURB_L_W] > 0.0:
        l_w = p[L.P_TURB_L_W]
    return sigma_uv, sigma_w, l_uv, l_w


@njit(cache=True)
def wind_at(x, p):
    """Air velocity (north, east, down) at the vehicle, m/s: steady + gusts + Dryden."""
    t = x[L.X_TIME]
    wn = p[L.P_WIND]
    we = p[L.P_WIND + 1]
    wd = p[L.P_WIND + 2]
    for k in range(int(p[L.P_GUST_N])):
        base = L.P_GUST + k * L.GUST_STRIDE
        tau = t - p[base]
        dur = p[base + 1]
        if 0.0 <= tau <= dur:
            shape = 0.5 * (1.0 - math.cos(2.0 * math.pi * tau / dur))
            wn += shape * p[base + 2]
            we += shape * p[base + 3]
            wd += shape * p[base + 4]
    # Dryden turbulence: computed once per step in _post_step, held over the RK4 stages
    wn += x[L.X_TURB_WIND]
    we += x[L.X_TURB_WIND + 1]
    wd += x[L.X_TURB_WIND + 2]
    return wn, we, wd


@njit(cache=True)
def derivative(x, u, p, dx, y) -> None:
    """Time derivative dx of the state x under motor command u (4, 0..1); diagnostics to y.

    Implements eq. 10-11 (motors), 15/25-29 (rotor inflow, via `rotor_loads`), 21-24
    (Newton-Euler), 1-6 (hub forces, rolling moments, gyroscopic terms). Pure.
    """
    for k in range(L.N_STATE):
        dx[k] = 0.0
    m = p[L.P_MASS]
    ixx = p[L.P_IXX]
    iyy = p[L.P_IYY]
    izz = p[L.P_IZZ]
    g = p[L.P_GRAVITY]

    qw = x[L.X_QUAT]
    qx = x[L.X_QUAT + 1]
    qy = x[L.X_QUAT + 2]
    qz = x[L.X_QUAT + 3]
    # body -> world rotation matrix
    r00 = 1.0 - 2.0 * (qy * qy + qz * qz)
    r01 = 2.0 * (qx * qy - qw * qz)
    r02 = 2.0 * (qx * qz + qw * qy)
    r10 = 2.0 * (qx * qy + qw * qz)
    r11 = 1.0 - 2.0 * (qx * qx + qz * qz)
    r12 = 2.0 * (qy * qz - qw * qx)
    r20 = 2.0 * (qx * qz - qw * qy)
    r21 = 2.0 * (qy * qz + qw * qx)
    r22 = 1.0 - 2.0 * (qx * qx + qy * qy)

    vn = x[L.X_VEL]
    ve = x[L.X_VEL + 1]
    vd = x[L.X_VEL + 2]
    wp = x[L.X_OMEGA]
    wq = x[L.X_OMEGA + 1]
    wr = x[L.X_OMEGA + 2]
    z = x[L.X_POS + 2]

    wind_n, wind_e, wind_d = wind_at(x, p)
    # vehicle velocity relative to the air, NED and FRD
    an = vn - wind_n
    ae = ve - wind_e
    ad = vd - wind_d
    bx = r00 * an + r10 * ae + r20 * ad
    by = r01 * an + r11 * ae + r21 * ad
    bz = r02 * an + r12 * ae + r22 * ad

    rho = air_density(z, p)

    # ---- battery and motor currents ---------------------------------------------------
    capacity = p[L.P_CAPACITY]
    soc = 1.0 - x[L.X_CHARGE] / capacity if capacity < np.inf else 1.0
    ocv = open_circuit_voltage(soc, p)
    r_b = p[L.P_RINT]
    i_av = p[L.P_I_AVIONICS]
    k_e = p[L.P_KE]
    r_m = p[L.P_RM]
    inv_rm = p[L.P_INV_RM]
    l_m = p[L.P_LM]
    fric = p[L.P_FRICTION]
    dc = p[L.P_MOTOR_MODEL] < 0.5
    cur = L.Y_MOTOR_I  # motor currents live in the output vector: y[cur + i]
    v_batt = ocv
    if dc and l_m > 0.0:
        i_b = i_av
        for i in range(4):
            y[cur + i] = max(x[L.X_MOTOR_I + i], 0.0)
            i_b += u[i] * y[cur + i]
        v_batt = max(ocv - r_b * i_b, 0.0)
    elif dc:
        # active set of conducting motors (bit i): a freewheeling ESC draws no current
        active = 0
        for i in range(4):
            if u[i] > 0.0:
                active |= 1 << i
        g_b = r_b * inv_rm
        for _ in range(5):
            num = ocv - r_b * i_av
            den = 1.0
            for i in range(4):
                if active & (1 << i):
                    num += g_b * u[i] * k_e * x[L.X_MOTOR_W + i]
                    den += g_b * u[i] * u[i]
            v_batt = max(num / den, 0.0)
            changed = False
            for i in range(4):
                if active & (1 << i) and u[i] * v_batt - k_e * x[L.X_MOTOR_W + i] < 0.0:
                    active &= ~(1 << i)
                    changed = True
            if not changed:
                break
        for i in range(4):
            conducting = active & (1 << i)
            y[cur + i] = (u[i] * v_batt - k_e * x[L.X_MOTOR_W + i]) * inv_rm if conducting else 0.0

    # ---- rotor loads -------------------------------------------------------------------
    fx = 0.0
    fy = 0.0
    fz = 0.0
    mx = 0.0
    my = 0.0
    mz = 0.0
    h = p[L.P_ROTOR_H]
    j_r = p[L.P_JR]
    inv_jr = p[L.P_INV_JR]
    vrs_on = p[L.P_VRS_LOSS] > 0.0 or p[L.P_VRS_NOISE] > 0.0
    ge_on = p[L.P_GE] > 0.5 and p[L.P_GROUND] > 0.5
    omega_r = 0.0
    p_elec = 0.0
    # the four rotors' aero loads are solved in lockstep (sim.physics.rotor_lanes): write
    # each rotor's inputs into its lane of y, solve, read the loads back in rotor order
    for i in range(4):
        rx = p[L.P_ROTOR_X + i]
        ry = p[L.P_ROTOR_Y + i]
        rz = -h
        w_i = x[L.X_MOTOR_W + i]
        omega_r += p[L.P_SPIN + i] * w_i
        # hub air-relative velocity: body velocity + omega x r
        y[L.Y_L_W + i] = w_i
        y[L.Y_L_VX + i] = bx + wq * rz - wr * ry
        y[L.Y_L_VY + i] = by + wr * rx - wp * rz
        y[L.Y_L_VZ + i] = bz + wp * ry - wq * rx
        y[L.Y_L_NOISE + i] = x[L.X_VRS + i]
        # rotor height above the ground (world z of the hub), for ground effect
        hub_d = z + r20 * rx + r21 * ry + r22 * rz
        y[L.Y_L_GE_H + i] = p[L.P_GEAR_H] - (hub_d + h)
    # density-dependent rotor constants, shared by the 4 rotors
    rotor_loads4(y, rotor_constants(rho, p), p, vrs_on, ge_on)
    for i in range(4):
        rx = p[L.P_ROTOR_X + i]
        ry = p[L.P_ROTOR_Y + i]
        rz = -h
        spin = p[L.P_SPIN + i]
        w_i = x[L.X_MOTOR_W + i]
        thrust = y[L.Y_THRUST + i]
        torque = y[L.Y_ROTOR_Q + i]
        hfx = y[L.Y_L_HFX + i]
        hfy = y[L.Y_L_HFY + i]
        rmx = y[L.Y_L_RMX + i]
        rmy = y[L.Y_L_RMY + i]
        # force on the body at the hub: (hfx, hfy, -thrust)
        fx += hfx
        fy += hfy
        fz -= thrust
        # r x F
        mx += ry * (-thrust) - rz * hfy
        my += rz * hfx - rx * (-thrust)
        mz += rx * hfy - ry * hfx
        # rotor rolling moment R_m (advancing-blade lift): -spin * k T v / w
        mx -= spin * rmx
        my -= spin * rmy
        # motor dynamics and the reaction torque on the body
        if dc:
            if l_m > 0.0:
                v_m = u[i] * v_batt
                di = (v_m - r_m * y[cur + i] - k_e * w_i) / l_m
                if x[L.X_MOTOR_I + i] <= 0.0 and di < 0.0:
                    di = 0.0
                dx[L.X_MOTOR_I + i] = di
            dw = (k_e * y[cur + i] - torque - fric * w_i) * inv_jr
            reaction = k_e * y[cur + i] - fric * w_i
        else:
            w_ss = u[i] * p[L.P_WMAX]
            tau = p[L.P_TAU_UP] if w_ss > w_i else p[L.P_TAU_DOWN]
            dw = (w_ss - w_i) / tau
            reaction = torque + j_r * dw
            y[cur + i] = max((reaction + fric * w_i) / k_e, 0.0)
            p_elec += (k_e * w_i + r_m * y[cur + i]) * y[cur + i]
        if w_i <= 0.0 and dw < 0.0:
            dw = 0.0
        dx[L.X_MOTOR_W + i] = dw
        mz += spin * reaction
    if not dc:
        c = ocv - r_b * i_av
        disc = c * c - 4.0 * r_b * p_elec
        v_batt = 0.5 * (c + math.sqrt(disc)) if disc > 0.0 else 0.5 * c
    i_batt = i_av
    for i in range(4):
        if dc:
            i_batt += u[i] * y[cur + i]
        elif v_batt > 0.0:
            i_batt += (k_e * x[L.X_MOTOR_W + i] + r_m * y[cur + i]) * y[cur + i] / v_batt

    # ---- body drag, disturbance W ------------------------------------------------------
    if p[L.P_CDA] > 0.0:
        speed = math.sqrt(bx * bx + by * by + bz * bz)
        kd = 0.5 * rho * p[L.P_CDA] * speed
        fx -= kd * bx
        fy -= kd * by
        fz -= kd * bz
    fx += p[L.P_DIST_F]
    fy += p[L.P_DIST_F + 1]
    fz += p[L.P_DIST_F + 2]
    mx += p[L.P_DIST_M]
    my += p[L.P_DIST_M + 1]
    mz += p[L.P_DIST_M + 2]

    # ---- Newton: world acceleration ----------------------------------------------------
    inv_m = p[L.P_INV_MASS]
    acc_n = (r00 * fx + r01 * fy + r02 * fz) * inv_m
    acc_e = (r10 * fx + r11 * fy + r12 * fz) * inv_m
    acc_d = (r20 * fx + r21 * fy + r22 * fz) * inv_m + g

    # ---- Euler: body angular acceleration, eq. 24 with the rotor gyroscopic term ---------
    h_rz = -j_r * omega_r  # rotor angular momentum along FRD z
    lx = ixx * wp
    ly = iyy * wq
    lz = izz * wr + h_rz
    gx = wq * lz - wr * ly
    gy = wr * lx - wp * lz
    gz = wp * ly - wq * lx
    inv_ixx = p[L.P_INV_IXX]
    inv_iyy = p[L.P_INV_IYY]
    inv_izz = p[L.P_INV_IZZ]
    dwp = (mx - gx) * inv_ixx
    dwq = (my - gy) * inv_iyy
    dwr = (mz - gz) * inv_izz

    ground_n = 0.0
    rig = int(p[L.P_RIG_AXIS])
    if rig >= 0:
        acc_n = 0.0
        acc_e = 0.0
        acc_d = 0.0
        # the rig holds the other two axes: only the free axis' own moment acts on it
        dwp = mx * inv_ixx if rig == 0 else 0.0
        dwq = my * inv_iyy if rig == 1 else 0.0
        dwr = mz * inv_izz if rig == 2 else 0.0
    elif x[L.X_CONTACT] > 0.5 and p[L.P_GROUND] > 0.5 and acc_d > 0.0:
        ground_n = m * acc_d
        acc_d = 0.0
        mu_n = p[L.P_GROUND_MU] * ground_n
        speed_h = math.sqrt(vn * vn + ve * ve)
        k_f = mu_n / (m * max(speed_h, p[L.P_V_EPS]))
        acc_n -= k_f * vn
        acc_e -= k_f * ve
        # legs react roll/pitch moments; Coulomb friction brakes the yaw rate
        dwp = 0.0
        dwq = 0.0
        arm = math.sqrt(p[L.P_ROTOR_X] ** 2 + p[L.P_ROTOR_Y] ** 2)
        dwr -= mu_n * arm * wr / (izz * max(abs(wr), p[L.P_R_EPS]))

    # ---- kinematics ----------------------------------------------------------------------
    dx[L.X_POS] = vn
    dx[L.X_POS + 1] = ve
    dx[L.X_POS + 2] = vd
    dx[L.X_VEL] = acc_n
    dx[L.X_VEL + 1] = acc_e
    dx[L.X_VEL + 2] = acc_d
    dx[L.X_QUAT] = -0.5 * (qx * wp + qy * wq + qz * wr)
    dx[L.X_QUAT + 1] = 0.5 * (qw * wp + qy * wr - qz * wq)
    dx[L.X_QUAT + 2] = 0.5 * (qw * wq + qz * wp - qx * wr)
    dx[L.X_QUAT + 3] = 0.5 * (qw * wr + qx * wq - qy * wp)
    dx[L.X_OMEGA] = dwp
    dx[L.X_OMEGA + 1] = dwq
    dx[L.X_OMEGA + 2] = dwr
    dx[L.X_CHARGE] = i_batt

    # ---- diagnostics ---------------------------------------------------------------------
    y[L.Y_ACCEL_NED] = acc_n
    y[L.Y_ACCEL_NED + 1] = acc_e
    y[L.Y_ACCEL_NED + 2] = acc_d
    # specific force R^T (a - g): what an ideal accelerometer reads
    sn = acc_n
    se = acc_e
    sd = acc_d - g
    y[L.Y_SPECIFIC_FORCE] = r00 * sn + r10 * se + r20 * sd
    y[L.Y_SPECIFIC_FORCE + 1] = r01 * sn + r11 * se + r21 * sd
    y[L.Y_SPECIFIC_FORCE + 2] = r02 * sn + r12 * se + r22 * sd
    for k in range(3):
        y[L.Y_FORCE_FRD + k] = m * y[L.Y_SPECIFIC_FORCE + k]
    y[L.Y_WIND_NED] = wind_n
    y[L.Y_WIND_NED + 1] = wind_e
    y[L.Y_WIND_NED + 2] = wind_d
    y[L.Y_MOMENT_FRD] = mx
    y[L.Y_MOMENT_FRD + 1] = my
    y[L.Y_MOMENT_FRD + 2] = mz
    y[L.Y_BATT_V] = v_batt
    y[L.Y_BATT_I] = i_batt
    y[L.Y_GROUND_N] = ground_n


@njit(cache=True)
def _post_step(x, x_prev_contact: float, dt: float, p, noise, a_v: float, b_v: float) -> None:
    """Once-per-step updates outside RK4: renormalise, clamp, noise filters, ground contact.

    (a_v, b_v) = `vrs_filter_coefficients(dt, p)`, computed once per call by the callers.
    """
    n = 0.0
    for k in range(4):
        n += x[L.X_QUAT + k] * x[L.X_QUAT + k]
    n = math.sqrt(n)
    for k in range(4):
        x[L.X_QUAT + k] /= n
    for i in range(4):
        if x[L.X_MOTOR_W + i] < 0.0:
            x[L.X_MOTOR_W + i] = 0.0
        if x[L.X_MOTOR_I + i] < 0.0:
            x[L.X_MOTOR_I + i] = 0.0

    # Dryden filters (unit variance states; scaled by sigma in wind_at)
    if p[L.P_TURB_ON] > 0.5:
        s_uv, s_w, l_uv, l_w = dryden_sigma_scale(-x[L.X_POS + 2], p)
        rn = x[L.X_VEL] - p[L.P_WIND]
        re = x[L.X_VEL + 1] - p[L.P_WIND + 1]
        rd = x[L.X_VEL + 2] - p[L.P_WIND + 2]
        v_air = max(math.sqrt(rn * rn + re * re + rd * rd), DRYDEN_MIN_AIRSPEED_M_S)
        a_uv = math.exp(-dt * v_air / l_uv)
        a_w = math.exp(-dt * v_air / l_w)
        b_uv = math.sqrt(1.0 - a_uv * a_uv)
        b_w = math.sqrt(1.0 - a_w * a_w)
        x[L.X_TURB] = a_uv * x[L.X_TURB] + b_uv * noise[L.NOISE_TURB]
        e1 = x[L.X_TURB + 1]
        x[L.X_TURB + 1] = a_uv * e1 + b_uv * noise[L.NOISE_TURB + 1]
        x[L.X_TURB + 2] = a_uv * x[L.X_TURB + 2] + (1.0 - a_uv) * e1
        e1 = x[L.X_TURB + 3]
        x[L.X_TURB + 3] = a_w * e1 + b_w * noise[L.NOISE_TURB + 2]
        x[L.X_TURB + 4] = a_w * x[L.X_TURB + 4] + (1.0 - a_w) * e1
        # output: sigma-scaled filter outputs (the (1 + sqrt3 T s) / (1 + T s)^2 stage has
        # variance 2 for unit-variance input, hence 1/sqrt2)
        k = 1.0 / math.sqrt(2.0)
        x[L.X_TURB_WIND] = s_uv * x[L.X_TURB]
        x[L.X_TURB_WIND + 1] = (
            s_uv * k * (SQRT3 * x[L.X_TURB + 1] + (1.0 - SQRT3) * x[L.X_TURB + 2])
        )
        x[L.X_TURB_WIND + 2] = s_w * k * (SQRT3 * x[L.X_TURB + 3] + (1.0 - SQRT3) * x[L.X_TURB + 4])
    else:
        x[L.X_TURB_WIND] = 0.0
        x[L.X_TURB_WIND + 1] = 0.0
        x[L.X_TURB_WIND + 2] = 0.0

    # vortex-ring fluctuation: unit-variance AR(1) per rotor
    for i in range(4):
        x[L.X_VRS + i] = a_v * x[L.X_VRS + i] + b_v * noise[L.NOISE_VRS + i]

    # ground plane at z = 0: no penetration, inelastic touchdown, level on the legs
    if p[L.P_RIG_AXIS] < 0.0 and p[L.P_GROUND] > 0.5:
        if x[L.X_POS + 2] >= 0.0:
            x[L.X_POS + 2] = 0.0
            if x[L.X_VEL + 2] > 0.0:
                x[L.X_VEL + 2] = 0.0
            if x_prev_contact < 0.5:
                _level_keep_yaw(x)
            x[L.X_CONTACT] = 1.0
        else:
            x[L.X_CONTACT] = 0.0
    if p[L.P_RIG_AXIS] >= 0.0:
        rig = int(p[L.P_RIG_AXIS])
        for k in range(3):
            x[L.X_POS + k] = p[L.P_RIG_POS + k]
            x[L.X_VEL + k] = 0.0
            if k != rig:
                x[L.X_OMEGA + k] = 0.0


@njit(cache=True)
def vrs_filter_coefficients(dt: float, p):
    """(a, b) of the exact AR(1) discretisation of the unit-variance VRS fluctuation over dt:
    x' = a x + b n, a = exp(-dt / tau), b = sqrt(1 - a^2)."""
    a_v = math.exp(-dt / p[L.P_VRS_TAU])
    return a_v, math.sqrt(1.0 - a_v * a_v)


@njit(cache=True)
def _level_keep_yaw(x) -> None:
    """Set roll = pitch = 0 keeping the heading, and zero the roll and pitch rates."""
    qw = x[L.X_QUAT]
    qx = x[L.X_QUAT + 1]
    qy = x[L.X_QUAT + 2]
    qz = x[L.X_QUAT + 3]
    yaw = math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
    x[L.X_QUAT] = math.cos(0.5 * yaw)
    x[L.X_QUAT + 1] = 0.0
    x[L.X_QUAT + 2] = 0.0
    x[L.X_QUAT + 3] = math.sin(0.5 * yaw)
    x[L.X_OMEGA] = 0.0
    x[L.X_OMEGA + 1] = 0.0


@njit(cache=True)
def _step_rows(x, u, dt, p, noise, k1, k2, k3, k4, xs, y, a_v, b_v) -> None:
    """One RK4 step of x in place with the scratch vectors given one by one (see step_into);
    (a_v, b_v) = `vrs_filter_coefficients(dt, p)`."""
    n = L.N_INTEGRATED
    t0 = x[L.X_TIME]
    derivative(x, u, p, k1, y)
    for k in range(L.N_STATE):
        xs[k] = x[k]
    for k in range(n):
        xs[k] = x[k] + 0.5 * dt * k1[k]
    xs[L.X_TIME] = t0 + 0.5 * dt
    derivative(xs, u, p, k2, y)
    for k in range(n):
        xs[k] = x[k] + 0.5 * dt * k2[k]
    derivative(xs, u, p, k3, y)
    for k in range(n):
        xs[k] = x[k] + dt * k3[k]
    xs[L.X_TIME] = t0 + dt
    derivative(xs, u, p, k4, y)
    for k in range(n):
        x[k] += dt / 6.0 * (k1[k] + 2.0 * k2[k] + 2.0 * k3[k] + k4[k])
    x[L.X_TIME] = t0 + dt
    _post_step(x, x[L.X_CONTACT], dt, p, noise, a_v, b_v)


@njit(cache=True)
def step_into(x, u, dt, p, noise, work) -> None:
    """Advance x in place by one RK4 step of dt seconds (motor command u held). Pure.

    `noise`: N_NOISE standard-normal draws for this step. `work`: scratch array of shape
    (6, N_WORK) (k1..k4, stage state, outputs) reused across steps.
    """
    a_v, b_v = vrs_filter_coefficients(dt, p)
    _step_rows(x, u, dt, p, noise, work[0], work[1], work[2], work[3], work[4], work[5], a_v, b_v)


@njit(cache=True)
def step(x, u, dt_s, p, noise):
    """The physics step: return the state after one fixed RK4 step of dt_s seconds.

    x: state vector (N_STATE), u: 4 ESC commands 0..1 (ArduCopter order, already clipped),
    p: parameter vector (N_PARAM, from `build_params`), noise: N_NOISE standard normals.
    Pure: the input array is not modified; no I/O, clock or global RNG.
    """
    x_new = x.copy()
    work = np.empty((6, N_WORK))
    step_into(x_new, u, dt_s, p, noise, work)
    return x_new


@njit(cache=True)
def advance_n(x, u, dt_s, n_steps, p, noise) -> None:
    """Advance x in place by n_steps RK4 steps (noise: shape (n_steps, N_NOISE))."""
    work = np.empty((6, N_WORK))
    for k in range(n_steps):
        step_into(x, u, dt_s, p, noise[k], work)


@njit(cache=True)
def outputs(x, u, p):
    """Diagnostics (N_OUT vector) of state x under command u: forces, currents, thrusts..."""
    dx = np.empty(L.N_STATE)
    y = np.zeros(L.N_OUT)
    derivative(x, u, p, dx, y)
    return y


# ---- fast path: the model memory (layout.M_*), one numba call per advance --------------------
ADVANCE_OK = 1  # integrated (and the view filled)
ADVANCE_REFUSED = 0  # a command was not finite: nothing done
ADVANCE_NEED_NOISE = 2  # the shared noise block has too few rows left: nothing done

_MEM = types.float64[:, ::1]
_VEC = types.float64[::1]
_F8 = types.float64


@njit(cache=True)
def _view_rows(x, u, p, dx, y, v) -> None:
    """Fill the view vector v from x under u (one derivative on a zeroed output row y)."""
    for k in range(L.N_DIAG):
        y[k] = 0.0
    derivative(x, u, p, dx, y)
    v[L.V_TIME] = x[L.X_TIME]
    for k in range(3):
        v[L.V_POS + k] = x[L.X_POS + k]
        v[L.V_VEL + k] = x[L.X_VEL + k]
        v[L.V_OMEGA + k] = x[L.X_OMEGA + k]
        v[L.V_ACCEL_NED + k] = y[L.Y_ACCEL_NED + k]
        v[L.V_SPECIFIC_FORCE + k] = y[L.Y_SPECIFIC_FORCE + k]
        v[L.V_FORCE_FRD + k] = y[L.Y_FORCE_FRD + k]
        v[L.V_MOMENT_FRD + k] = y[L.Y_MOMENT_FRD + k]
        v[L.V_WIND_NED + k] = y[L.Y_WIND_NED + k]
    for k in range(4):
        v[L.V_QUAT + k] = x[L.X_QUAT + k]
        v[L.V_MOTOR_W + k] = x[L.X_MOTOR_W + k]
        v[L.V_MOTOR_I + k] = y[L.Y_MOTOR_I + k]
        v[L.V_THRUST + k] = y[L.Y_THRUST + k]
    v[L.V_BATT_V] = y[L.Y_BATT_V]
    v[L.V_BATT_I] = y[L.Y_BATT_I]
    capacity = p[L.P_CAPACITY]
    soc = 1.0 - x[L.X_CHARGE] / capacity if math.isfinite(capacity) else 1.0
    v[L.V_BATT_SOC] = max(soc, 0.0)
    v[L.V_ON_GROUND] = 1.0 if x[L.X_CONTACT] > 0.5 else 0.0


@njit(cache=True)
def view_into(x, u, p, work, v) -> None:
    """Fill the view vector v (N_VIEW, see layout) from state x under command u. Pure.

    Evaluates the diagnostics exactly as `outputs` does (one derivative call on a zeroed
    output row of `work`), so v holds bit for bit the numbers of a `VehicleState` snapshot.
    """
    _view_rows(x, u, p, work[0], work[5], v)


@njit(cache=True)
def _clip01(c: float) -> float:
    """c clipped to [0, 1] like `np.clip` (-0.0 kept)."""
    if c < 0.0:
        return 0.0
    if c > 1.0:
        return 1.0
    return c


@njit(types.void(_MEM, _VEC), cache=True)
def view_mem(mem, v) -> None:
    """`view_into` on a model memory (layout.M_*): v from the state and command held there.

    The rows are borrowed (`sim.physics.borrow`) for the call: no reference counting inside.
    """
    w = L.M_WORK
    m = borrow(mem)
    _view_rows(m[L.M_X], m[L.M_U], m[L.M_P], m[w], m[w + 5], borrow(v))


@njit(types.int64(_MEM, _MEM, _VEC, _F8, _F8, _F8, _F8), cache=True)
def advance_mem(mem, noise, v, c0, c1, c2, c3) -> int:
    """The lockstep step in one call: hold the 4 ESC commands, n RK4 sub-steps, fill the view.

    `mem`: the model memory (layout.M_*; its header row gives the sub-step count and length).
    `noise`: standard normals, one row per sub-step: the shared block, whose next unused row
    is mem[M_HDR, M_ROW] (advanced by n), or, when mem[M_HDR, M_FRESH] is set, a fresh array
    used from row 0. `v`: the N_VIEW output, filled when it is not empty. The commands are
    clipped to [0, 1] as `np.clip` does (-0.0 stays -0.0) into the memory's command row.
    Returns ADVANCE_OK; ADVANCE_REFUSED (a command is not finite) with nothing touched; or
    ADVANCE_NEED_NOISE (the noise has fewer than n rows left from the row) with only the
    command row written: refill the block, set the row to 0 and call again.
    Same arithmetic as `advance_n` + `outputs`. The arrays are borrowed for the call
    (`sim.physics.borrow`: no reference counting in the ~40 array-taking calls of a step).
    """
    mem = borrow(mem)
    noise = borrow(noise)
    v = borrow(v)
    if not (math.isfinite(c0) and math.isfinite(c1) and math.isfinite(c2) and math.isfinite(c3)):
        return ADVANCE_REFUSED
    u = mem[L.M_U]
    u[0] = _clip01(c0)
    u[1] = _clip01(c1)
    u[2] = _clip01(c2)
    u[3] = _clip01(c3)
    hdr = mem[L.M_HDR]
    n = int(hdr[L.M_N_STEPS])
    shared = hdr[L.M_FRESH] < 0.5
    row = int(hdr[L.M_ROW]) if shared else 0
    if row + n > noise.shape[0]:
        return ADVANCE_NEED_NOISE
    if shared:
        hdr[L.M_ROW] = row + n
    x = mem[L.M_X]
    p = mem[L.M_P]
    w = L.M_WORK
    k1 = mem[w]
    k2 = mem[w + 1]
    k3 = mem[w + 2]
    k4 = mem[w + 3]
    xs = mem[w + 4]
    y = mem[w + 5]
    dt = hdr[L.M_DT]
    a_v, b_v = vrs_filter_coefficients(dt, p)
    for k in range(n):
        _step_rows(x, u, dt, p, noise[row + k], k1, k2, k3, k4, xs, y, a_v, b_v)
    if v.shape[0] > 0:
        _view_rows(x, u, p, k1, y, v)
    return ADVANCE_OK
