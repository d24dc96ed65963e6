"""BRAKE: stop as fast as the lean limit allows, then hold position and altitude."""

from __future__ import annotations

from fcu.core.modes.base import CopterMode, FlightMode, Setpoints, make_setpoints


class BrakeMode(FlightMode):
    """Decelerate to zero velocity and hold (ArduCopter mode_brake)."""

    number = CopterMode.BRAKE
    name = "BRAKE"
    requires_position = True
    allows_arming = False
    has_manual_throttle = False
    is_autopilot = False

    def init(self) -> bool:
        super().init()
        ctx = self.ctx
        nav = ctx.nav
        ctx.pos_ctl.reset((nav.pos_ned_m[0], nav.pos_ned_m[1]))
        ctx.pos_ctl.vel_ff_ne = (nav.vel_ned_m_s[0], nav.vel_ned_m_s[1])
        ctx.alt_ctl.reset(nav.pos_ned_m[2], nav.vel_ned_m_s[2])
        return True

    def run(self, dt_s: float) -> Setpoints:
        ctx = self.ctx
        if not ctx.armed or ctx.landed:
            return self.ground_idle()
        ctx.pos_ctl.set_vel_target((0.0, 0.0), dt_s, ctx.pos_ctl.accel_limit_m_s2 * 0.7)
        ctx.alt_ctl.set_climb_rate(0.0, dt_s)
        roll, pitch, thr = ctx.run_position_altitude(dt_s)
        return make_setpoints(roll, pitch, self.yaw_sp_rad, 0.0, thr, True, None)
