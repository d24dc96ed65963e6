"""Vertical position controller (AC_PosControl z): pos -> climb rate -> accel -> throttle.

Cascade (NED down is positive, so "up" quantities are negated where noted):
  vel_sp  = sqrt_controller(z_sp - z, PSC_POSZ_P, accel limit) + vel_ff, clamped to speed limits
  accel_sp = PSC_VELZ_P·(vel_sp - vz) + PSC_VELZ_I·∫ + accel_ff
  throttle = hover·(1 + a_up_sp / g) + PID_accz(a_up_sp, a_up_meas)     (thrust fraction)
The first term is a physical feed-forward (thrust ∝ throttle, hover throttle balances g); the
accel PID (PSC_ACCZ_P/I/D, ArduCopter units: throttle per 10 m/s²) corrects model error.
Collective is divided by cos(tilt) when angle boost is on. Hover throttle MOT_THST_HOVER is
learned in steady flight with a 2 s time constant (ArduCopter update_throttle_hover).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from fcu.core.control.attitude import sqrt_controller_jit
from fcu.core.control.pid import Pid, PidStatus, pid_status, pid_step
from fcu.core.frozen_build import positional_builder
from fcu.core.geometry import GRAVITY_M_S2

# gains array layout used by the kernel
G_POS_P, G_SPEED_UP, G_SPEED_DN, G_ACCEL_MAX, G_ANGLE_BOOST = 0, 1, 2, 3, 4
G_SIZE = 5

HOVER_LEARN_TC_S = 2.0


@dataclass(frozen=True, slots=True)
class AltitudeGains:
    """PSC_*Z* in SI; speeds in m/s (positive numbers), accel m/s²."""

    pos_p: float
    vel_p: float
    vel_i: float
    vel_imax_m_s2: float
    acc_p: float  # throttle per m/s²
    acc_i: float  # throttle per m/s
    acc_d: float
    acc_imax: float  # throttle
    acc_filt_e_hz: float
    speed_up_m_s: float
    speed_dn_m_s: float
    accel_max_m_s2: float
    angle_boost: bool
    hover_learn: bool
    thr_hover_min: float = 0.125
    thr_hover_max: float = 0.6875


@dataclass(frozen=True, slots=True)
class AltitudeControlStatus:
    """Setpoints and terms of the last update (NED down)."""

    pos_sp_d_m: float
    vel_sp_d_m_s: float
    accel_sp_d_m_s2: float
    throttle: float
    throttle_hover: float
    vel: PidStatus
    accel: PidStatus


_build_altitude_status = positional_builder(AltitudeControlStatus)


@njit(cache=True)
def hover_learn_step(throttle_hover: float, throttle_vertical: float, climb_rate_m_s: float,
                     dt_s: float, hover_min: float, hover_max: float) -> float:  # fmt: skip
    """One hover-throttle learning step (ArduCopter update_throttle_hover): the new
    MOT_THST_HOVER, moved toward the throttle that holds height with a 2 s time constant,
    unchanged while climbing or descending faster than 0.6 m/s."""
    if abs(climb_rate_m_s) > 0.6:
        return throttle_hover
    alpha = dt_s / (dt_s + HOVER_LEARN_TC_S)
    h = throttle_hover + alpha * (throttle_vertical - throttle_hover)
    h = h if h < hover_max else hover_max  # max(min, min(max, h)), as Python's min/max
    return h if h > hover_min else hover_min


@njit(cache=True)
def altitude_step(g: np.ndarray, vel_pid: np.ndarray, accel_pid: np.ndarray, pos_sp_d_m: float,
                  vel_ff_d: float, accel_ff_d: float, throttle_hover: float, pos_d_m: float,
                  vel_d_m_s: float, accel_d_m_s2: float, tilt_cos: float, dt_s: float,
                  saturated: bool) -> tuple:  # fmt: skip
    """One z update (NED down): returns (vel_sp m/s, accel_sp m/s², throttle 0..1)."""
    err = pos_sp_d_m - pos_d_m
    vel_sp = sqrt_controller_jit(err, g[G_POS_P], g[G_ACCEL_MAX]) + vel_ff_d
    vel_sp = max(-g[G_SPEED_UP] * 1.5, min(g[G_SPEED_DN] * 1.5, vel_sp))
    accel_sp = pid_step(vel_pid, vel_sp, vel_d_m_s, dt_s, saturated) + accel_ff_d
    accel_sp = max(-2.0 * GRAVITY_M_S2, min(0.9 * GRAVITY_M_S2, accel_sp))
    a_up_sp = -accel_sp
    thr = throttle_hover * (1.0 + a_up_sp / GRAVITY_M_S2)
    thr += pid_step(accel_pid, a_up_sp, -accel_d_m_s2, dt_s, saturated)
    if g[G_ANGLE_BOOST] != 0.0:
        thr /= max(tilt_cos, 0.5)
    thr = 0.0 if thr < 0.0 else 1.0 if thr > 1.0 else thr
    return vel_sp, accel_sp, thr


class AltitudeController:
    """AC_PosControl-like z axis; keeps its own position target."""

    __slots__ = (
        "_accel_pid",
        "_accel_sp",
        "_g",
        "_garr",
        "_vel_pid",
        "_vel_sp",
        "accel_ff_d",
        "pos_sp_d_m",
        "throttle",
        "throttle_hover",
        "vel_ff_d",
    )

    def __init__(self, gains: AltitudeGains, throttle_hover: float) -> None:
        self._vel_pid = Pid()
        self._accel_pid = Pid()
        self.throttle_hover = throttle_hover
        self._garr = np.zeros(G_SIZE)
        self.set_gains(gains)
        self.pos_sp_d_m = 0.0
        self.vel_ff_d = 0.0
        self.accel_ff_d = 0.0
        self._vel_sp = 0.0
        self._accel_sp = 0.0
        self.throttle = 0.0

    def set_gains(self, gains: AltitudeGains) -> None:
        """Apply new gains."""
        self._g = gains
        boost = 1.0 if gains.angle_boost else 0.0
        # in place: the array may be a view into a fused kernel's buffer (position_stage)
        self._garr[:] = (
            gains.pos_p, gains.speed_up_m_s, gains.speed_dn_m_s, gains.accel_max_m_s2, boost,
        )  # fmt: skip
        self._vel_pid.set_gains(gains.vel_p, gains.vel_i, 0.0, imax=gains.vel_imax_m_s2)
        self._accel_pid.set_gains(
            gains.acc_p,
            gains.acc_i,
            gains.acc_d,
            imax=gains.acc_imax,
            filt_e_hz=gains.acc_filt_e_hz,
        )

    @property
    def gains(self) -> AltitudeGains:
        """The gains in use (`set_gains`)."""
        return self._g

    def reset(self, pos_d_m: float, vel_d_m_s: float = 0.0) -> None:
        """Start holding `pos_d_m` (e.g. on mode entry); clears integrators."""
        self.pos_sp_d_m = pos_d_m
        self.vel_ff_d = vel_d_m_s
        self.accel_ff_d = 0.0
        self._vel_sp = vel_d_m_s
        self._vel_pid.reset()
        self._accel_pid.reset()

    def relax(self, pos_d_m: float) -> None:
        """While landed: target follows the vehicle, integrators off (no wind-up on the ground)."""
        self.reset(pos_d_m)

    def set_pos_target(self, pos_d_m: float, vel_ff_d_m_s: float = 0.0) -> None:
        """Hold / go to a fixed altitude (NED down, m)."""
        self.pos_sp_d_m = pos_d_m
        self.vel_ff_d = vel_ff_d_m_s
        self.accel_ff_d = 0.0

    def set_climb_rate(self, climb_rate_up_m_s: float, dt_s: float) -> None:
        """Move the target at a climb rate (m/s up), shaped by the vertical accel limit."""
        g = self._g
        target = -max(-g.speed_dn_m_s, min(g.speed_up_m_s, climb_rate_up_m_s))
        dv = g.accel_max_m_s2 * dt_s
        v = self.vel_ff_d
        v = min(target, v + dv) if target > v else max(target, v - dv)
        self.accel_ff_d = (v - self.vel_ff_d) / dt_s if dt_s > 0.0 else 0.0
        self.vel_ff_d = v
        self.pos_sp_d_m += v * dt_s

    def update(
        self,
        pos_d_m: float,
        vel_d_m_s: float,
        accel_d_m_s2: float,
        tilt_cos: float,
        dt_s: float,
        *,
        limit_lower: bool = False,
        limit_upper: bool = False,
    ) -> float:
        """Return collective thrust fraction 0..1. accel_d is kinematic accel (NED down)."""
        vel_sp, accel_sp, thr = altitude_step(
            self._garr, self._vel_pid.s, self._accel_pid.s, self.pos_sp_d_m, self.vel_ff_d,
            self.accel_ff_d, self.throttle_hover, pos_d_m, vel_d_m_s, accel_d_m_s2, tilt_cos,
            dt_s, limit_lower or limit_upper,
        )  # fmt: skip
        self._vel_sp = vel_sp
        self._accel_sp = accel_sp
        self.throttle = thr
        return thr

    def learn_hover(self, throttle_vertical: float, climb_rate_m_s: float, dt_s: float) -> None:
        """Slowly move MOT_THST_HOVER toward the throttle that holds height (call in steady air)."""
        g = self._g
        if not g.hover_learn or abs(climb_rate_m_s) > 0.6:
            return
        self.throttle_hover = hover_learn_step(
            self.throttle_hover, float(throttle_vertical), float(climb_rate_m_s), float(dt_s),
            g.thr_hover_min, g.thr_hover_max,
        )  # fmt: skip

    def status(self) -> AltitudeControlStatus:
        """Setpoints and PID terms."""
        return _build_altitude_status(
            self.pos_sp_d_m, self._vel_sp, self._accel_sp, self.throttle, self.throttle_hover,
            pid_status(self._vel_pid.s), pid_status(self._accel_pid.s),
        )  # fmt: skip
