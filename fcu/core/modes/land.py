"""LAND: descend (fast above LAND_ALT_LOW, LAND_SPEED below), hold position, disarm on touchdown."""

from __future__ import annotations

from fcu.core.modes.base import CopterMode, FlightMode, ModeContext, Setpoints, make_setpoints


def land_descent_rate(ctx: ModeContext) -> float:
    """Descent rate (m/s, positive down) for the current height above home."""
    cfg = ctx.cfg
    if ctx.height_above_home_m > cfg.land_alt_low_m:
        return cfg.land_speed_high_m_s
    return cfg.land_speed_m_s


def run_landing(mode: FlightMode, dt_s: float, *, hold_position: bool) -> Setpoints:
    """Shared by LAND and RTL's final phase: descend and request disarm once landed."""
    ctx = mode.ctx
    if not ctx.armed:
        return mode.ground_idle()
    if ctx.landed:
        ctx.request_disarm("landed")
        return mode.ground_idle()
    ctx.alt_ctl.set_climb_rate(-land_descent_rate(ctx), dt_s)
    if hold_position:
        ctx.pos_ctl.set_vel_target((0.0, 0.0), dt_s, ctx.cfg.wp_accel_m_s2)
        roll, pitch, thr = ctx.run_position_altitude(dt_s)
    else:
        roll, pitch = mode.pilot_lean_angles()
        thr = ctx.run_altitude(dt_s)
    return make_setpoints(roll, pitch, mode.yaw_sp_rad, 0.0, thr, True, None)


class LandMode(FlightMode):
    """Autonomous landing at the current position (or level, without a position estimate)."""

    number = CopterMode.LAND
    name = "LAND"
    requires_position = False
    allows_arming = False
    has_manual_throttle = False
    is_autopilot = True

    def init(self) -> bool:
        super().init()
        ctx = self.ctx
        nav = ctx.nav
        self._hold_position = nav.health.horiz_pos_ok
        ctx.pos_ctl.reset((nav.pos_ned_m[0], nav.pos_ned_m[1]))
        ctx.pos_ctl.vel_ff_ne = (nav.vel_ned_m_s[0], nav.vel_ned_m_s[1])
        ctx.alt_ctl.reset(nav.pos_ned_m[2], nav.vel_ned_m_s[2])
        return True

    def run(self, dt_s: float) -> Setpoints:
        hold = self._hold_position and self.ctx.nav.health.horiz_pos_ok
        return run_landing(self, dt_s, hold_position=hold)
