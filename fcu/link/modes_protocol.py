"""The standard-modes protocol: AVAILABLE_MODES (435) and CURRENT_MODE (436), ArduCopter style.

ArduPilot 4.5+ answers MAV_CMD_REQUEST_MESSAGE(435, param2 = mode index) with one
AVAILABLE_MODES per request (index 1..number_modes; index 0 = every mode, one message each), and
sends CURRENT_MODE on every mode change and on a stream. The modes listed are the ones this
core implements (`MODE_CLASSES`), in ArduCopter number order, with ArduCopter's names and its
standard-mode mapping (ALT_HOLD -> ALTITUDE_HOLD, LOITER -> POSITION_HOLD, AUTO -> MISSION,
RTL -> SAFE_RECOVERY, LAND -> LAND, the rest NON_STANDARD).
The messages are not in pymavlink's ardupilotmega dialect yet; they are taken from pymavlink's
`all` dialect (same wire format, packed by the link's encoder).
"""

from __future__ import annotations

from pymavlink.dialects.v20 import all as mavlink_all

from fcu.core.modes import MODE_CLASSES, CopterMode
from fcu.core.sensors import SensorFrame
from fcu.link.commands import ACCEPTED, DENIED, Command, Result
from fcu.link.gcs import GcsEndpoint, Request

_A = mavlink_all
MSG_ID_AVAILABLE_MODES = _A.MAVLINK_MSG_ID_AVAILABLE_MODES
MSG_ID_CURRENT_MODE = _A.MAVLINK_MSG_ID_CURRENT_MODE
MSG_ID_AVAILABLE_MODES_MONITOR = _A.MAVLINK_MSG_ID_AVAILABLE_MODES_MONITOR

STANDARD_MODE: dict[CopterMode, int] = {
    CopterMode.ALT_HOLD: _A.MAV_STANDARD_MODE_ALTITUDE_HOLD,
    CopterMode.LOITER: _A.MAV_STANDARD_MODE_POSITION_HOLD,
    CopterMode.POSHOLD: _A.MAV_STANDARD_MODE_POSITION_HOLD,
    CopterMode.AUTO: _A.MAV_STANDARD_MODE_MISSION,
    CopterMode.RTL: _A.MAV_STANDARD_MODE_SAFE_RECOVERY,
    CopterMode.LAND: _A.MAV_STANDARD_MODE_LAND,
}


def available_modes() -> list[CopterMode]:
    """The modes this core can switch to, ArduCopter number order."""
    return sorted(MODE_CLASSES, key=int)


def standard_mode(mode: int) -> int:
    try:
        return STANDARD_MODE.get(CopterMode(mode), _A.MAV_STANDARD_MODE_NON_STANDARD)
    except ValueError:
        return _A.MAV_STANDARD_MODE_NON_STANDARD


def available_modes_message(index: int) -> mavlink_all.MAVLink_available_modes_message:
    """AVAILABLE_MODES for 1-based `index`; ValueError outside 1..number_modes."""
    modes = available_modes()
    if not 1 <= index <= len(modes):
        raise ValueError(f"mode index {index} out of range 1..{len(modes)}")
    mode = modes[index - 1]
    return _A.MAVLink_available_modes_message(
        len(modes), index, standard_mode(int(mode)), int(mode), 0, mode.name.encode("ascii")
    )


def current_mode_message(mode: int) -> mavlink_all.MAVLink_current_mode_message:
    return _A.MAVLink_current_mode_message(standard_mode(mode), int(mode), int(mode))


class ModesProtocol:
    """AVAILABLE_MODES on request, CURRENT_MODE on change (broadcast) and as a stream builder."""

    def __init__(self, gcs: GcsEndpoint, autopilot, vehicle_commands, streams) -> None:
        self.gcs = gcs
        self.autopilot = autopilot
        self._last_mode: int | None = None
        self._seen_mode_object: object = None
        vehicle_commands.request_handlers[MSG_ID_AVAILABLE_MODES] = self._request_available
        streams.builders["CURRENT_MODE"] = self.current_mode
        streams.builders["AVAILABLE_MODES_MONITOR"] = self.monitor
        gcs.on_change(self._on_cycle, autopilot)  # a mode change bumps the core's counter

    def current_mode(self) -> mavlink_all.MAVLink_current_mode_message:
        return current_mode_message(int(self.autopilot.mode.number))

    def monitor(self) -> mavlink_all.MAVLink_available_modes_monitor_message:
        return _A.MAVLink_available_modes_monitor_message(0)  # the set never changes at run time

    def _request_available(self, c: Command, req: Request) -> Result:
        if not c.p2.is_integer():
            return DENIED
        index = int(c.p2)
        count = len(available_modes())
        if index == 0:
            for i in range(1, count + 1):
                self.gcs.reply(req, available_modes_message(i))
            return ACCEPTED
        if not 1 <= index <= count:
            return DENIED
        self.gcs.reply(req, available_modes_message(index))
        return ACCEPTED

    def _on_cycle(self, frame: SensorFrame) -> None:
        mode_object = self.autopilot.mode
        if mode_object is self._seen_mode_object:
            return  # the same mode object as last look: the same mode
        self._seen_mode_object = mode_object
        mode = int(mode_object.number)
        if mode != self._last_mode:
            if self._last_mode is not None:
                self.gcs.broadcast(current_mode_message(mode))
            self._last_mode = mode
