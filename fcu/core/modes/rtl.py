"""RTL: climb to RTL_ALT, return to home at RTL_SPEED, loiter RTL_LOIT_TIME, descend and land.

"Home" is the best return point: the closest rally point when one is closer than home (see
`fcu.core.rally`); the return altitude is then at least the rally point's altitude.

Phases follow ArduCopter mode_rtl: CLIMB (to max(RTL_ALT, current + RTL_CLIMB_MIN) above home),
RETURN (straight line at the return altitude), LOITER_AT_HOME, FINAL_DESCENT (to RTL_ALT_FINAL
and hold when it's > 0) or LAND (touchdown, then disarm).
"""

from __future__ import annotations

import math
from enum import IntEnum

from fcu.core.modes.base import CopterMode, FlightMode, Setpoints, make_setpoints
from fcu.core.modes.land import run_landing
from fcu.core.modes.track import LineTrack
from fcu.core.rally import best_return_point


class RtlPhase(IntEnum):
    """RTL state machine."""

    CLIMB = 0
    RETURN = 1
    LOITER_AT_HOME = 2
    FINAL_DESCENT = 3
    LAND = 4


class RtlMode(FlightMode):
    """Return to launch."""

    number = CopterMode.RTL
    name = "RTL"
    requires_position = True
    allows_arming = False
    has_manual_throttle = False
    is_autopilot = True

    def init(self) -> bool:
        super().init()
        ctx = self.ctx
        if ctx.home_ned_m is None:
            return False
        nav = ctx.nav
        ctx.pos_ctl.reset((nav.pos_ned_m[0], nav.pos_ned_m[1]))
        ctx.alt_ctl.reset(nav.pos_ned_m[2], nav.vel_ned_m_s[2])
        cfg = ctx.cfg
        home_d = ctx.home_ned_m[2]
        target, self.to_rally = best_return_point(
            nav.pos_ned_m, ctx.home_ned_m, ctx.rally_ned_m,
            include_home=cfg.rally_incl_home, limit_km=cfg.rally_limit_km,
        )  # fmt: skip
        self.target_ned_m = target
        h_now = home_d - nav.pos_ned_m[2]
        self.return_alt_m = max(cfg.rtl_alt_m, h_now + cfg.rtl_climb_min_m)
        if self.to_rally:
            self.return_alt_m = max(self.return_alt_m, home_d - target[2])
        self.phase = RtlPhase.CLIMB
        self._loiter_s = 0.0
        self._start_leg(
            (nav.pos_ned_m[0], nav.pos_ned_m[1], home_d - self.return_alt_m), vertical=True
        )
        return True

    def _start_leg(self, dest, *, vertical: bool) -> None:
        ctx = self.ctx
        cfg = ctx.cfg
        start = (ctx.pos_ctl.pos_sp_ne_m[0], ctx.pos_ctl.pos_sp_ne_m[1], ctx.alt_ctl.pos_sp_d_m)
        self._track = LineTrack(
            start, dest, speed_xy=cfg.rtl_speed_m_s, speed_up=cfg.wp_speed_up_m_s,
            speed_dn=cfg.wp_speed_dn_m_s,
            accel_m_s2=cfg.wp_accel_z_m_s2 if vertical else cfg.wp_accel_m_s2,
            jerk_m_s3=cfg.jerk_z_m_s3 if vertical else cfg.jerk_xy_m_s3,
        )  # fmt: skip

    def _fly_track(self, dt_s: float) -> Setpoints:
        ctx = self.ctx
        nav = ctx.nav
        sp = (ctx.pos_ctl.pos_sp_ne_m[0], ctx.pos_ctl.pos_sp_ne_m[1], ctx.alt_ctl.pos_sp_d_m)
        pos, vel = self._track.advance(dt_s, hold=math.dist(nav.pos_ned_m, sp) > 10.0)
        ctx.follow_track(pos, vel, self._track.accel_ned_m_s2)
        roll, pitch, thr = ctx.run_position_altitude(dt_s)
        return make_setpoints(roll, pitch, self.yaw_sp_rad, 0.0, thr, True, None)

    def run(self, dt_s: float) -> Setpoints:
        ctx = self.ctx
        cfg = ctx.cfg
        if not ctx.armed or (ctx.landed and self.phase is not RtlPhase.LAND):
            return self.ground_idle()
        home = self.target_ned_m
        if self.phase is RtlPhase.CLIMB:
            out = self._fly_track(dt_s)
            if self._track.done:
                self.phase = RtlPhase.RETURN
                home_d = ctx.home_ned_m[2] if ctx.home_ned_m is not None else home[2]
                self._start_leg((home[0], home[1], home_d - self.return_alt_m), vertical=False)
            return out
        if self.phase is RtlPhase.RETURN:
            out = self._fly_track(dt_s)
            nav = ctx.nav
            dist_home = math.hypot(nav.pos_ned_m[0] - home[0], nav.pos_ned_m[1] - home[1])
            if self._track.done and dist_home < cfg.wp_radius_m:
                self.phase = RtlPhase.LOITER_AT_HOME
            return out
        if self.phase is RtlPhase.LOITER_AT_HOME:
            out = self._fly_track(dt_s)
            self._loiter_s += dt_s
            if self._loiter_s >= cfg.rtl_loiter_time_s:
                if cfg.rtl_alt_final_m > 0.0:
                    self.phase = RtlPhase.FINAL_DESCENT
                    self._start_leg(
                        (home[0], home[1], ctx.home_ned_m[2] - cfg.rtl_alt_final_m),
                        vertical=True,
                    )
                else:
                    self.phase = RtlPhase.LAND
                    ctx.pos_ctl.vel_ff_ne = (0.0, 0.0)
            return out
        if self.phase is RtlPhase.FINAL_DESCENT:
            return self._fly_track(dt_s)
        return run_landing(self, dt_s, hold_position=ctx.nav.health.horiz_pos_ok)
