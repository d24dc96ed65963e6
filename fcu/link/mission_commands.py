"""Mission and guided MAV_CMDs: MISSION_START, DO_SET_MISSION_CURRENT, DO_REPOSITION,
DO_CHANGE_SPEED, CONDITION_YAW, NAV_LOITER_UNLIM, DO_PAUSE_CONTINUE.

Each handler validates its parameters (finite, in range) and calls the core; the core's
`CommandResult` values are MAV_RESULT values. As on ArduCopter: MISSION_START with a first or
last item (param1/param2 non-zero) is DENIED, NAV_LOITER_UNLIM as a command switches to LOITER,
DO_REPOSITION needs GUIDED unless its CHANGE_MODE flag (param2 bit 0) is set.
"""

from __future__ import annotations

import math

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from fcu.core.modes.base import CopterMode
from fcu.link.commands import DENIED, Command, CommandProtocol, Result, finite
from fcu.link.gcs import GcsEndpoint, Request

_M = mavlink2
REPOSITION_CHANGE_MODE = 1
RELATIVE_FRAMES = (_M.MAV_FRAME_GLOBAL_RELATIVE_ALT, _M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)
AMSL_FRAMES = (_M.MAV_FRAME_GLOBAL, _M.MAV_FRAME_GLOBAL_INT)


class MissionCommands:
    """Registers the mission command handlers on a CommandProtocol."""

    def __init__(self, gcs: GcsEndpoint, commands: CommandProtocol, autopilot) -> None:
        self.gcs = gcs
        self.ap = autopilot
        table = {
            _M.MAV_CMD_MISSION_START: self.mission_start,
            _M.MAV_CMD_DO_SET_MISSION_CURRENT: self.set_mission_current,
            _M.MAV_CMD_DO_REPOSITION: self.reposition,
            _M.MAV_CMD_DO_CHANGE_SPEED: self.change_speed,
            _M.MAV_CMD_CONDITION_YAW: self.condition_yaw,
            _M.MAV_CMD_NAV_LOITER_UNLIM: self.loiter_unlim,
            _M.MAV_CMD_DO_PAUSE_CONTINUE: self.pause_continue,
        }
        for number, handler in table.items():
            commands.register(number, handler)

    def mission_start(self, c: Command, req: Request) -> Result:
        if not finite(c.p1, c.p2) or c.p1 != 0.0 or c.p2 != 0.0:
            return DENIED  # partial missions are not supported (ArduCopter)
        return int(self.ap.start_mission())

    def set_mission_current(self, c: Command, req: Request) -> Result:
        if not finite(c.p1) or not c.p1.is_integer() or c.p1 < 0:
            return DENIED
        return int(self.ap.set_mission_current(int(c.p1)))

    def reposition(self, c: Command, req: Request) -> Result:
        if not finite(c.p5, c.p6, c.p7):
            return DENIED
        if c.frame in RELATIVE_FRAMES:
            relative = True
        elif c.frame in AMSL_FRAMES:
            relative = False
        else:
            return DENIED
        flags = int(c.p2) if math.isfinite(c.p2) and c.p2 >= 0 else 0
        speed = c.p1 if math.isfinite(c.p1) and c.p1 > 0 else None
        return int(
            self.ap.reposition(
                c.p5,
                c.p6,
                c.p7,
                relative_alt=relative,
                change_mode=bool(flags & REPOSITION_CHANGE_MODE),
                speed_m_s=speed,
            )
        )

    def change_speed(self, c: Command, req: Request) -> Result:
        if not finite(c.p1, c.p2) or not c.p1.is_integer():
            return DENIED
        return int(self.ap.change_speed(int(c.p1), c.p2))

    def condition_yaw(self, c: Command, req: Request) -> Result:
        if not finite(c.p1, c.p2, c.p3, c.p4) or c.p4 not in (0.0, 1.0):
            return DENIED
        return int(self.ap.condition_yaw(c.p1, c.p2, int(c.p3), c.p4 == 1.0))

    def loiter_unlim(self, c: Command, req: Request) -> Result:
        return int(self.ap.set_mode(int(CopterMode.LOITER)))

    def pause_continue(self, c: Command, req: Request) -> Result:
        if not finite(c.p1) or c.p1 not in (0.0, 1.0):
            return DENIED
        return int(self.ap.pause_continue(resume=c.p1 == 1.0))
