"""AUTO: fly the stored mission (ArduCopter mode_auto + AP_Mission's command sequencing).

Sequencing follows AP_Mission: one navigation command runs at a time (TAKEOFF, WAYPOINT,
LOITER_TIME, LOITER_UNLIM, LAND, RETURN_TO_LAUNCH, DELAY); when it completes, the do/condition
commands between it and the next navigation command run in order while the vehicle flies the
next leg (a condition command such as CONDITION_YAW or CONDITION_DELAY holds back the ones after
it until it is met). DO_JUMP is followed while searching for the next navigation command, with a
repeat counter per jump item (-1 = forever). A completed navigation command is reported with
("reached", seq) and the STATUSTEXT "Reached command #N", as ArduPilot sends
MISSION_ITEM_REACHED.

Legs are straight lines at WPNAV_SPEED / _UP / _DN (DO_CHANGE_SPEED overrides them until the
mission restarts) that stop at each waypoint; a waypoint is reached when the leg's target has
arrived and the estimated vehicle position is within WPNAV_RADIUS less a metre of position
uncertainty (`acceptance_radius_m`, 3-D), then its hold time (param1, s) runs.
Heading follows WP_YAW_BEHAVIOR (face the next waypoint) until a CONDITION_YAW; it slews at
ATC_SLEW_YAW. A location of lat = lon = 0 means "here", altitude 0 means "current altitude".
The mission progress lives in this object, so leaving AUTO and coming back resumes the current
command (MIS_RESTART = 0) and MISSION_SET_CURRENT works in any mode.
"""

from __future__ import annotations

import math
from enum import IntEnum

from fcu.core.geometry import Vec3
from fcu.core.mission import RELATIVE_FRAMES, Cmd, MissionItem
from fcu.core.modes.base import CopterMode, FlightMode, Setpoints, make_setpoints
from fcu.core.modes.land import run_landing
from fcu.core.modes.rtl import RtlMode, RtlPhase
from fcu.core.modes.track import LineTrack

YAW_REACHED_RAD = math.radians(2.0)
FACE_WP_MIN_DIST_M = 2.0
MAX_JUMP_SEARCH = 256
POSITION_UNCERTAINTY_M = 1.0


def acceptance_radius_m(wp_radius_m: float) -> float:
    """Estimated distance at which a waypoint counts as reached: WPNAV_RADIUS less a metre of
    position uncertainty (at least half of it), so the true position is inside WPNAV_RADIUS
    when MISSION_ITEM_REACHED goes out (ArduCopter uses the target, not the vehicle)."""
    return max(0.5 * wp_radius_m, wp_radius_m - POSITION_UNCERTAINTY_M)


class MissionState(IntEnum):
    """MISSION_STATE (MISSION_CURRENT.mission_state)."""

    UNKNOWN = 0
    NO_MISSION = 1
    NOT_STARTED = 2
    ACTIVE = 3
    PAUSED = 4
    COMPLETE = 5


# members as module constants: an Enum attribute lookup costs ~0.2 µs on the 400 Hz path
_COMPLETE, _PAUSED, _ACTIVE = MissionState.COMPLETE, MissionState.PAUSED, MissionState.ACTIVE
_LOITER_TURNS = Cmd.NAV_LOITER_TURNS


