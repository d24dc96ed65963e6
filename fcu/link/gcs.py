"""The GCS side of the fcu: every ground link, routing of incoming messages to protocol handlers.

One `GcsEndpoint` owns all GCS links (UDP outs, the TCP server). Incoming frames are filtered the
way ArduPilot filters them (a message addressed to another system or component is ignored) and
handed to the handler registered for its type; each protocol (heartbeat, streams, commands,
parameters, ...) is its own module that registers handlers here. Handlers turn messages into
typed calls on the control core and reply through `reply()` (the asking peer only) or
`broadcast()` (every link, e.g. PARAM_VALUE after a set, STATUSTEXT).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from fcu.core.sensors import SensorFrame
from fcu.link.transports import Link, Peer, Received

Handler = Callable[["Request"], None]
COMP_ID_AUTOPILOT = mavlink2.MAV_COMP_ID_AUTOPILOT1


@dataclass(frozen=True, slots=True)
class Request:
    """One incoming message with where it came from, so a handler can answer the asker."""

    msg: mavlink2.MAVLink_message
    link: Link
    peer: Peer
    raw: bytes

    @property
    def src_system(self) -> int:
        return self.msg.get_srcSystem()

    @property
    def src_component(self) -> int:
        return self.msg.get_srcComponent()


class GcsEndpoint:
    """All GCS links of one vehicle plus the handler table. No protocol logic of its own."""

    def __init__(self, links: list[Link], sysid: int, compid: int = COMP_ID_AUTOPILOT) -> None:
        self.links = links
        self.sysid = sysid
        self.compid = compid
        self._handlers: dict[str, list[Handler]] = {}
        self._cycle_hooks: list[Callable[[SensorFrame], None]] = []
        self._idle_hooks: list[Callable[[float], None]] = []
        self._sim_link_hooks: list[Callable[[bool], None]] = []
        self._sim_param_hooks: list[Callable[[mavlink2.MAVLink_message], None]] = []
        self.ignored_foreign = 0  # addressed to another system/component
        self.unhandled: dict[str, int] = {}
        self.handler_errors = 0
        self.last_handler_error = ""

    # -- registration (by protocol modules) ------------------------------------------------
    def on(self, msg_type: str, handler: Handler) -> None:
        self._handlers.setdefault(msg_type, []).append(handler)

    def on_each_cycle(self, hook: Callable[[SensorFrame], None]) -> None:
        self._cycle_hooks.append(hook)

    def on_idle(self, hook: Callable[[float], None]) -> None:
        """Called with the monotonic wall time while the sim is away (heartbeats keep going)."""
        self._idle_hooks.append(hook)

    def on_sim_link(self, hook: Callable[[bool], None]) -> None:
        self._sim_link_hooks.append(hook)

    def on_sim_param_value(self, hook: Callable[[mavlink2.MAVLink_message], None]) -> None:
        self._sim_param_hooks.append(hook)

    # -- called by the runtime --------------------------------------------------------------
    def sockets(self) -> list:
        out = []
        for link in self.links:
            out.extend(link.fileno_list())
        return out

    def poll(self) -> None:
        for link in self.links:
            for rx in link.poll():
                self._route(link, rx)

    def on_cycle(self, frame: SensorFrame) -> None:
        for hook in self._cycle_hooks:
            hook(frame)

    def idle_tick(self, wall_s: float) -> None:
        for hook in self._idle_hooks:
            hook(wall_s)

    def sim_link_changed(self, *, connected: bool) -> None:
        for hook in self._sim_link_hooks:
            hook(connected)

    def on_sim_param(self, msg: mavlink2.MAVLink_message) -> None:
        for hook in self._sim_param_hooks:
            hook(msg)

    # -- sending ---------------------------------------------------------------------------
    def reply(self, req: Request, msg: mavlink2.MAVLink_message) -> None:
        req.link.send(msg, req.peer)

    def broadcast(self, msg: mavlink2.MAVLink_message) -> None:
        for link in self.links:
            link.send(msg)

    # -- routing ---------------------------------------------------------------------------
    def _addressed_to_us(self, msg: mavlink2.MAVLink_message) -> bool:
        target_system = getattr(msg, "target_system", 0)
        if target_system not in (0, self.sysid):
            return False
        target_component = getattr(msg, "target_component", 0)
        return target_component in (0, self.compid)

    def _route(self, link: Link, rx: Received) -> None:
        msg = rx.msg
        kind = msg.get_type()
        if not self._addressed_to_us(msg):
            self.ignored_foreign += 1
            return
        handlers = self._handlers.get(kind)
        if not handlers:
            self.unhandled[kind] = self.unhandled.get(kind, 0) + 1
            return
        req = Request(msg, link, rx.peer, rx.raw)
        for handler in handlers:
            try:
                handler(req)
            except Exception as exc:  # a handler bug must never take the autopilot down
                self.handler_errors += 1
                self.last_handler_error = f"{kind}: {type(exc).__name__}: {exc}"
