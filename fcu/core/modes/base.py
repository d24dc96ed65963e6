"""Flight mode interface, the shared context modes read, and the setpoints they return.

Like ArduCopter's `Mode`: each mode has init / run / exit and capability flags, and drives the
shared position/altitude controllers itself; the Autopilot then runs attitude -> rate -> mixer.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import IntEnum

from fcu.core.commands import PilotInput
from fcu.core.config import FcuConfig
from fcu.core.control.altitude import AltitudeController
from fcu.core.control.position import PositionController
from fcu.core.control.position_stage import run_position_altitude
from fcu.core.estimator.navstate import NavState
from fcu.core.frozen_build import positional_builder
from fcu.core.geometry import Quat, Vec3


class CopterMode(IntEnum):
    """ArduCopter custom_mode numbers: on the wire, never renumber."""

    STABILIZE = 0
    ACRO = 1
    ALT_HOLD = 2
    AUTO = 3
    GUIDED = 4
    LOITER = 5
    RTL = 6
    CIRCLE = 7
    LAND = 9
    DRIFT = 11
    SPORT = 13
    FLIP = 14
    AUTOTUNE = 15
    POSHOLD = 16
    BRAKE = 17
    THROW = 18
    AVOID_ADSB = 19
    GUIDED_NOGPS = 20
    SMART_RTL = 21


@dataclass(slots=True)
class Setpoints:
    """What a mode asks of the attitude loop and the motors this cycle.

    Angles in rad (NED/FRD Euler, yaw = heading target), yaw_rate_rad_s an earth-frame
    feed-forward, throttle the collective thrust fraction 0..1. `q_sp` overrides the Euler
    angles when set (GUIDED attitude targets). `spool_up` False = motors at ground idle.
    """

    roll_rad: float = 0.0
    pitch_rad: float = 0.0
    yaw_rad: float = 0.0
    yaw_rate_rad_s: float = 0.0
    throttle: float = 0.0
    spool_up: bool = True
    q_sp: Quat | None = None


#: `Setpoints(...)` with every field given positionally, for the modes' 400 Hz return (no
#: dataclass __init__; see frozen_build): roll, pitch, yaw, yaw_rate, throttle, spool_up, q_sp.
make_setpoints = positional_builder(Setpoints)


@dataclass(slots=True)
class ModeContext:
    """Shared, mutable state that the Autopilot refreshes before each `run`."""

    cfg: FcuConfig
    pos_ctl: PositionController
    alt_ctl: AltitudeController
    nav: NavState
    pilot: PilotInput = field(default_factory=PilotInput)
    time_us: int = 0
    armed: bool = False
    landed: bool = True
    home_ned_m: Vec3 | None = None
    tilt_cos: float = 1.0
    limit_lower: bool = False
    limit_upper: bool = False
    disarm_requested: str | None = None
    mode_change_request: int | None = None
    origin: tuple[float, float, float] | None = None  # EKF origin lat, lon (deg), alt AMSL (m)
    auto_armed: bool = False  # AUTO may leave the ground (MISSION_START, throttle raised)
    rally_ned_m: tuple[Vec3, ...] = ()
    #: Requests from modes to the Autopilot, drained after each run: ("text", severity, text),
    #: ("reached", seq), ("home", lat, lon, alt) / ("home_here",).
    events: list[tuple] = field(default_factory=list)
    #: Bumped whenever the arming state, the mode, the STATUSTEXT queue, the reached-item queue
    #: or the mission progress changes (`Autopilot.changes`): per-cycle GCS pollers return at
    #: once while it stays the same.
    changes: int = 0

    def emit(self, *event) -> None:
        """Queue an event for the Autopilot (see `events`)."""
        self.events.append(event)

    def location_to_ned(self, lat_deg: float, lon_deg: float, alt_m: float,
                        relative: bool) -> Vec3 | None:  # fmt: skip
        """A global location as NED metres from the origin (alt above home when `relative`)."""
        if self.origin is None:
            return None
        from fcu.core.estimator.geodesy import lla_to_ne_m

        lat0, lon0, alt0 = self.origin
        n, e = lla_to_ne_m(lat_deg, lon_deg, lat0, lon0)
        if relative:
            home_d = self.home_ned_m[2] if self.home_ned_m is not None else 0.0
            return (n, e, home_d - alt_m)
        return (n, e, alt0 - alt_m)

    def request_disarm(self, reason: str) -> None:
        """Ask the Autopilot to disarm after this cycle (LAND/RTL touchdown)."""
        self.disarm_requested = reason

    @property
    def height_above_home_m(self) -> float:
        """Height above home (m), or above the EKF origin when home is unset."""
        home_d = self.home_ned_m[2] if self.home_ned_m is not None else 0.0
        return home_d - self.nav.pos_ned_m[2]

    def follow_track(self, pos_ned_m: Vec3, vel_ned_m_s: Vec3, accel_ned_m_s2: Vec3) -> None:
        """Targets from a moving track point: position, velocity and acceleration feed-forward
        (what `set_pos_target` on both controllers and then the accel feed-forwards would set;
        assigned directly: this runs every cycle of a GUIDED go-to, an AUTO leg or RTL)."""
        pos_ctl, alt_ctl = self.pos_ctl, self.alt_ctl
        pos_ctl.pos_sp_ne_m = (pos_ned_m[0], pos_ned_m[1])
        pos_ctl.vel_ff_ne = (vel_ned_m_s[0], vel_ned_m_s[1])
        pos_ctl.accel_ff_ne = (accel_ned_m_s2[0], accel_ned_m_s2[1])
        alt_ctl.pos_sp_d_m = pos_ned_m[2]
        alt_ctl.vel_ff_d = vel_ned_m_s[2]
        alt_ctl.accel_ff_d = accel_ned_m_s2[2]

    def run_altitude(self, dt_s: float) -> float:
        """Run the z controller on the current estimate; returns collective throttle."""
        nav = self.nav
        return self.alt_ctl.update(
            nav.pos_ned_m[2], nav.vel_ned_m_s[2], nav.accel_ned_m_s2[2], self.tilt_cos, dt_s,
            limit_lower=self.limit_lower, limit_upper=self.limit_upper,
        )  # fmt: skip

    def run_position_altitude(self, dt_s: float) -> tuple[float, float, float]:
        """Run the xy then the z controller in one kernel call (position_stage); returns
        (roll, pitch) setpoints in rad and the collective throttle, as `run_position` followed
        by `run_altitude` would."""
        nav = self.nav
        return run_position_altitude(
            self.pos_ctl, self.alt_ctl, nav.pos_ned_m, nav.vel_ned_m_s, nav.accel_ned_m_s2,
            nav.euler_rad[2], self.tilt_cos, dt_s, self.limit_lower, self.limit_upper,
        )  # fmt: skip

    def run_position(self, dt_s: float) -> tuple[float, float]:
        """Run the xy controller; returns (roll, pitch) setpoints in rad."""
        nav = self.nav
        return self.pos_ctl.update(
            (nav.pos_ned_m[0], nav.pos_ned_m[1]), (nav.vel_ned_m_s[0], nav.vel_ned_m_s[1]),
            nav.euler_rad[2], dt_s, saturated=self.limit_upper,
        )  # fmt: skip


class FlightMode:
    """Base class: override `init`, `run`, `exit` and the capability flags."""

    number: CopterMode = CopterMode.STABILIZE
    name: str = "STABILIZE"
    requires_position: bool = False
    allows_arming: bool = True
    has_manual_throttle: bool = False
    is_autopilot: bool = False

    def __init__(self, ctx: ModeContext) -> None:
        self.ctx = ctx
        self.yaw_sp_rad = 0.0

    def init(self) -> bool:
        """Enter the mode; return False to refuse (the previous mode stays)."""
        self.yaw_sp_rad = self.ctx.nav.euler_rad[2]
        return True

    def run(self, dt_s: float) -> Setpoints:
        """One control cycle."""
        raise NotImplementedError

    def exit(self) -> None:
        """Leave the mode."""

    # --- optional capabilities (GCS commands); False = not supported in this mode ---------------
    def pause(self) -> bool:
        """DO_PAUSE_CONTINUE 0: stop smoothly and hold."""
        return False

    def resume(self) -> bool:
        """DO_PAUSE_CONTINUE 1: continue what was paused."""
        return False

    def set_speed(self, kind: int, speed_m_s: float) -> bool:
        """DO_CHANGE_SPEED: kind 0/1 horizontal, 2 climb, 3 descent (m/s)."""
        return False

    def set_yaw_target(self, yaw_rad: float, rate_rad_s: float) -> bool:
        """CONDITION_YAW: turn to an absolute heading at a rate (0 = default slew)."""
        return False

    def slew_yaw(self, target_rad: float, rate_rad_s: float, dt_s: float) -> float:
        """Move the heading target toward `target_rad` at most `rate_rad_s`; returns it."""
        err = math.remainder(target_rad - self.yaw_sp_rad, 2.0 * math.pi)
        step = rate_rad_s * dt_s
        if abs(err) <= step:
            self.yaw_sp_rad = math.remainder(target_rad, 2.0 * math.pi)
        else:
            self.yaw_sp_rad = math.remainder(self.yaw_sp_rad + math.copysign(step, err),
                                             2.0 * math.pi)  # fmt: skip
        return self.yaw_sp_rad

    # --- shared helpers (ArduCopter Mode:: helpers) ---------------------------------------------
    def pilot_lean_angles(self) -> tuple[float, float]:
        """Roll/pitch targets (rad) from the sticks, limited to ANGLE_MAX in total."""
        p = self.ctx.pilot
        amax = self.ctx.cfg.angle_max_rad
        roll, pitch = p.roll * amax, p.pitch * amax
        total = math.hypot(roll, pitch)
        if total > amax:
            roll, pitch = roll * amax / total, pitch * amax / total
        return roll, pitch

    def pilot_yaw_rate(self) -> float:
        """Earth-frame yaw rate (rad/s) from the yaw stick with a 5 % dead zone."""
        y = self.ctx.pilot.yaw
        if abs(y) < 0.05:
            return 0.0
        return y * self.ctx.cfg.pilot_yaw_rate_rad_s

    def pilot_climb_rate(self) -> float:
        """Climb rate (m/s, up +) from the throttle stick with the THR_DZ dead band at mid."""
        cfg = self.ctx.cfg
        thr = self.ctx.pilot.throttle
        dz = cfg.throttle_deadzone
        lo, hi = 0.5 - dz, 0.5 + dz
        if thr < lo:
            return -cfg.pilot_speed_dn_m_s * (lo - thr) / max(lo, 1e-6)
        if thr > hi:
            return cfg.pilot_speed_up_m_s * (thr - hi) / max(1.0 - hi, 1e-6)
        return 0.0

    def advance_yaw(self, yaw_rate: float, dt_s: float) -> float:
        """Integrate the heading target; resets to the current heading while landed."""
        if self.ctx.landed and not self.ctx.armed:
            self.yaw_sp_rad = self.ctx.nav.euler_rad[2]
        else:
            self.yaw_sp_rad = math.remainder(self.yaw_sp_rad + yaw_rate * dt_s, 2.0 * math.pi)
        return self.yaw_sp_rad

    def ground_idle(self) -> Setpoints:
        """Landed with motors idling: controllers relaxed, level, heading = current."""
        ctx = self.ctx
        nav = ctx.nav
        self.yaw_sp_rad = nav.euler_rad[2]
        ctx.alt_ctl.relax(nav.pos_ned_m[2])
        ctx.pos_ctl.reset((nav.pos_ned_m[0], nav.pos_ned_m[1]))
        return make_setpoints(0.0, 0.0, self.yaw_sp_rad, 0.0, 0.0, False, None)
