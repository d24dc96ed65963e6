"""GUIDED: takeoff to an altitude, then follow position, velocity or attitude targets.

Targets come from the GCS / offboard API (SET_POSITION_TARGET_*, SET_ATTITUDE_TARGET,
MAV_CMD_NAV_TAKEOFF). Velocity and attitude targets time out after GUID_TIMEOUT seconds
(the vehicle then stops and holds), like ArduCopter.
"""

from __future__ import annotations

import math
from enum import IntEnum

from fcu.core.geometry import Quat, Vec3, is_finite_seq, quat_normalize, quat_to_euler
from fcu.core.modes.base import CopterMode, FlightMode, Setpoints
from fcu.core.modes.track import LineTrack


class GuidedSubmode(IntEnum):
    """What the GUIDED target currently is."""

    IDLE = 0
    TAKEOFF = 1
    POSITION = 2
    VELOCITY = 3
    ATTITUDE = 4


class GuidedMode(FlightMode):
    """Autopilot-controlled flight to targets set by commands."""

    number = CopterMode.GUIDED
    name = "GUIDED"
    requires_position = True
    allows_arming = True
    has_manual_throttle = False
    is_autopilot = True

    def init(self) -> bool:
        super().init()
        ctx = self.ctx
        nav = ctx.nav
        self.submode = GuidedSubmode.IDLE
        self._track: LineTrack | None = None
        self._target_pos: Vec3 = nav.pos_ned_m
        self._target_vel: Vec3 = (0.0, 0.0, 0.0)
        self._target_yaw_rate = 0.0
        self._target_q: Quat | None = None
        self._target_thrust = 0.0
        self._target_time_us = ctx.time_us
        ctx.pos_ctl.reset((nav.pos_ned_m[0], nav.pos_ned_m[1]))
        ctx.alt_ctl.reset(nav.pos_ned_m[2], nav.vel_ned_m_s[2])
        if not ctx.landed:
            self.submode = GuidedSubmode.POSITION
        return True

    # --- targets -------------------------------------------------------------------------------
    def start_takeoff(self, alt_above_home_m: float) -> bool:
        """Climb vertically to `alt_above_home_m`; only while armed and landed."""
        ctx = self.ctx
        if not (ctx.armed and ctx.landed) or not math.isfinite(alt_above_home_m):
            return False
        if alt_above_home_m <= 0.0:
            return False
        nav = ctx.nav
        home_d = ctx.home_ned_m[2] if ctx.home_ned_m is not None else nav.pos_ned_m[2]
        start = nav.pos_ned_m
        dest = (start[0], start[1], home_d - alt_above_home_m)
        cfg = ctx.cfg
        self._track = LineTrack(
            start, dest, speed_xy=cfg.wp_speed_m_s, speed_up=cfg.wp_speed_up_m_s,
            speed_dn=cfg.wp_speed_dn_m_s, accel_m_s2=cfg.wp_accel_z_m_s2,
        )  # fmt: skip
        self._target_pos = dest
        ctx.pos_ctl.reset((start[0], start[1]))
        ctx.alt_ctl.reset(start[2])
        self.submode = GuidedSubmode.TAKEOFF
        return True

    def set_position_target(self, pos_ned_m: Vec3, yaw_rad: float | None = None) -> bool:
        """Fly to a NED position (m from the EKF origin) at WPNAV speeds."""
        ctx = self.ctx
        if not is_finite_seq(pos_ned_m) or len(pos_ned_m) != 3:
            return False
        if yaw_rad is not None and not math.isfinite(yaw_rad):
            return False
        if not ctx.armed or ctx.landed:
            return False
        cfg = ctx.cfg
        start = (ctx.pos_ctl.pos_sp_ne_m[0], ctx.pos_ctl.pos_sp_ne_m[1], ctx.alt_ctl.pos_sp_d_m)
        self._track = LineTrack(
            start, tuple(pos_ned_m), speed_xy=cfg.wp_speed_m_s, speed_up=cfg.wp_speed_up_m_s,
            speed_dn=cfg.wp_speed_dn_m_s, accel_m_s2=cfg.wp_accel_m_s2,
        )  # type: ignore[arg-type]  # fmt: skip
        self._target_pos = tuple(pos_ned_m)  # type: ignore[assignment]
        if yaw_rad is not None:
            self.yaw_sp_rad = yaw_rad
        self.submode = GuidedSubmode.POSITION
        return True

    def set_velocity_target(self, vel_ned_m_s: Vec3, yaw_rate_rad_s: float = 0.0) -> bool:
        """Fly a NED velocity (m/s); must be refreshed within GUID_TIMEOUT."""
        ctx = self.ctx
        if len(vel_ned_m_s) != 3 or not is_finite_seq((*vel_ned_m_s, yaw_rate_rad_s)):
            return False
        if not ctx.armed or ctx.landed:
            return False
        self._target_vel = tuple(vel_ned_m_s)  # type: ignore[assignment]
        self._target_yaw_rate = yaw_rate_rad_s
        self._target_time_us = ctx.time_us
        self.submode = GuidedSubmode.VELOCITY
        return True

    def set_attitude_target(self, q_wxyz: Quat, thrust: float, yaw_rate_rad_s: float = 0.0) -> bool:
        """Hold an attitude with a collective thrust 0..1; must be refreshed within GUID_TIMEOUT."""
        ctx = self.ctx
        if len(q_wxyz) != 4 or not is_finite_seq((*q_wxyz, thrust, yaw_rate_rad_s)):
            return False
        if not 0.0 <= thrust <= 1.0 or not ctx.armed:
            return False
        self._target_q = quat_normalize(tuple(q_wxyz))  # type: ignore[arg-type]
        self._target_thrust = thrust
        self._target_yaw_rate = yaw_rate_rad_s
        self._target_time_us = ctx.time_us
        self.submode = GuidedSubmode.ATTITUDE
        return True

    # --- run -----------------------------------------------------------------------------------
    def _timed_out(self) -> bool:
        return (self.ctx.time_us - self._target_time_us) * 1e-6 > self.ctx.cfg.guided_timeout_s

    def _hold_here(self) -> None:
        ctx = self.ctx
        nav = ctx.nav
        self._track = None
        self._target_pos = (ctx.pos_ctl.pos_sp_ne_m[0], ctx.pos_ctl.pos_sp_ne_m[1],
                            ctx.alt_ctl.pos_sp_d_m)  # fmt: skip
        del nav
        self.submode = GuidedSubmode.POSITION

    def run(self, dt_s: float) -> Setpoints:
        ctx = self.ctx
        cfg = ctx.cfg
        sub = self.submode
        if not ctx.armed or (ctx.landed and sub is not GuidedSubmode.TAKEOFF
                             and sub is not GuidedSubmode.ATTITUDE):  # fmt: skip
            self.submode = GuidedSubmode.IDLE
            return self.ground_idle()
        if sub in (GuidedSubmode.VELOCITY, GuidedSubmode.ATTITUDE) and self._timed_out():
            self._hold_here()
            sub = self.submode
        if sub is GuidedSubmode.ATTITUDE:
            q = self._target_q
            assert q is not None
            r, p, y = quat_to_euler(q)
            return Setpoints(r, p, y, self._target_yaw_rate, self._target_thrust, True, q)
        yaw_rate = 0.0
        if sub is GuidedSubmode.VELOCITY:
            v = self._target_vel
            ctx.pos_ctl.set_vel_target((v[0], v[1]), dt_s, cfg.wp_accel_m_s2)
            ctx.alt_ctl.set_climb_rate(-v[2], dt_s)
            yaw_rate = self._target_yaw_rate
        else:
            track = self._track
            if track is not None:
                nav = ctx.nav
                lag = math.dist(nav.pos_ned_m, (ctx.pos_ctl.pos_sp_ne_m[0],
                                                ctx.pos_ctl.pos_sp_ne_m[1],
                                                ctx.alt_ctl.pos_sp_d_m))  # fmt: skip
                pos, vel = track.advance(dt_s, hold=lag > 10.0)
                ctx.pos_ctl.set_pos_target((pos[0], pos[1]), (vel[0], vel[1]))
                ctx.alt_ctl.set_pos_target(pos[2], vel[2])
                if track.done and sub is GuidedSubmode.TAKEOFF:
                    self.submode = GuidedSubmode.POSITION
            else:
                tp = self._target_pos
                ctx.pos_ctl.set_pos_target((tp[0], tp[1]))
                ctx.alt_ctl.set_pos_target(tp[2])
        roll, pitch = ctx.run_position(dt_s)
        if ctx.landed and sub is GuidedSubmode.TAKEOFF:
            roll = pitch = 0.0  # no lean before lift-off
        yaw = self.advance_yaw(yaw_rate, dt_s)
        thr = ctx.run_altitude(dt_s)
        return Setpoints(roll, pitch, yaw, yaw_rate, thr, spool_up=True)

    @property
    def takeoff_complete(self) -> bool:
        """The takeoff target reached its altitude."""
        return self.submode is not GuidedSubmode.TAKEOFF
