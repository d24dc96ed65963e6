"""The MAV_CMDs a copter answers: arming, modes, takeoff/land/RTL, home, streams, requests.

Each handler validates the parameters it uses (finite, in range) and calls the core; the core's
`CommandResult` values are MAV_RESULT values, so they go into COMMAND_ACK unchanged.

MAV_CMD_REQUEST_MESSAGE answers from the stream builders, or from `request_handlers` (message id
-> handler) for messages that take arguments (AVAILABLE_MODES' index) or are not streamed
(PROTOCOL_VERSION). A request for AUTOPILOT_VERSION (either command) also calls
`on_autopilot_version` hooks — the banner is re-sent then, as ArduPilot does for a new GCS.
"""

from __future__ import annotations

import math
from collections.abc import Callable

from pymavlink.dialects.v20 import all as mavlink_all
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from fcu.link.commands import (
    ACCEPTED,
    DENIED,
    FAILED,
    FORCE_ARM_MAGIC,
    FORCE_DISARM_MAGIC,
    UNSUPPORTED,
    Command,
    CommandProtocol,
    Result,
    finite,
)
from fcu.link.gcs import GcsEndpoint, Request
from fcu.link.protocol_version import (
    MSG_ID_PROTOCOL_VERSION,
    MAVLink_protocol_version_message,
    protocol_version_message,
)
from fcu.link.streams import StreamsProtocol, as_messages, default_interval_us
from fcu.link.telemetry import TelemetrySource

_M = mavlink2
RequestHandler = Callable[[Command, Request], Result]
#: Requestable but never streamed (SET_MESSAGE_INTERVAL refuses them).
NOT_STREAMED = frozenset({"AUTOPILOT_VERSION", "PROTOCOL_VERSION", "AVAILABLE_MODES"})


def message_name(msg_id: float) -> str | None:
    """MAVLink message name for an id (ardupilotmega, then the `all` dialect, then ours)."""
    if not math.isfinite(msg_id) or not msg_id.is_integer():
        return None
    mid = int(msg_id)
    cls = _M.mavlink_map.get(mid) or mavlink_all.mavlink_map.get(mid)
    if cls is None and mid == MSG_ID_PROTOCOL_VERSION:
        cls = MAVLink_protocol_version_message
    return None if cls is None else cls.msgname