class AutoMode(FlightMode):
    """Mission execution."""

    number = CopterMode.AUTO
    name = "AUTO"
    requires_position = True
    allows_arming = False
    has_manual_throttle = False
    is_autopilot = True

    def __init__(self, ctx) -> None:
        super().__init__(ctx)
        self._items: tuple[MissionItem, ...] = ()
        self._current_seq = 0  # wire seq of the active navigation command (0 = none yet)
        self._state = MissionState.NO_MISSION
        self._jumps: dict[int, int] = {}
        self._do_queue: list[int] = []
        self._do_started: int | None = None
        self._do_timer_s = 0.0
        self._track: LineTrack | None = None
        self._dest: Vec3 | None = None
        self._phase = ""
        self._timer_s = 0.0
        self._reached = False
        self._yaw_target: float | None = None
        self._yaw_rate = 0.0
        self._rtl: RtlMode | None = None
        self._speed_xy: float | None = None
        self._speed_up: float | None = None
        self._speed_dn: float | None = None
        self.active = False

    # --- mission progress (MISSION_CURRENT): each change bumps `ctx.changes` ---------------------
    @property
    def items(self) -> tuple[MissionItem, ...]:
        """The stored mission commands (seq 1..N)."""
        return self._items

    @items.setter
    def items(self, value: tuple[MissionItem, ...]) -> None:
        self._items = value
        self.ctx.changes += 1

    @property
    def current_seq(self) -> int:
        """Wire seq of the active navigation command (0 = none yet)."""
        return self._current_seq

    @current_seq.setter
    def current_seq(self, value: int) -> None:
        if value != self._current_seq:
            self._current_seq = value
            self.ctx.changes += 1

    @property
    def state(self) -> MissionState:
        """The MISSION_STATE of the plan."""
        return self._state

    @state.setter
    def state(self, value: MissionState) -> None:
        if value is not self._state:
            self._state = value
            self.ctx.changes += 1

    # --- plan management (callable in any mode) ------------------------------------------------
    def load(self, items: tuple[MissionItem, ...]) -> None:
        """A new plan was stored: restart from its first command on the next start."""
        self.items = tuple(items)
        self._jumps.clear()
        self._do_queue = []
        self._do_started = None
        if not self.items:
            self.state = MissionState.NO_MISSION
            self.current_seq = 0
        else:
            self.state = MissionState.NOT_STARTED
            self.current_seq = min(max(self.current_seq, 1), len(self.items))
            if self.active:
                self._start_nav(*self._next_nav(self.current_seq))

    def set_current(self, seq: int) -> bool:
        """MISSION_SET_CURRENT / DO_SET_MISSION_CURRENT: continue from `seq` (1..N)."""
        if not 1 <= seq <= len(self.items):
            return False
        if self.state is MissionState.COMPLETE:
            self.state = MissionState.NOT_STARTED
        self.current_seq = seq
        self._do_queue = []
        self._do_started = None
        if self.active and self.state is not MissionState.NOT_STARTED:
            self._start_nav(*self._next_nav(seq))
        return True

    def restart(self) -> None:
        """Back to the first command, jump counters and speed overrides cleared."""
        self._jumps.clear()
        self._speed_xy = self._speed_up = self._speed_dn = None
        self.current_seq = 1 if self.items else 0
        self.state = MissionState.NOT_STARTED if self.items else MissionState.NO_MISSION

    @property
    def starts_with_takeoff(self) -> bool:
        nav, _ = self._next_nav(1, count_jumps=False)
        return nav is not None and self.items[nav - 1].command == Cmd.NAV_TAKEOFF

    # --- FlightMode ------------------------------------------------------------------------------
    def init(self) -> bool:
        ctx = self.ctx
        if not self.items:
            ctx.emit("text", 4, "Auto: mission is empty")
            return False
        if ctx.armed and ctx.landed and not self._resume_takes_off():
            ctx.emit("text", 2, "Auto: Missing Takeoff Cmd")
            return False
        super().init()
        nav = ctx.nav
        ctx.pos_ctl.reset((nav.pos_ned_m[0], nav.pos_ned_m[1]))
        ctx.alt_ctl.reset(nav.pos_ned_m[2], nav.vel_ned_m_s[2])
        self.active = True
        if ctx.cfg.mis_restart or self.state in (MissionState.COMPLETE, MissionState.NO_MISSION):
            self.restart()
        if self.state is MissionState.NOT_STARTED:
            self._jumps.clear()
        self.state = MissionState.ACTIVE
        self._start_nav(*self._next_nav(max(1, self.current_seq)))
        return True

    def _resume_takes_off(self) -> bool:
        if (
            self.state in (MissionState.COMPLETE, MissionState.NOT_STARTED)
            or self.ctx.cfg.mis_restart
        ):
            return self.starts_with_takeoff
        seq, _ = self._next_nav(max(1, self.current_seq), count_jumps=False)
        return seq is not None and self.items[seq - 1].command == Cmd.NAV_TAKEOFF

    def exit(self) -> None:
        self.active = False
        if self.state is MissionState.PAUSED:
            self.state = MissionState.ACTIVE
        self._rtl = None

    def pause(self) -> bool:
        if self.state is not MissionState.ACTIVE:
            return False
        self.state = MissionState.PAUSED
        if self._track is not None:
            self._track.paused = True
        return True

    def resume(self) -> bool:
        if self.state is not MissionState.PAUSED:
            return self.state is MissionState.ACTIVE
        self.state = MissionState.ACTIVE
        if self._track is not None:
            self._track.paused = False
        return True

    def set_speed(self, kind: int, speed_m_s: float) -> bool:
        if not math.isfinite(speed_m_s):
            return False
        if speed_m_s <= 0.0:
            return True  # -1 / 0: no change (MAVLink), accepted
        if kind in (0, 1):
            self._speed_xy = speed_m_s
        elif kind == 2:
            self._speed_up = speed_m_s
        elif kind == 3:
            self._speed_dn = speed_m_s
        else:
            return False
        if self._track is not None:
            self._track.set_speed_limits(*self._speeds())
        return True

    def set_yaw_target(self, yaw_rad: float, rate_rad_s: float) -> bool:
        if not math.isfinite(yaw_rad) or not math.isfinite(rate_rad_s):
            return False
        self._yaw_target = math.remainder(yaw_rad, 2.0 * math.pi)
        self._yaw_rate = rate_rad_s if rate_rad_s > 0.0 else self.ctx.cfg.yaw_slew_rad_s
        return True

    @property
    def destination_ned_m(self) -> Vec3 | None:
        """Where the current leg goes (for POSITION_TARGET_GLOBAL_INT / NAV_CONTROLLER_OUTPUT)."""
        return self._dest

    # --- sequencing ------------------------------------------------------------------------------
    def _next_nav(self, seq: int, *, count_jumps: bool = True) -> tuple[int | None, list[int]]:
        """First navigation command at or after `seq` following DO_JUMPs, and the do commands
        passed on the way (they run while that command flies)."""
        queue: list[int] = []
        jumps = self._jumps if count_jumps else dict(self._jumps)
        for _ in range(MAX_JUMP_SEARCH):
            if not 1 <= seq <= len(self.items):
                return None, queue
            item = self.items[seq - 1]
            if item.command == Cmd.DO_JUMP:
                repeat = int(item.p2)
                done = jumps.get(seq, 0)
                if repeat < 0 or done < repeat:
                    jumps[seq] = done + 1
                    seq = int(item.p1)
                else:
                    seq += 1
                continue
            if item.is_nav:
                return seq, queue
            queue.append(seq)
            seq += 1
        return None, queue

    def _speeds(self) -> tuple[float, float, float]:
        cfg = self.ctx.cfg
        return (
            self._speed_xy or cfg.wp_speed_m_s,
            self._speed_up or cfg.wp_speed_up_m_s,
            self._speed_dn or cfg.wp_speed_dn_m_s,
        )

    def _complete(self) -> None:
        ctx = self.ctx
        self.state = MissionState.COMPLETE
        self._track = None
        nav = ctx.nav
        self._dest = (ctx.pos_ctl.pos_sp_ne_m[0], ctx.pos_ctl.pos_sp_ne_m[1],
                      ctx.alt_ctl.pos_sp_d_m) if not ctx.landed else nav.pos_ned_m  # fmt: skip
        self._phase = "hold"
        ctx.emit("text", 6, "Mission complete")

    def _start_nav(self, seq: int | None, pending: list[int]) -> None:
        """Start navigation command `seq` (None: no more commands: mission complete) with the
        do commands that precede it."""
        if seq is None:
            self._do_queue = list(pending)
            self._do_started = None
            self._complete()
            return
        self.current_seq = seq
        self._timer_s = 0.0
        self._reached = False
        self._rtl = None
        item = self.items[seq - 1]
        ctx = self.ctx
        here = (ctx.pos_ctl.pos_sp_ne_m[0], ctx.pos_ctl.pos_sp_ne_m[1], ctx.alt_ctl.pos_sp_d_m)
        if ctx.landed:
            n = ctx.nav.pos_ned_m
            here = (n[0], n[1], n[2])
        cmd = item.command
        self._yaw_target = None
        if cmd == Cmd.NAV_TAKEOFF:
            home_d = ctx.home_ned_m[2] if ctx.home_ned_m is not None else here[2]
            alt = max(item.z, 1.0)
            dest_d = home_d - alt if item.frame in RELATIVE_FRAMES else (
                ctx.origin[2] - item.z if ctx.origin is not None else home_d - alt)  # fmt: skip
            dest = (here[0], here[1], min(dest_d, here[2]))
            self._leg(here, dest, vertical=True)
            self._phase = "takeoff"
        elif cmd in (Cmd.NAV_WAYPOINT, Cmd.NAV_SPLINE_WAYPOINT, Cmd.NAV_LOITER_TIME,
                     Cmd.NAV_LOITER_UNLIM, Cmd.NAV_LOITER_TURNS):  # fmt: skip
            dest = self._location(item, here)
            self._leg(here, dest, vertical=False)
            self._face(here, dest)
            self._phase = "loiter_unlim" if cmd == Cmd.NAV_LOITER_UNLIM else "waypoint"
        elif cmd == Cmd.NAV_LAND:
            if item.x != 0.0 or item.y != 0.0:
                dest = self._location(item, here)
                dest = (dest[0], dest[1], here[2])  # fly there at the current altitude
                self._leg(here, dest, vertical=False)
                self._face(here, dest)
                self._phase = "land_approach"
            else:
                self._begin_landing()
        elif cmd == Cmd.NAV_RETURN_TO_LAUNCH:
            self._track = None
            self._rtl = RtlMode(ctx)
            if not self._rtl.init():
                ctx.emit("text", 4, "Auto: RTL needs home, skipping")
                self._rtl = None
                self._nav_done(report=False)
                return  # _nav_done started the next command and its do commands
            self._phase = "rtl"
        elif cmd == Cmd.NAV_DELAY:
            self._leg(here, here, vertical=False)
            self._phase = "delay"
        self._do_queue = pending
        self._do_started = None

    def _location(self, item: MissionItem, here: Vec3) -> Vec3:
        ctx = self.ctx
        lat, lon = item.x, item.y
        relative = item.frame in RELATIVE_FRAMES
        p = ctx.location_to_ned(lat, lon, item.z, relative) if (lat or lon) else None
        if p is None:
            p = (here[0], here[1], here[2])
        d = p[2]
        if item.z == 0.0:
            d = here[2]
        elif not (lat or lon):
            q = ctx.location_to_ned(0.0, 0.0, item.z, relative)
            d = q[2] if q is not None else here[2]
        return (p[0], p[1], d)

    def _leg(self, start: Vec3, dest: Vec3, *, vertical: bool) -> None:
        cfg = self.ctx.cfg
        sxy, sup, sdn = self._speeds()
        self._track = LineTrack(
            start, dest, speed_xy=sxy, speed_up=sup, speed_dn=sdn,
            accel_m_s2=cfg.wp_accel_z_m_s2 if vertical else cfg.wp_accel_m_s2,
            jerk_m_s3=cfg.jerk_z_m_s3 if vertical else cfg.jerk_xy_m_s3,
        )  # fmt: skip
        self._track.paused = self.state is MissionState.PAUSED
        self._dest = dest

    def _face(self, start: Vec3, dest: Vec3) -> None:
        behaviour = self.ctx.cfg.wp_yaw_behavior
        if behaviour == 0:
            return
        if math.hypot(dest[0] - start[0], dest[1] - start[1]) >= FACE_WP_MIN_DIST_M:
            self._yaw_target = math.atan2(dest[1] - start[1], dest[0] - start[0])
            self._yaw_rate = self.ctx.cfg.yaw_slew_rad_s

    def _begin_landing(self) -> None:
        ctx = self.ctx
        nav = ctx.nav
        self._track = None
        self._phase = "land"
        ctx.pos_ctl.vel_ff_ne = (0.0, 0.0)
        self._dest = (ctx.pos_ctl.pos_sp_ne_m[0], ctx.pos_ctl.pos_sp_ne_m[1], nav.pos_ned_m[2])

    def _nav_done(self, *, report: bool = True) -> None:
        ctx = self.ctx
        seq = self.current_seq
        if report:
            ctx.emit("reached", seq)
            ctx.emit("text", 6, f"Reached command #{seq}")
        self._start_nav(*self._next_nav(seq + 1))

    # --- do / condition commands ------------------------------------------------------------------
    def _run_do_commands(self, dt_s: float) -> None:
        while self._do_queue:
            seq = self._do_queue[0]
            item = self.items[seq - 1]
            if self._do_started != seq:
                self._do_started = seq
                self._do_timer_s = 0.0
                self._start_do(item)
            if not self._verify_do(item, dt_s):
                return
            self._do_queue.pop(0)
            self._do_started = None

    def _start_do(self, item: MissionItem) -> None:
        ctx = self.ctx
        cmd = item.command
        if cmd == Cmd.DO_CHANGE_SPEED:
            self.set_speed(int(item.p1), float(item.p2))
        elif cmd == Cmd.DO_SET_HOME:
            if item.p1 == 1.0:
                ctx.emit("home_here")
            else:
                ctx.emit("home", item.x, item.y, item.z)
        elif cmd == Cmd.CONDITION_YAW:
            heading = self.ctx.nav.euler_rad[2]
            angle = math.radians(item.p1)
            # p4 1 = relative to the current heading, p3 -1 = counter-clockwise
            target = heading + (-angle if item.p3 < 0 else angle) if item.p4 == 1.0 else angle
            self.set_yaw_target(target, math.radians(item.p2))
        elif cmd in (Cmd.CONDITION_DELAY,):
            pass
        else:
            ctx.emit("text", 6, f"Auto: command {cmd} not executed")

    def _verify_do(self, item: MissionItem, dt_s: float) -> bool:
        cmd = item.command
        if cmd == Cmd.CONDITION_YAW:
            if self._yaw_target is None:
                return True
            err = math.remainder(self._yaw_target - self.ctx.nav.euler_rad[2], 2.0 * math.pi)
            return abs(err) <= YAW_REACHED_RAD
        if cmd == Cmd.CONDITION_DELAY:
            self._do_timer_s += dt_s
            return self._do_timer_s >= item.p1
        return True

    # --- run -------------------------------------------------------------------------------------
    def run(self, dt_s: float) -> Setpoints:
        ctx = self.ctx
        cfg = ctx.cfg
        if not ctx.armed:
            return self.ground_idle()
        waiting = self.state is _COMPLETE or not ctx.auto_armed
        if ctx.landed and self._phase not in ("takeoff", "land", "rtl") and waiting:
            return self.ground_idle()
        if ctx.landed and self._phase == "takeoff" and not (ctx.auto_armed or cfg.auto_options & 2):
            return self.ground_idle()
        if self.state is not _PAUSED:
            self._run_do_commands(dt_s)
        if self._phase == "rtl" and self._rtl is not None:
            out = self._rtl.run(dt_s)
            rtl = self._rtl
            if (rtl.phase is RtlPhase.LAND and ctx.landed) or (
                rtl.phase is RtlPhase.FINAL_DESCENT and rtl._track.done
            ):
                self._nav_done()
            return out
        if self._phase == "land":
            out = run_landing(self, dt_s, hold_position=ctx.nav.health.horiz_pos_ok)
            if ctx.landed:
                self._nav_done()
                if self.state is _COMPLETE:
                    self._phase = "landed"
            return out
        if self._phase == "landed":
            return self.ground_idle()
        return self._fly(dt_s)

    def _fly(self, dt_s: float) -> Setpoints:
        ctx = self.ctx
        nav = ctx.nav
        track = self._track
        if track is not None:
            sp = (ctx.pos_ctl.pos_sp_ne_m[0], ctx.pos_ctl.pos_sp_ne_m[1], ctx.alt_ctl.pos_sp_d_m)
            pos, vel = track.advance(dt_s, hold=math.dist(nav.pos_ned_m, sp) > 10.0)
            ctx.follow_track(pos, vel, track.accel_ned_m_s2)
        elif self._dest is not None:
            d = self._dest
            ctx.pos_ctl.set_pos_target((d[0], d[1]))
            ctx.alt_ctl.set_pos_target(d[2])
        roll, pitch, thr = ctx.run_position_altitude(dt_s)
        if ctx.landed:
            roll = pitch = 0.0
        if self._yaw_target is not None:
            yaw = self.slew_yaw(self._yaw_target, self._yaw_rate, dt_s)
        else:
            yaw = self.advance_yaw(0.0, dt_s)
        if self.state is _ACTIVE:
            self._verify_nav(dt_s)
        return make_setpoints(roll, pitch, yaw, 0.0, thr, True, None)

    def _arrived(self) -> bool:
        track, dest = self._track, self._dest
        if track is None or dest is None or not track.done:
            return False
        return math.dist(self.ctx.nav.pos_ned_m, dest) <= acceptance_radius_m(
            self.ctx.cfg.wp_radius_m
        )

    def _verify_nav(self, dt_s: float) -> None:
        if self.current_seq < 1 or self.current_seq > len(self.items):
            return
        item = self.items[self.current_seq - 1]
        phase = self._phase
        if phase == "takeoff":
            if self._track is not None and self._track.done and not self.ctx.landed:
                self._nav_done()
        elif phase == "waypoint":
            if not self._reached and self._arrived():
                self._reached = True
            if self._reached:
                self._timer_s += dt_s
                hold = item.p1 if item.command != _LOITER_TURNS else 0.0
                if self._timer_s >= hold:
                    self._nav_done()
        elif phase == "delay":
            self._timer_s += dt_s
            if self._timer_s >= max(0.0, item.p1):
                self._nav_done()
        elif phase == "land_approach" and self._arrived():
            self._begin_landing()
        # loiter_unlim and hold never complete
