"""GUIDED: takeoff to an altitude, then follow position, velocity, acceleration or attitude targets.

Targets come from the GCS / offboard API (SET_POSITION_TARGET_*, SET_ATTITUDE_TARGET,
MAV_CMD_NAV_TAKEOFF, DO_REPOSITION), as ArduCopter mode_guided takes them:
- position only: a shaped straight leg at WPNAV speeds (a stream of the same target keeps the
  leg; a new target starts from where the old leg's target point is, at its speed);
- position + velocity (+ acceleration): the position target moves with the velocity
  feed-forward each cycle;
- velocity (+ acceleration) and acceleration only: the velocity target slews at WPNAV_ACCEL;
- attitude (quaternion or body rates) with a thrust that is, by default, a climb-rate demand
  (0.5 = hold altitude), or collective thrust when GUID_OPTIONS bit 3 is set.
Every target except a plain position must be refreshed within GUID_TIMEOUT: when the stream
stops the vehicle brakes at WPNAV_ACCEL and holds position (never keeps a lean angle).
"""

from __future__ import annotations

import math
from enum import IntEnum

from fcu.core.geometry import (
    Quat,
    Vec3,
    is_finite_seq,
    quat_integrate,
    quat_normalize,
    quat_to_euler,
)
from fcu.core.modes.base import CopterMode, FlightMode, Setpoints, make_setpoints
from fcu.core.modes.track import LineTrack

MAX_SPEED_M_S = 50.0
MAX_ACCEL_M_S2 = 20.0
SAME_TARGET_M = 0.01


class GuidedSubmode(IntEnum):
    """What the GUIDED target currently is."""

    IDLE = 0
    TAKEOFF = 1
    POSITION = 2
    VELOCITY = 3
    ATTITUDE = 4
    POSVEL = 5
    ACCEL = 6


