"""Attitude -> rate -> mixer -> motor shaping in one numba call (the 400 Hz inner loop).

The four controllers keep their own classes and float64 state arrays (`AttitudeController.a`,
the rate PIDs' `Pid.s`, `Mixer.m`, `MotorOutput.o`); this kernel runs their numba steps back to
back on those arrays, so the Autopilot pays one call instead of four plus the tuple traffic.
Same arithmetic as calling the classes in turn (the step functions are shared).
"""

from __future__ import annotations

import numpy as np
from numba import boolean, float64, njit, types

from fcu.core.control.attitude import RATE_SP, attitude_step
from fcu.core.control.mixer import (
    LIM_HI,
    LIM_LO,
    LIM_RP,
    LIM_YAW,
    THRUST,
    mixer_step,
    throttle_avg_max,
)
from fcu.core.control.motor_output import CMD, SPOOL, motor_step
from fcu.core.control.rate import rate_relax, rate_step
from fcu.core.geometry_jit import quat_from_euler
from fcu.core.land_detector import land_step

_A = float64[::1]
# An explicit signature: a mode's int (say a 0 setpoint) is converted to float64 on the call
# instead of compiling another specialisation in flight.
_SIGNATURE = types.UniTuple(float64, 8)(
    _A,
    _A,
    _A,
    _A,
    _A,
    _A,
    _A,
    float64,
    float64,
    float64,
    float64,
    boolean,
    float64,
    float64,
    float64,
    float64,
    float64,
    float64,
    float64,
    float64,
    float64,
    float64,
    boolean,
    boolean,
    boolean,
    _A,
    float64,
    float64,
    float64,
    float64,
    float64,
    float64,
)


@njit(_SIGNATURE, cache=True)
def output_stage(att: np.ndarray, roll_pid: np.ndarray, pitch_pid: np.ndarray,
                 yaw_pid: np.ndarray, torque: np.ndarray, mix: np.ndarray, mot: np.ndarray,
                 qw: float, qx: float, qy: float, qz: float, use_euler: bool, dw: float,
                 dx: float, dy: float, dz: float, yaw_rate_ff_rad_s: float, wx: float,
                 wy: float, wz: float, dt_s: float, throttle: float, armed: bool, flying: bool,
                 relax: bool, land: np.ndarray, throttle_hover: float, an: float, ae: float,
                 ad: float, vel_d_m_s: float, throttle_mix: float) -> tuple:  # fmt: skip
    """One inner-loop cycle and the land detector after it; returns
    (cmd0..cmd3, limit_lower, limit_upper, spool_state, landed) as floats.

    Attitude q (w, x, y, z) and body rate ω (rad/s FRD) from the estimator; the setpoint is the
    quaternion d or, with `use_euler`, Euler angles (roll, pitch, yaw rad) in dw, dx, dy.
    `relax` zeroes the rate integrators first (not flying or landed). Throttle 0..1 is the
    collective used when `flying`; `throttle_mix` (ATC_THR_MIX_*) sets how far above it the
    mixer may lift the average thrust for roll/pitch. ESC commands 0..1 in motor order. The land
    detector (array `land`) sees that collective, the hover throttle, kinematic accel NED and
    vertical speed.
    """
    if use_euler:
        dw, dx, dy, dz = quat_from_euler(dw, dx, dy)
    attitude_step(att, qw, qx, qy, qz, dw, dx, dy, dz, yaw_rate_ff_rad_s)
    if relax:
        rate_relax(roll_pid, pitch_pid, yaw_pid)
    rp_sat = mix[LIM_RP] != 0.0 or mix[LIM_HI] != 0.0
    rate_step(roll_pid, pitch_pid, yaw_pid, torque, att[RATE_SP], att[RATE_SP + 1],
              att[RATE_SP + 2], wx, wy, wz, dt_s, rp_sat, rp_sat, mix[LIM_YAW] != 0.0)  # fmt: skip
    thr = throttle if flying else 0.0
    mixer_step(mix, torque[0], torque[1], torque[2], thr,
               throttle_avg_max(thr, throttle_hover, throttle_mix))  # fmt: skip
    motor_step(mot, mix[THRUST], mix[THRUST + 1], mix[THRUST + 2], mix[THRUST + 3], armed,
               flying, dt_s)  # fmt: skip
    landed = land_step(land, armed, thr, throttle_hover, mot[SPOOL] == 3.0, mix[LIM_LO] != 0.0,
                       an, ae, ad, vel_d_m_s, dt_s)  # fmt: skip
    return (mot[CMD], mot[CMD + 1], mot[CMD + 2], mot[CMD + 3], mix[LIM_LO], mix[LIM_HI],
            mot[SPOOL], 1.0 if landed else 0.0)  # fmt: skip
