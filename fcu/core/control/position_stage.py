"""The xy and z position controllers in one numba call (what a position-controlled mode runs).

GUIDED, AUTO, LOITER, LAND, RTL and BRAKE run the horizontal controller (`position_step`) and
the vertical one (`altitude_step`) every cycle on the same estimate; this kernel runs the two
steps back to back on their state arrays, so a mode pays one call and one result tuple instead
of two calls through the controller classes. Same arithmetic as calling them in turn (the step
functions are shared); the classes stay the API and keep their targets and logged state. The
two controllers' gain and PID arrays become views into one buffer (`pack_position_state`) so
the kernel takes one array: this module is the controllers' friend and reads their arrays.
"""

from __future__ import annotations

import numpy as np
from numba import boolean, float64, njit, types

from fcu.core.control.altitude import G_SIZE as ALT_G_SIZE
from fcu.core.control.altitude import AltitudeController, altitude_step
from fcu.core.control.pid import PID_SIZE
from fcu.core.control.position import G_SIZE as POS_G_SIZE
from fcu.core.control.position import PositionController, position_step
from fcu.core.kernel_entry import entry_point

# Layout of the packed state (`pack_position_state`): the xy gains and velocity PIDs, then
# the z gains and the velocity and acceleration PIDs.
O_PG = 0
O_VN = O_PG + POS_G_SIZE
O_VE = O_VN + PID_SIZE
O_AG = O_VE + PID_SIZE
O_VEL = O_AG + ALT_G_SIZE
O_ACC = O_VEL + PID_SIZE
POSITION_STATE_SIZE = O_ACC + PID_SIZE

_F = float64
# explicit signature: a target given as int is converted on the call, never recompiled
_SIGNATURE = types.UniTuple(float64, 11)(
    float64[::1], _F, _F, _F, _F, _F, _F, _F, _F, _F, _F, _F, boolean, _F, _F, _F, _F, _F, _F,
    _F, _F, _F, boolean,
)  # fmt: skip


def pack_position_state(pos_ctl: PositionController, alt_ctl: AltitudeController) -> np.ndarray:
    """One float64 buffer (layout O_*) holding both controllers' gain arrays and PID states:
    their arrays are copied in and replaced by views into it, so the classes and the kernel
    share them and the kernel takes one array argument (~0.15 µs each to unbox)."""
    buf = np.empty(POSITION_STATE_SIZE)
    for obj, name, start, size in (
        (pos_ctl, "_garr", O_PG, POS_G_SIZE), (pos_ctl._vn_pid, "s", O_VN, PID_SIZE),
        (pos_ctl._ve_pid, "s", O_VE, PID_SIZE), (alt_ctl, "_garr", O_AG, ALT_G_SIZE),
        (alt_ctl._vel_pid, "s", O_VEL, PID_SIZE), (alt_ctl._accel_pid, "s", O_ACC, PID_SIZE),
    ):  # fmt: skip
        view = buf[start : start + size]
        view[:] = getattr(obj, name)
        setattr(obj, name, view)
    return buf


@njit(_SIGNATURE, cache=True)
def position_altitude_step(st: np.ndarray, sp_n: float, sp_e: float, ff_vn: float, ff_ve: float,
                           ff_an: float, ff_ae: float, pos_n: float, pos_e: float, vel_n: float,
                           vel_e: float, yaw_rad: float, saturated_xy: bool, pos_sp_d_m: float,
                           vel_ff_d: float, accel_ff_d: float, throttle_hover: float,
                           pos_d_m: float, vel_d_m_s: float, accel_d_m_s2: float,
                           tilt_cos: float, dt_s: float, saturated_z: bool) -> tuple:  # fmt: skip
    """`position_step` then `altitude_step` on the packed state `st` (the other arguments as
    theirs, NED metres, radians); returns
    (pos_sp N, E, vel_sp N, E, accel_sp N, E, roll, pitch, vel_sp D, accel_sp D, throttle)."""
    sn, se, vn, ve, an, ae, roll, pitch = position_step(
        st[O_PG:O_VN], st[O_VN:O_VE], st[O_VE:O_AG], sp_n, sp_e, ff_vn, ff_ve, ff_an, ff_ae,
        pos_n, pos_e, vel_n, vel_e, yaw_rad, dt_s, saturated_xy,
    )  # fmt: skip
    vd, ad, thr = altitude_step(
        st[O_AG:O_VEL], st[O_VEL:O_ACC], st[O_ACC:], pos_sp_d_m, vel_ff_d, accel_ff_d,
        throttle_hover, pos_d_m, vel_d_m_s, accel_d_m_s2, tilt_cos, dt_s, saturated_z,
    )  # fmt: skip
    return sn, se, vn, ve, an, ae, roll, pitch, vd, ad, thr


_position_altitude_step = entry_point(position_altitude_step)  # without the dispatcher


def run_position_altitude(pos_ctl: PositionController, alt_ctl: AltitudeController,
                          pos_ned_m: tuple, vel_ned_m_s: tuple, accel_ned_m_s2: tuple,
                          yaw_rad: float, tilt_cos: float, dt_s: float, limit_lower: bool,
                          limit_upper: bool) -> tuple[float, float, float]:  # fmt: skip
    """`pos_ctl.update(...)` then `alt_ctl.update(...)` in one kernel call; returns
    (roll_sp rad, pitch_sp rad, collective throttle 0..1) and leaves both controllers in the
    state their own `update` would (targets, logged setpoints). Packs the two controllers'
    state on the first call (`pack_position_state`)."""
    st = pos_ctl._garr.base  # the packed buffer, once pack_position_state ran
    if st is None or st is not alt_ctl._garr.base or len(st) != POSITION_STATE_SIZE:
        st = pack_position_state(pos_ctl, alt_ctl)
    sp, ff, ffa = pos_ctl.pos_sp_ne_m, pos_ctl.vel_ff_ne, pos_ctl.accel_ff_ne
    sp_n, sp_e = sp
    pn, pe, pd = pos_ned_m
    vn, ve, vd = vel_ned_m_s
    sn, se, vn, ve, an, ae, roll, pitch, vd, ad, thr = _position_altitude_step(
        st, sp_n, sp_e, ff[0], ff[1], ffa[0], ffa[1], pn, pe, vn, ve, yaw_rad, limit_upper,
        alt_ctl.pos_sp_d_m, alt_ctl.vel_ff_d, alt_ctl.accel_ff_d, alt_ctl.throttle_hover, pd,
        vd, accel_ned_m_s2[2], tilt_cos, dt_s, limit_lower or limit_upper,
    )  # fmt: skip
    if sn != sp_n or se != sp_e:
        pos_ctl.pos_sp_ne_m = (sn, se)
    pos_ctl._vel_sp = (vn, ve)
    pos_ctl._accel_sp = (an, ae)
    pos_ctl._roll = roll
    pos_ctl._pitch = pitch
    alt_ctl._vel_sp = vd
    alt_ctl._accel_sp = ad
    alt_ctl.throttle = thr
    return roll, pitch, thr