class VehicleCommands:
    """Registers the vehicle's command handlers on a CommandProtocol."""

    def __init__(
        self,
        gcs: GcsEndpoint,
        commands: CommandProtocol,
        autopilot,
        telemetry: TelemetrySource,
        streams: StreamsProtocol,
    ) -> None:
        self.gcs = gcs
        self.ap = autopilot
        self.telemetry = telemetry
        self.streams = streams
        table = {
            _M.MAV_CMD_COMPONENT_ARM_DISARM: self.arm_disarm,
            _M.MAV_CMD_DO_SET_MODE: self.do_set_mode,
            _M.MAV_CMD_NAV_TAKEOFF: self.takeoff,
            _M.MAV_CMD_NAV_LAND: self.land,
            _M.MAV_CMD_NAV_RETURN_TO_LAUNCH: self.rtl,
            _M.MAV_CMD_DO_SET_HOME: self.set_home,
            _M.MAV_CMD_SET_MESSAGE_INTERVAL: self.set_message_interval,
            _M.MAV_CMD_GET_MESSAGE_INTERVAL: self.get_message_interval,
            _M.MAV_CMD_REQUEST_MESSAGE: self.request_message,
            _M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: self.request_capabilities,
            _M.MAV_CMD_REQUEST_PROTOCOL_VERSION: self.request_protocol_version,
            _M.MAV_CMD_GET_HOME_POSITION: self.get_home_position,
        }
        self.request_handlers: dict[int, RequestHandler] = {
            MSG_ID_PROTOCOL_VERSION: self.request_protocol_version,
        }
        self.on_autopilot_version: list[Callable[[Request], None]] = []
        for number, handler in table.items():
            commands.register(number, handler)
        gcs.on("SET_MODE", self._on_set_mode_message)

    # -- arming ------------------------------------------------------------------------------
    def arm_disarm(self, c: Command, req: Request) -> Result:
        if not finite(c.p1, c.p2):
            return DENIED
        if c.p1 == 1.0:
            return int(self.ap.arm(force=int(c.p2) == FORCE_ARM_MAGIC))
        if c.p1 == 0.0:
            return int(self.ap.disarm(force=int(c.p2) == FORCE_DISARM_MAGIC))
        return DENIED

    # -- modes -------------------------------------------------------------------------------
    def do_set_mode(self, c: Command, req: Request) -> Result:
        if not finite(c.p1, c.p2):
            return DENIED
        if not int(c.p1) & _M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return DENIED  # ArduCopter only understands custom modes
        if not c.p2.is_integer():
            return DENIED
        return int(self.ap.set_mode(int(c.p2)))

    def _on_set_mode_message(self, req: Request) -> None:
        m = req.msg
        if m.target_system != self.gcs.sysid:
            return
        # ArduPilot answers SET_MODE with a COMMAND_ACK for MAV_CMD_DO_SET_MODE
        result = (
            int(self.ap.set_mode(int(m.custom_mode)))
            if m.base_mode & _M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
            else DENIED
        )
        self.gcs.reply(
            req,
            _M.MAVLink_command_ack_message(
                _M.MAV_CMD_DO_SET_MODE, result, 0, 0, req.src_system, req.src_component
            ),
        )

    # -- flight ------------------------------------------------------------------------------
    def takeoff(self, c: Command, req: Request) -> Result:
        alt = c.p7
        if not math.isfinite(alt):
            return DENIED
        if c.is_int and c.frame not in (
            _M.MAV_FRAME_GLOBAL_RELATIVE_ALT,
            _M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
        ):
            return DENIED
        return int(self.ap.takeoff(float(alt)))

    def land(self, c: Command, req: Request) -> Result:
        return int(self.ap.land())

    def rtl(self, c: Command, req: Request) -> Result:
        return int(self.ap.return_to_launch())

    def set_home(self, c: Command, req: Request) -> Result:
        if not math.isfinite(c.p1):
            return DENIED
        if c.p1 == 1.0:
            n = self.ap.status.nav
            if not n.origin_set:
                return FAILED
            return int(self.ap.set_home(n.lat_deg, n.lon_deg, n.alt_amsl_m))
        if not finite(c.p5, c.p6, c.p7):
            return DENIED
        if c.p5 == 0.0 and c.p6 == 0.0:
            return DENIED  # ArduPilot refuses a null island home
        return int(self.ap.set_home(float(c.p5), float(c.p6), float(c.p7)))

    # -- streams and requests ------------------------------------------------------------------
    _message_name = staticmethod(message_name)

    def set_message_interval(self, c: Command, req: Request) -> Result:
        name = self._message_name(c.p1)
        if name is None or not math.isfinite(c.p2) or not -1 <= c.p2 <= 2**31 - 1:
            return DENIED
        if name not in self.streams.builders or name in NOT_STREAMED:
            return UNSUPPORTED
        interval = int(c.p2)
        if interval == 0:
            interval = default_interval_us(name)  # "default rate": the message's group rate
        self.streams.streams_of(req.link).set_interval_us(name, interval)
        return ACCEPTED

    def get_message_interval(self, c: Command, req: Request) -> Result:
        name = self._message_name(c.p1)
        if name is None:
            return DENIED
        if name not in self.streams.builders or name in NOT_STREAMED:
            interval = 0  # MESSAGE_INTERVAL: 0 = not available
        else:
            interval = self.streams.streams_of(req.link).interval_us.get(name, -1)
        self.gcs.reply(req, _M.MAVLink_message_interval_message(int(c.p1), interval))
        return ACCEPTED

    def request_message(self, c: Command, req: Request) -> Result:
        name = self._message_name(c.p1)
        if name is None:
            return DENIED
        special = self.request_handlers.get(int(c.p1))
        if special is not None:
            return special(c, req)
        builder = self.streams.builders.get(name)
        if builder is None:
            return UNSUPPORTED
        msgs = as_messages(builder())
        if not msgs:
            return FAILED  # e.g. HOME_POSITION before home is set
        for msg in msgs:
            self.gcs.reply(req, msg)
        if name == "AUTOPILOT_VERSION":
            for hook in self.on_autopilot_version:
                hook(req)
        return ACCEPTED

    def request_capabilities(self, c: Command, req: Request) -> Result:
        if c.p1 != 1.0:
            return ACCEPTED
        self.gcs.reply(req, self.telemetry.autopilot_version())
        for hook in self.on_autopilot_version:
            hook(req)
        return ACCEPTED

    def get_home_position(self, c: Command, req: Request) -> Result:
        """MAV_CMD_GET_HOME_POSITION (deprecated, still sent by MAVProxy): HOME_POSITION."""
        msg = self.streams.builders["HOME_POSITION"]()
        if msg is None:
            return FAILED  # no home yet
        self.gcs.reply(req, msg)
        return ACCEPTED

    def request_protocol_version(self, c: Command, req: Request) -> Result:
        self.gcs.reply(req, protocol_version_message())
        return ACCEPTED
