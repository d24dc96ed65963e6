"""LOITER: sticks command horizontal velocity (LOIT_SPEED), centred sticks hold position."""

from __future__ import annotations

import math

from fcu.core.modes.base import CopterMode, FlightMode, Setpoints, make_setpoints


class LoiterMode(FlightMode):
    """Position hold with pilot repositioning and climb-rate throttle."""

    number = CopterMode.LOITER
    name = "LOITER"
    requires_position = True
    allows_arming = True
    has_manual_throttle = False
    is_autopilot = False

    def init(self) -> bool:
        super().init()
        nav = self.ctx.nav
        self.ctx.pos_ctl.reset((nav.pos_ned_m[0], nav.pos_ned_m[1]))
        self.ctx.alt_ctl.reset(nav.pos_ned_m[2], nav.vel_ned_m_s[2])
        return True

    def run(self, dt_s: float) -> Setpoints:
        ctx = self.ctx
        cfg = ctx.cfg
        climb = self.pilot_climb_rate()
        if not ctx.armed or (ctx.landed and climb <= 0.0):
            return self.ground_idle()
        p = ctx.pilot
        yaw_now = ctx.nav.euler_rad[2]
        fwd = -p.pitch * cfg.loiter_speed_m_s
        right = p.roll * cfg.loiter_speed_m_s
        c, s = math.cos(yaw_now), math.sin(yaw_now)
        vn, ve = c * fwd - s * right, s * fwd + c * right
        sticks = abs(p.pitch) > 0.02 or abs(p.roll) > 0.02
        accel = cfg.loiter_accel_m_s2 if sticks else cfg.loiter_brake_accel_m_s2 * 2.0
        ctx.pos_ctl.set_vel_target((vn, ve), dt_s, accel)
        ctx.alt_ctl.set_climb_rate(climb, dt_s)
        roll, pitch, thr = ctx.run_position_altitude(dt_s)
        yaw_rate = self.pilot_yaw_rate()
        yaw = self.advance_yaw(yaw_rate, dt_s)
        return make_setpoints(roll, pitch, yaw, yaw_rate, thr, True, None)
