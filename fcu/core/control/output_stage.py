"""Attitude -> rate -> mixer -> motor shaping in one numba call (the 400 Hz inner loop).

The four controllers keep their own classes and float64 state arrays (`AttitudeController.a`,
the rate PIDs' `Pid.s`, `Mixer.m`, `MotorOutput.o`, `LandDetector.d`); this kernel runs their
numba steps back to back on those arrays, so the Autopilot pays one call instead of four plus
the tuple traffic. The arrays are views into one buffer (`pack_inner_state`), passed as one
argument: each array argument costs the call ~0.15 µs to unbox. Same arithmetic as calling
the classes in turn (the step functions are shared).
"""

from __future__ import annotations

import numpy as np
from numba import boolean, float64, njit, types

from fcu.core.control.altitude import hover_learn_step
from fcu.core.control.attitude import ATT_SIZE, RATE_SP, AttitudeController, attitude_step
from fcu.core.control.mixer import (
    LIM_HI,
    LIM_LO,
    LIM_RP,
    LIM_YAW,
    MIX_SIZE,
    THRUST,
    Mixer,
    mixer_step,
    throttle_avg_max,
)
from fcu.core.control.motor_output import CMD, MOT_SIZE, SPOOL, MotorOutput, motor_step
from fcu.core.control.pid import PID_SIZE
from fcu.core.control.rate import RateController, rate_relax, rate_step
from fcu.core.geometry_jit import quat_from_euler
from fcu.core.land_detector import LAND_SIZE, LandDetector, land_step

# Layout of the packed inner-loop state (offsets of each controller's array in the buffer).
O_ATT = 0
O_ROLL = O_ATT + ATT_SIZE
O_PITCH = O_ROLL + PID_SIZE
O_YAW = O_PITCH + PID_SIZE
O_TORQUE = O_YAW + PID_SIZE
O_MIX = O_TORQUE + 3
O_MOT = O_MIX + MIX_SIZE
O_LAND = O_MOT + MOT_SIZE
INNER_SIZE = O_LAND + LAND_SIZE


def pack_inner_state(att: AttitudeController, rate: RateController, mixer: Mixer,
                     motors: MotorOutput, land: LandDetector) -> np.ndarray:  # fmt: skip
    """One float64 buffer holding the inner-loop controllers' state (layout O_*): their arrays
    are copied in and replaced by views into it, so the classes and `output_stage` share the
    state. Call again after replacing one of the objects (a new Mixer on FRAME_TYPE)."""
    buf = np.empty(INNER_SIZE)
    roll, pitch, yaw = rate.pids
    for obj, name, start, size in (
        (att, "a", O_ATT, ATT_SIZE), (roll, "s", O_ROLL, PID_SIZE),
        (pitch, "s", O_PITCH, PID_SIZE), (yaw, "s", O_YAW, PID_SIZE),
        (rate, "torque", O_TORQUE, 3), (mixer, "m", O_MIX, MIX_SIZE),
        (motors, "o", O_MOT, MOT_SIZE), (land, "d", O_LAND, LAND_SIZE),
    ):  # fmt: skip
        view = buf[start : start + size]
        view[:] = getattr(obj, name)
        setattr(obj, name, view)
    return buf


_A = float64[::1]
# An explicit signature: a mode's int (say a 0 setpoint) is converted to float64 on the call
# instead of compiling another specialisation in flight.
_SIGNATURE = types.UniTuple(float64, 9)(
    _A, float64, float64, float64, float64, boolean, float64, float64, float64, float64, float64,
    float64, float64, float64, float64, float64, boolean, boolean, boolean, float64, float64,
    float64, float64, float64, float64, boolean, float64, float64, float64,
)  # fmt: skip


@njit(_SIGNATURE, cache=True)
def output_stage(st: np.ndarray, qw: float, qx: float, qy: float, qz: float, use_euler: bool,
                 dw: float, dx: float, dy: float, dz: float, yaw_rate_ff_rad_s: float, wx: float,
                 wy: float, wz: float, dt_s: float, throttle: float, armed: bool, flying: bool,
                 relax: bool, throttle_hover: float, an: float, ae: float, ad: float,
                 vel_d_m_s: float, throttle_mix: float, learn_hover: bool, tilt_cos: float,
                 hover_min: float, hover_max: float) -> tuple:  # fmt: skip
    """One inner-loop cycle, the land detector and hover-throttle learning after it; returns
    (cmd0..cmd3, limit_lower, limit_upper, spool_state, landed, throttle_hover) as floats.

    Attitude q (w, x, y, z) and body rate ω (rad/s FRD) from the estimator; the setpoint is the
    quaternion d or, with `use_euler`, Euler angles (roll, pitch, yaw rad) in dw, dx, dy.
    `relax` zeroes the rate integrators first (not flying or landed). Throttle 0..1 is the
    collective used when `flying`; `throttle_mix` (ATC_THR_MIX_*) sets how far above it the
    mixer may lift the average thrust for roll/pitch. ESC commands 0..1 in motor order. The land
    detector (its part of `st`) sees that collective, the hover throttle, kinematic accel NED and
    vertical speed. `st` is the packed state (`pack_inner_state`). With `learn_hover` (armed,
    MOT_HOVER_LEARN on, not a manual-throttle mode) the hover throttle learns from the
    collective times `tilt_cos` while spooled up, in the air and nearly level (tilt_cos >
    0.985), kept within [hover_min, hover_max] (`hover_learn_step`); else it is returned
    unchanged.
    """
    att = st[O_ATT:O_ROLL]
    roll_pid, pitch_pid, yaw_pid = st[O_ROLL:O_PITCH], st[O_PITCH:O_YAW], st[O_YAW:O_TORQUE]
    torque, mix, mot, land = st[O_TORQUE:O_MIX], st[O_MIX:O_MOT], st[O_MOT:O_LAND], st[O_LAND:]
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
    hover = throttle_hover
    if learn_hover and mot[SPOOL] == 3.0 and not landed and tilt_cos > 0.985:
        hover = hover_learn_step(throttle_hover, throttle * tilt_cos, -vel_d_m_s, dt_s,
                                 hover_min, hover_max)  # fmt: skip
    return (mot[CMD], mot[CMD + 1], mot[CMD + 2], mot[CMD + 3], mix[LIM_LO], mix[LIM_HI],
            mot[SPOOL], 1.0 if landed else 0.0, hover)  # fmt: skip
