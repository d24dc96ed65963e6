"""STABILIZE: sticks set lean angles and yaw rate, throttle stick sets collective directly."""

from __future__ import annotations

from fcu.core.modes.base import CopterMode, FlightMode, Setpoints, make_setpoints


def pilot_throttle_curve(stick: float, throttle_hover: float) -> float:
    """ArduCopter get_pilot_desired_throttle: mid stick gives the hover throttle.

    Piecewise-linear stretch around mid stick, then a cubic expo chosen so 0.5 -> hover.
    """
    t = stick * 0.5 / 0.5 if stick < 0.5 else 0.5 + (stick - 0.5) * 0.5 / 0.5
    expo = max(-0.5, min(1.0, -(throttle_hover - 0.5) / 0.375))
    return t * (1.0 - expo) + expo * t * t * t


class StabilizeMode(FlightMode):
    """Manual throttle, self-levelling attitude."""

    number = CopterMode.STABILIZE
    name = "STABILIZE"
    requires_position = False
    allows_arming = True
    has_manual_throttle = True
    is_autopilot = False

    def run(self, dt_s: float) -> Setpoints:
        ctx = self.ctx
        thr_stick = ctx.pilot.throttle
        if not ctx.armed or (ctx.landed and thr_stick <= 0.0):
            return self.ground_idle()
        roll, pitch = self.pilot_lean_angles()
        yaw_rate = self.pilot_yaw_rate()
        yaw = self.advance_yaw(yaw_rate, dt_s)
        thr = pilot_throttle_curve(thr_stick, ctx.alt_ctl.throttle_hover)
        if ctx.cfg.altitude.angle_boost:
            thr /= max(ctx.tilt_cos, 0.5)
        nav = ctx.nav
        ctx.alt_ctl.relax(nav.pos_ned_m[2])  # ready for a switch to ALT_HOLD
        return make_setpoints(roll, pitch, yaw, yaw_rate, min(1.0, thr), True, None)