# members as module constants: an Enum attribute lookup costs ~0.2 µs on the 400 Hz path
_IDLE, _TAKEOFF, _POSITION = GuidedSubmode.IDLE, GuidedSubmode.TAKEOFF, GuidedSubmode.POSITION
_VELOCITY, _ATTITUDE = GuidedSubmode.VELOCITY, GuidedSubmode.ATTITUDE
_POSVEL, _ACCEL = GuidedSubmode.POSVEL, GuidedSubmode.ACCEL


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
        cfg = ctx.cfg
        self.submode = GuidedSubmode.IDLE
        self._track: LineTrack | None = None
        self._target_pos: Vec3 = nav.pos_ned_m
        self._target_vel: Vec3 = (0.0, 0.0, 0.0)
        self._target_accel: Vec3 = (0.0, 0.0, 0.0)
        self._target_yaw: float | None = None
        self._target_yaw_rate = 0.0
        self._target_q: Quat | None = None
        self._body_rates: Vec3 | None = None
        self._target_thrust = 0.0
        self._target_climb: float | None = None
        self._target_time_us = ctx.time_us
        self._holding = True  # a hold target never times out
        self.speed_xy_m_s = cfg.wp_speed_m_s
        self.speed_up_m_s = cfg.wp_speed_up_m_s
        self.speed_dn_m_s = cfg.wp_speed_dn_m_s
        self._yaw_rate_limit = cfg.yaw_slew_rad_s
        ctx.pos_ctl.reset((nav.pos_ned_m[0], nav.pos_ned_m[1]))
        ctx.alt_ctl.reset(nav.pos_ned_m[2], nav.vel_ned_m_s[2])
        if not ctx.landed:
            self.submode = GuidedSubmode.POSITION
        return True

    # --- targets -------------------------------------------------------------------------------
    def _flying(self) -> bool:
        return self.ctx.armed and not self.ctx.landed

    def _set_yaw(self, yaw_rad: float | None, yaw_rate_rad_s: float | None) -> None:
        self._target_yaw = None if yaw_rad is None else math.remainder(yaw_rad, 2.0 * math.pi)
        self._target_yaw_rate = 0.0 if yaw_rate_rad_s is None else float(yaw_rate_rad_s)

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
            start, dest, speed_xy=self.speed_xy_m_s, speed_up=self.speed_up_m_s,
            speed_dn=self.speed_dn_m_s, accel_m_s2=cfg.wp_accel_z_m_s2, jerk_m_s3=cfg.jerk_z_m_s3,
        )  # fmt: skip
        self._target_pos = dest
        ctx.pos_ctl.reset((start[0], start[1]))
        ctx.alt_ctl.reset(start[2])
        self.submode = GuidedSubmode.TAKEOFF
        self._holding = True
        return True

    def set_position_target(
        self, pos_ned_m: Vec3, yaw_rad: float | None = None, yaw_rate_rad_s: float | None = None
    ) -> bool:
        """Fly to a NED position (m from the EKF origin) along a shaped leg at WPNAV speeds."""
        ctx = self.ctx
        if len(pos_ned_m) != 3 or not is_finite_seq(pos_ned_m):
            return False
        if yaw_rad is not None and not math.isfinite(yaw_rad):
            return False
        if yaw_rate_rad_s is not None and not math.isfinite(yaw_rate_rad_s):
            return False
        if not self._flying():
            return False
        dest = (float(pos_ned_m[0]), float(pos_ned_m[1]), float(pos_ned_m[2]))
        self._set_yaw(yaw_rad, yaw_rate_rad_s)
        track = self._track
        if (
            track is not None and self.submode is GuidedSubmode.POSITION
            and math.dist(track.dest, dest) < SAME_TARGET_M
        ):  # fmt: skip
            return True  # the same target streamed again: keep flying the leg
        start = (ctx.pos_ctl.pos_sp_ne_m[0], ctx.pos_ctl.pos_sp_ne_m[1], ctx.alt_ctl.pos_sp_d_m)
        v0 = 0.0
        if track is not None and self.submode is GuidedSubmode.POSITION and not track.done:
            new = LineTrack(start, dest, speed_xy=1.0, speed_up=1.0, speed_dn=1.0, accel_m_s2=1.0)
            d_old, d_new = track.direction, new.direction
            v0 = max(0.0, track.speed_m_s * sum(a * b for a, b in zip(d_old, d_new, strict=True)))
        cfg = ctx.cfg
        self._track = LineTrack(
            start, dest, speed_xy=self.speed_xy_m_s, speed_up=self.speed_up_m_s,
            speed_dn=self.speed_dn_m_s, accel_m_s2=cfg.wp_accel_m_s2, jerk_m_s3=cfg.jerk_xy_m_s3,
            v0_m_s=v0,
        )  # fmt: skip
        self._target_pos = dest
        self.submode = GuidedSubmode.POSITION
        self._holding = True
        return True

    def set_posvel_target(
        self, pos_ned_m: Vec3, vel_ned_m_s: Vec3, accel_ned_m_s2: Vec3 = (0.0, 0.0, 0.0),
        yaw_rad: float | None = None, yaw_rate_rad_s: float | None = None,
    ) -> bool:  # fmt: skip
        """Position that moves with a velocity feed-forward (refresh within GUID_TIMEOUT)."""
        vals = (*pos_ned_m, *vel_ned_m_s, *accel_ned_m_s2)
        if len(vals) != 9 or not is_finite_seq(vals) or not self._flying():
            return False
        if max(abs(v) for v in vel_ned_m_s) > MAX_SPEED_M_S:
            return False
        self._target_pos = tuple(float(v) for v in pos_ned_m)  # type: ignore[assignment]
        self._target_vel = tuple(float(v) for v in vel_ned_m_s)  # type: ignore[assignment]
        self._target_accel = tuple(float(v) for v in accel_ned_m_s2)  # type: ignore[assignment]
        self._set_yaw(yaw_rad, yaw_rate_rad_s)
        self._track = None
        self._target_time_us = self.ctx.time_us
        self.submode = GuidedSubmode.POSVEL
        self._holding = False
        return True

    def set_velocity_target(
        self, vel_ned_m_s: Vec3, yaw_rate_rad_s: float | None = 0.0, *,
        yaw_rad: float | None = None, accel_ned_m_s2: Vec3 | None = None,
    ) -> bool:  # fmt: skip
        """Fly a NED velocity (m/s); must be refreshed within GUID_TIMEOUT."""
        if len(vel_ned_m_s) != 3 or not is_finite_seq(vel_ned_m_s):
            return False
        if yaw_rate_rad_s is not None and not math.isfinite(yaw_rate_rad_s):
            return False
        if yaw_rad is not None and not math.isfinite(yaw_rad):
            return False
        if accel_ned_m_s2 is not None and not is_finite_seq(accel_ned_m_s2):
            return False
        if max(abs(v) for v in vel_ned_m_s) > MAX_SPEED_M_S or not self._flying():
            return False
        self._target_vel = tuple(float(v) for v in vel_ned_m_s)  # type: ignore[assignment]
        self._set_yaw(yaw_rad, yaw_rate_rad_s)
        self._target_time_us = self.ctx.time_us
        self.submode = GuidedSubmode.VELOCITY
        self._holding = False
        return True

    def set_accel_target(
        self, accel_ned_m_s2: Vec3, yaw_rad: float | None = None,
        yaw_rate_rad_s: float | None = None,
    ) -> bool:  # fmt: skip
        """Accelerate (NED m/s²); the velocity target integrates it, capped at WPNAV_SPEED."""
        if len(accel_ned_m_s2) != 3 or not is_finite_seq(accel_ned_m_s2) or not self._flying():
            return False
        if max(abs(a) for a in accel_ned_m_s2) > MAX_ACCEL_M_S2:
            return False
        if self.submode is not GuidedSubmode.ACCEL:
            v = self.ctx.nav.vel_ned_m_s
            self._target_vel = (v[0], v[1], v[2])
        self._target_accel = tuple(float(a) for a in accel_ned_m_s2)  # type: ignore[assignment]
        self._set_yaw(yaw_rad, yaw_rate_rad_s)
        self._target_time_us = self.ctx.time_us
        self.submode = GuidedSubmode.ACCEL
        self._holding = False
        return True

    def set_attitude_target(
        self, q_wxyz: Quat | None, thrust: float, yaw_rate_rad_s: float = 0.0, *,
        body_rates_frd_rad_s: Vec3 | None = None, thrust_is_climb_rate: bool = False,
    ) -> bool:  # fmt: skip
        """Hold an attitude (or fly body rates when `q_wxyz` is None) with a thrust 0..1.

        With `thrust_is_climb_rate` (ArduCopter's default reading of SET_ATTITUDE_TARGET) 0.5
        holds altitude, 1 climbs at WPNAV_SPEED_UP, 0 descends at WPNAV_SPEED_DN.
        Must be refreshed within GUID_TIMEOUT.
        """
        ctx = self.ctx
        if not isinstance(thrust, int | float) or not math.isfinite(thrust):
            return False
        if not 0.0 <= thrust <= 1.0 or not ctx.armed or not math.isfinite(yaw_rate_rad_s):
            return False
        if q_wxyz is None and body_rates_frd_rad_s is None:
            return False
        if q_wxyz is not None and (len(q_wxyz) != 4 or not is_finite_seq(q_wxyz)):
            return False
        if body_rates_frd_rad_s is not None and (
            len(body_rates_frd_rad_s) != 3 or not is_finite_seq(body_rates_frd_rad_s)
        ):
            return False
        if q_wxyz is not None:
            self._target_q = quat_normalize(tuple(q_wxyz))  # type: ignore[arg-type]
            self._body_rates = None
        else:
            if self.submode is not GuidedSubmode.ATTITUDE or self._target_q is None:
                self._target_q = ctx.nav.q_wxyz
            self._body_rates = tuple(body_rates_frd_rad_s)  # type: ignore[assignment]
        if thrust_is_climb_rate:
            cfg = ctx.cfg
            if thrust >= 0.5:
                self._target_climb = (thrust - 0.5) * 2.0 * cfg.wp_speed_up_m_s
            else:
                self._target_climb = (thrust - 0.5) * 2.0 * cfg.wp_speed_dn_m_s
        else:
            self._target_climb = None
        self._target_thrust = float(thrust)
        self._target_yaw_rate = float(yaw_rate_rad_s)
        self._target_time_us = ctx.time_us
        if self.submode is not GuidedSubmode.ATTITUDE:
            nav = ctx.nav
            ctx.alt_ctl.reset(nav.pos_ned_m[2], nav.vel_ned_m_s[2])
        self.submode = GuidedSubmode.ATTITUDE
        self._holding = False
        return True

    # --- GCS capabilities ---------------------------------------------------------------------
    def set_speed(self, kind: int, speed_m_s: float) -> bool:
        if not math.isfinite(speed_m_s) or speed_m_s <= 0.0:
            return False
        if kind in (0, 1):
            self.speed_xy_m_s = speed_m_s
        elif kind == 2:
            self.speed_up_m_s = speed_m_s
        elif kind == 3:
            self.speed_dn_m_s = speed_m_s
        else:
            return False
        if self._track is not None:
            self._track.set_speed_limits(self.speed_xy_m_s, self.speed_up_m_s, self.speed_dn_m_s)
        return True

    def set_yaw_target(self, yaw_rad: float, rate_rad_s: float) -> bool:
        if not math.isfinite(yaw_rad) or not math.isfinite(rate_rad_s):
            return False
        self._target_yaw = math.remainder(yaw_rad, 2.0 * math.pi)
        self._target_yaw_rate = 0.0
        self._yaw_rate_limit = rate_rad_s if rate_rad_s > 0.0 else self.ctx.cfg.yaw_slew_rad_s
        return True

    def pause(self) -> bool:
        if self.submode is GuidedSubmode.POSITION and self._track is not None:
            self._track.paused = True
            return True
        if self.submode in (GuidedSubmode.VELOCITY, GuidedSubmode.POSVEL, GuidedSubmode.ACCEL):
            self._brake_and_hold()
            return True
        return self.submode is GuidedSubmode.POSITION

    def resume(self) -> bool:
        if self._track is not None:
            self._track.paused = False
        return True

    @property
    def target_report(self) -> tuple[str, Vec3 | None, Vec3 | None, float | None]:
        """(kind, position NED, velocity NED, yaw) of the current target, for telemetry."""
        sub = self.submode
        if sub in (GuidedSubmode.POSITION, GuidedSubmode.TAKEOFF):
            return "position", self._target_pos, None, self._target_yaw
        if sub is GuidedSubmode.POSVEL:
            return "posvel", self._target_pos, self._target_vel, self._target_yaw
        if sub in (GuidedSubmode.VELOCITY, GuidedSubmode.ACCEL):
            return "velocity", None, self._target_vel, self._target_yaw
        return "none", None, None, None

    # --- run -----------------------------------------------------------------------------------
    def _timed_out(self) -> bool:
        return (self.ctx.time_us - self._target_time_us) * 1e-6 > self.ctx.cfg.guided_timeout_s

    def _brake_and_hold(self) -> None:
        """Stream lost (or pause): slew the velocity target to zero, then hold where it stops."""
        ctx = self.ctx
        nav = ctx.nav
        if self.submode is GuidedSubmode.ATTITUDE:
            ctx.pos_ctl.reset((nav.pos_ned_m[0], nav.pos_ned_m[1]))
            ctx.pos_ctl.vel_ff_ne = (nav.vel_ned_m_s[0], nav.vel_ned_m_s[1])
            ctx.alt_ctl.reset(nav.pos_ned_m[2], nav.vel_ned_m_s[2])
        self._track = None
        self._target_vel = (0.0, 0.0, 0.0)
        self._target_accel = (0.0, 0.0, 0.0)
        self._target_yaw_rate = 0.0
        self._target_yaw = None
        self.submode = GuidedSubmode.VELOCITY
        self._holding = True

    def _yaw(self, dt_s: float) -> tuple[float, float]:
        if self._target_yaw is not None:
            return self.slew_yaw(self._target_yaw, self._yaw_rate_limit, dt_s), 0.0
        rate = self._target_yaw_rate
        return self.advance_yaw(rate, dt_s), rate

    def run(self, dt_s: float) -> Setpoints:
        ctx = self.ctx
        cfg = ctx.cfg
        sub = self.submode
        climbing_attitude = sub is _ATTITUDE and (
            self._target_climb is None or self._target_climb > 0.0
        )
        if not ctx.armed or (ctx.landed and sub is not _TAKEOFF and not climbing_attitude):
            if sub is not _ATTITUDE:
                self.submode = _IDLE
            return self.ground_idle()
        if not self._holding and self._timed_out():
            self._brake_and_hold()
            sub = self.submode
        if sub is _ATTITUDE:
            return self._run_attitude(dt_s)
        if sub is _ACCEL:
            a = self._target_accel
            v = self._target_vel
            v = (v[0] + a[0] * dt_s, v[1] + a[1] * dt_s, v[2] + a[2] * dt_s)
            sp = math.hypot(v[0], v[1])
            if sp > self.speed_xy_m_s:
                v = (v[0] * self.speed_xy_m_s / sp, v[1] * self.speed_xy_m_s / sp, v[2])
            self._target_vel = v
        if sub is _VELOCITY or sub is _ACCEL:
            v = self._target_vel
            ctx.pos_ctl.set_vel_target((v[0], v[1]), dt_s, cfg.wp_accel_m_s2)
            ctx.alt_ctl.set_climb_rate(-v[2], dt_s)
        elif sub is _POSVEL:
            p, v, a = self._target_pos, self._target_vel, self._target_accel
            p = (p[0] + v[0] * dt_s, p[1] + v[1] * dt_s, p[2] + v[2] * dt_s)
            self._target_pos = p
            ctx.pos_ctl.set_pos_target((p[0], p[1]), (v[0], v[1]))
            ctx.pos_ctl.accel_ff_ne = (a[0], a[1])
            ctx.alt_ctl.set_pos_target(p[2], v[2])
        else:
            track = self._track
            if track is not None:
                rest = track.rest
                if rest is not None:  # at the destination: what `advance` would return
                    ctx.follow_track(*rest)
                else:
                    nav = ctx.nav
                    lag = math.dist(nav.pos_ned_m, (ctx.pos_ctl.pos_sp_ne_m[0],
                                                    ctx.pos_ctl.pos_sp_ne_m[1],
                                                    ctx.alt_ctl.pos_sp_d_m))  # fmt: skip
                    pos, vel = track.advance(dt_s, hold=lag > 10.0)
                    ctx.follow_track(pos, vel, track.accel_ned_m_s2)
                if sub is _TAKEOFF and track.done:
                    self.submode = _POSITION
            else:
                tp = self._target_pos
                ctx.pos_ctl.set_pos_target((tp[0], tp[1]))
                ctx.alt_ctl.set_pos_target(tp[2])
        roll, pitch, thr = ctx.run_position_altitude(dt_s)
        if ctx.landed and sub is _TAKEOFF:
            roll = pitch = 0.0  # no lean before lift-off
        yaw, yaw_rate = self._yaw(dt_s)
        return make_setpoints(roll, pitch, yaw, yaw_rate, thr, True, None)

    def _run_attitude(self, dt_s: float) -> Setpoints:
        ctx = self.ctx
        q = self._target_q
        assert q is not None
        if self._body_rates is not None:
            q = quat_integrate(q, *self._body_rates, dt_s)
            self._target_q = q
        r, p, y = quat_to_euler(q)
        if self._target_climb is not None:
            ctx.alt_ctl.set_climb_rate(self._target_climb, dt_s)
            thr = ctx.run_altitude(dt_s)
        else:
            thr = self._target_thrust
            nav = ctx.nav
            ctx.alt_ctl.relax(nav.pos_ned_m[2])
        nav = ctx.nav
        ctx.pos_ctl.reset((nav.pos_ned_m[0], nav.pos_ned_m[1]))
        self.yaw_sp_rad = y
        return make_setpoints(r, p, y, self._target_yaw_rate, thr, True, q)

    @property
    def takeoff_complete(self) -> bool:
        """The takeoff target reached its altitude."""
        return self.submode is not GuidedSubmode.TAKEOFF
