"""ALT_HOLD: sticks set lean angles and yaw rate; throttle stick sets climb rate (mid = hold)."""

from __future__ import annotations

from fcu.core.modes.base import CopterMode, FlightMode, Setpoints, make_setpoints


class AltHoldMode(FlightMode):
    """Pilot sets lean angles and climb rate; altitude is held at centre stick."""

    number = CopterMode.ALT_HOLD
    name = "ALT_HOLD"
    requires_position = False
    allows_arming = True
    has_manual_throttle = False
    is_autopilot = False

    def init(self) -> bool:
        super().init()
        nav = self.ctx.nav
        self.ctx.alt_ctl.reset(nav.pos_ned_m[2], nav.vel_ned_m_s[2])
        return True

    def run(self, dt_s: float) -> Setpoints:
        ctx = self.ctx
        climb = self.pilot_climb_rate()
        if not ctx.armed or (ctx.landed and climb <= 0.0):
            return self.ground_idle()
        roll, pitch = self.pilot_lean_angles()
        yaw_rate = self.pilot_yaw_rate()
        yaw = self.advance_yaw(yaw_rate, dt_s)
        ctx.alt_ctl.set_climb_rate(climb, dt_s)
        thr = ctx.run_altitude(dt_s)
        return make_setpoints(roll, pitch, yaw, yaw_rate, thr, True, None)
