"""The GCS side of the fcu: every ground link, routing of incoming messages to protocol handlers.

One `GcsEndpoint` owns all GCS links (UDP outs, the TCP server). Incoming frames are filtered the
way ArduPilot filters them (a message addressed to another system or component is ignored) and
handed to the handler registered for its type; each protocol (heartbeat, streams, commands,
parameters, ...) is its own module that registers handlers here. Handlers turn messages into
typed calls on the control core and reply through `reply()` (the asking peer only) or
`broadcast()` (every link, e.g. PARAM_VALUE after a set, STATUSTEXT).

Per-cycle work (`on_cycle`, 400 Hz) comes in two kinds: hooks that must see every cycle
(`on_each_cycle`: telemetry filters, change detection) and hooks that act on a sim-time
schedule (`on_due`: telemetry streams, 1 Hz reports, timers): those say when they next have
something to do and are not called at all until then. On cycles where none is due only the
every-cycle hooks run; otherwise all run in registration order, as they always did, with
every link corked (`Link.cork`): what they send to every peer leaves in one datagram (or one
TCP write) per link and peer instead of one per message, fewer system calls and fewer
wake-ups of the ground stations. Hooks that act on what the control core did (`on_change`: a
mode or arming change, a status text, mission progress, a new home) are scheduled hooks woken
by the endpoint itself on the cycle the core shows a change, so on a cycle where nothing is due
and nothing changed `on_cycle` costs the every-cycle hooks and two comparisons.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from fcu.core.sensors import SensorFrame
from fcu.link.transports import Link, Peer, Received

Handler = Callable[["Request"], None]
#: A scheduled cycle hook: runs on a cycle at or after its due time, returns its next due time
#: (sim µs), or None to sleep until woken.
DueHook = Callable[[SensorFrame], "int | None"]
COMP_ID_AUTOPILOT = mavlink2.MAV_COMP_ID_AUTOPILOT1
NEVER_US = 1 << 62  # the due time of a sleeping hook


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
        self._cycle_hooks: list[Callable[[SensorFrame], None]] = []  # every cycle
        self._hooks: list[list] = []  # [due_us or None (every cycle), hook], registration order
        self._next_due_us = NEVER_US  # earliest due time of the scheduled hooks
        self.time_us = 0  # the sim time (µs) of the last cycle
        self._watched = None  # the core whose changes wake the `on_change` hooks
        self._seen_changes = -1
        self._seen_home: object = None
        self._change_entries: list[list] = []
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
        """`hook(frame)` runs on every control cycle."""
        self._cycle_hooks.append(hook)
        self._hooks.append([None, hook])

    def on_due(self, hook: DueHook) -> Callable[[int], None]:
        """Schedule `hook(frame)`: it runs on the first cycle (from the next one on) and then on
        the first cycle at or after the sim time (µs) it returned; None = not until woken.
        Returns `wake(time_us)`, which brings the hook's due time forward to `time_us` (0: the
        next cycle), for when something changed outside the hook (a new rate, a queued job)."""
        entry = [0, hook]
        self._hooks.append(entry)
        self._next_due_us = 0

        def wake(time_us: int = 0) -> None:
            if time_us < entry[0]:
                entry[0] = time_us
                if time_us < self._next_due_us:
                    self._next_due_us = time_us

        return wake

    def on_change(self, hook: DueHook, core) -> Callable[[int], None]:
        """`on_due(hook)`, also woken on the first cycle on which `core` (the control core)
        shows a change: its `changes` counter moved (arming, mode, status text, mission
        progress) or its `home` is another object. The hook returns its own next due time as
        for `on_due` (None: only when woken). A core without the counter (a test double): the
        hook runs every cycle."""
        if not hasattr(core, "changes"):
            entry = [None, hook]
            self._cycle_hooks.append(hook)
            self._hooks.append(entry)
            return lambda time_us=0: None
        if self._watched is not None and self._watched is not core:
            raise ValueError("one GcsEndpoint watches one control core")
        self._watched = core
        wake = self.on_due(hook)
        self._change_entries.append(self._hooks[-1])
        return wake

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
        t = frame.time_us
        self.time_us = t
        core = self._watched
        if core is not None and (
            core.changes != self._seen_changes or core.home is not self._seen_home
        ):
            self._seen_changes, self._seen_home = core.changes, core.home
            for entry in self._change_entries:
                entry[0] = 0
            self._next_due_us = 0
        if t < self._next_due_us:
            for hook in self._cycle_hooks:
                hook(frame)
            return
        links = self.links
        for link in links:  # what the hooks send to every peer goes out batched, per link
            link.cork()
        try:
            for entry in self._hooks:
                due = entry[0]
                if due is None:
                    entry[1](frame)
                elif t >= due:
                    nxt = entry[1](frame)
                    entry[0] = NEVER_US if nxt is None else nxt
        finally:
            for link in links:
                link.uncork()
        self._next_due_us = min((e[0] for e in self._hooks if e[0] is not None), default=NEVER_US)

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
