"""Horizontal position controller (AC_PosControl xy): pos -> vel -> accel -> lean angles.

  vel_sp   = sqrt_controller(|p_sp - p|, PSC_POSXY_P, accel limit) along the error + vel_ff,
             limited to the speed limit
  accel_sp = PID(vel_sp - vel) per axis (PSC_VELXY_P/I/D, IMAX) + accel_ff, limited to
             g·tan(ANGLE_MAX)
  lean     = rotate accel into the yaw frame: pitch = atan(-a_fwd / g),
             roll = atan(a_right·cos(pitch) / g)
All NED metres; angles radians.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from fcu.core.control.attitude import sqrt_controller_jit
from fcu.core.control.pid import Pid, PidStatus, pid_status, pid_step
from fcu.core.frozen_build import positional_builder
from fcu.core.geometry import GRAVITY_M_S2

# gains array layout (PositionGains in order, then the derived accel limit)
G_POS_P, G_SPEED_MAX, G_ACCEL_LIMIT = 0, 1, 2
G_SIZE = 3


@dataclass(frozen=True, slots=True)
class PositionGains:
    """PSC_*XY* and limits in SI."""

    pos_p: float
    vel_p: float
    vel_i: float
    vel_d: float
    vel_imax_m_s2: float
    vel_filt_d_hz: float
    speed_max_m_s: float
    accel_max_m_s2: float
    angle_max_rad: float


@dataclass(frozen=True, slots=True)
class PositionControlStatus:
    """Setpoints (NED) and PID terms of the last update."""

    pos_sp_ned_m: tuple[float, float]
    vel_sp_ned_m_s: tuple[float, float]
    accel_sp_ned_m_s2: tuple[float, float]
    roll_sp_rad: float
    pitch_sp_rad: float
    vel_n: PidStatus
    vel_e: PidStatus


_build_position_status = positional_builder(PositionControlStatus)


@njit(cache=True)
def position_step(g: np.ndarray, vn_pid: np.ndarray, ve_pid: np.ndarray, sp_n: float,
                  sp_e: float, ff_vn: float, ff_ve: float, ff_an: float, ff_ae: float,
                  pos_n: float, pos_e: float, vel_n: float, vel_e: float, yaw_rad: float,
                  dt_s: float, saturated: bool) -> tuple:  # fmt: skip
    """One NE update: returns (pos_sp N, E (leashed), vel_sp N, E, accel_sp N, E, roll, pitch).

    `g` holds POS_P, the speed limit (m/s) and the accel limit (m/s²); metres NED, radians.
    """
    pos_p = g[G_POS_P]
    speed_max = g[G_SPEED_MAX]
    a_lim = g[G_ACCEL_LIMIT]
    en = sp_n - pos_n
    ee = sp_e - pos_e
    dist = math.hypot(en, ee)
    # leash: don't let the target run away from the vehicle
    leash = 5.0 * max(1.0, speed_max / max(pos_p, 0.1))
    if dist > leash:
        k = leash / dist
        sp_n, sp_e = pos_n + en * k, pos_e + ee * k
        en, ee, dist = en * k, ee * k, leash
    if dist > 1e-9:
        v = sqrt_controller_jit(dist, pos_p, a_lim)
        vn, ve = en / dist * v, ee / dist * v
    else:
        vn = ve = 0.0
    vn += ff_vn
    ve += ff_ve
    sp = math.hypot(vn, ve)
    vmax = speed_max * 1.2
    if sp > vmax:
        vn, ve = vn * vmax / sp, ve * vmax / sp
    an = pid_step(vn_pid, vn, vel_n, dt_s, saturated) + ff_an
    ae = pid_step(ve_pid, ve, vel_e, dt_s, saturated) + ff_ae
    amag = math.hypot(an, ae)
    if amag > a_lim:
        an, ae = an * a_lim / amag, ae * a_lim / amag
    cy, sy = math.cos(yaw_rad), math.sin(yaw_rad)
    a_fwd = cy * an + sy * ae
    a_right = -sy * an + cy * ae
    pitch = math.atan(-a_fwd / GRAVITY_M_S2)
    roll = math.atan(a_right * math.cos(pitch) / GRAVITY_M_S2)
    return sp_n, sp_e, vn, ve, an, ae, roll, pitch


class PositionController:
    """AC_PosControl-like NE controller with its own position target."""

    __slots__ = (
        "_accel_sp",
        "_g",
        "_garr",
        "_pitch",
        "_roll",
        "_ve_pid",
        "_vel_sp",
        "_vn_pid",
        "accel_ff_ne",
        "pos_sp_ne_m",
        "vel_ff_ne",
    )

    def __init__(self, gains: PositionGains) -> None:
        self._vn_pid = Pid()
        self._ve_pid = Pid()
        self._garr = np.zeros(G_SIZE)
        self.set_gains(gains)
        self.pos_sp_ne_m = (0.0, 0.0)
        self.vel_ff_ne = (0.0, 0.0)
        self.accel_ff_ne = (0.0, 0.0)
        self._vel_sp = (0.0, 0.0)
        self._accel_sp = (0.0, 0.0)
        self._roll = 0.0
        self._pitch = 0.0

    def set_gains(self, gains: PositionGains) -> None:
        """Apply new gains."""
        self._g = gains
        # in place: the array may be a view into a fused kernel's buffer (position_stage)
        self._garr[:] = (gains.pos_p, gains.speed_max_m_s, self.accel_limit_m_s2)
        for pid in (self._vn_pid, self._ve_pid):
            pid.set_gains(
                gains.vel_p, gains.vel_i, gains.vel_d,
                imax=gains.vel_imax_m_s2, filt_d_hz=gains.vel_filt_d_hz,
            )  # fmt: skip

    @property
    def accel_limit_m_s2(self) -> float:
        """Largest horizontal accel the lean limit allows."""
        g = self._g
        return min(g.accel_max_m_s2, GRAVITY_M_S2 * math.tan(g.angle_max_rad))

    def reset(
        self, pos_ne_m: tuple[float, float], vel_ne_m_s: tuple[float, float] = (0.0, 0.0)
    ) -> None:
        """Hold `pos_ne_m`, integrators cleared."""
        self.pos_sp_ne_m = (pos_ne_m[0], pos_ne_m[1])
        self.vel_ff_ne = (0.0, 0.0)
        self.accel_ff_ne = (0.0, 0.0)
        self._vn_pid.reset()
        self._ve_pid.reset()
        del vel_ne_m_s

    def set_pos_target(
        self, pos_ne_m: tuple[float, float], vel_ff_ne_m_s: tuple[float, float] = (0.0, 0.0)
    ) -> None:
        """Go to / hold a NE position, with an optional velocity feed-forward."""
        self.pos_sp_ne_m = (pos_ne_m[0], pos_ne_m[1])
        self.vel_ff_ne = (vel_ff_ne_m_s[0], vel_ff_ne_m_s[1])
        self.accel_ff_ne = (0.0, 0.0)

    def set_vel_target(
        self, vel_ne_m_s: tuple[float, float], dt_s: float, accel_m_s2: float
    ) -> None:
        """Fly a velocity (NE m/s): the target velocity slews at `accel_m_s2`, position follows."""
        vn, ve = self.vel_ff_ne
        tn = vel_ne_m_s[0] - vn
        te = vel_ne_m_s[1] - ve
        d = math.hypot(tn, te)
        step = accel_m_s2 * dt_s
        if d > step > 0.0:
            tn, te = tn * step / d, te * step / d
        self.accel_ff_ne = (tn / dt_s, te / dt_s) if dt_s > 0.0 else (0.0, 0.0)
        vn, ve = vn + tn, ve + te
        self.vel_ff_ne = (vn, ve)
        self.pos_sp_ne_m = (self.pos_sp_ne_m[0] + vn * dt_s, self.pos_sp_ne_m[1] + ve * dt_s)

    def update(
        self,
        pos_ne_m: tuple[float, float],
        vel_ne_m_s: tuple[float, float],
        yaw_rad: float,
        dt_s: float,
        *,
        saturated: bool = False,
    ) -> tuple[float, float]:
        """Return (roll_sp, pitch_sp) in radians."""
        sp, ff, ffa = self.pos_sp_ne_m, self.vel_ff_ne, self.accel_ff_ne
        sp_n, sp_e, vn, ve, an, ae, roll, pitch = position_step(
            self._garr, self._vn_pid.s, self._ve_pid.s, sp[0], sp[1], ff[0], ff[1], ffa[0],
            ffa[1], pos_ne_m[0], pos_ne_m[1], vel_ne_m_s[0], vel_ne_m_s[1], yaw_rad, dt_s,
            saturated,
        )  # fmt: skip
        if sp_n != sp[0] or sp_e != sp[1]:
            self.pos_sp_ne_m = (sp_n, sp_e)
        self._vel_sp = (vn, ve)
        self._accel_sp = (an, ae)
        self._roll, self._pitch = roll, pitch
        return roll, pitch

    def status(self) -> PositionControlStatus:
        """Setpoints and PID terms."""
        return _build_position_status(
            self.pos_sp_ne_m, self._vel_sp, self._accel_sp, self._roll, self._pitch,
            pid_status(self._vn_pid.s), pid_status(self._ve_pid.s),
        )  # fmt: skip
