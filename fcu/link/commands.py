"""COMMAND_LONG / COMMAND_INT / SET_MODE: validate, call the core, answer with one COMMAND_ACK.

Every command gets exactly one COMMAND_ACK, sent to the peer that asked (MAV_RESULT_UNSUPPORTED for
commands this vehicle does not know). Parameters are checked here, before anything reaches the
core: a NaN or out-of-range value where the command needs a number is DENIED. (NaN is legal
MAVLink for "unchanged" in a few fields, e.g. NAV_TAKEOFF yaw; those are accepted and ignored.)
An infinite value is never legal: any command carrying ±inf in any parameter is DENIED here,
before its handler runs, and counted in `nonfinite_refused` (reported by `link_health`).

A command retransmitted by a GCS that missed our ACK (same sender, command and parameters with
`confirmation` counting up, as MAVLink's command protocol asks) and a packet a link duplicated
(byte-identical, sequence number included) are answered with the previous result without acting
twice, if it arrives within DUPLICATE_WINDOW_S of the original.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from fcu.link.gcs import GcsEndpoint, Request

_M = mavlink2
ACCEPTED = _M.MAV_RESULT_ACCEPTED
DENIED = _M.MAV_RESULT_DENIED
UNSUPPORTED = _M.MAV_RESULT_UNSUPPORTED
FAILED = _M.MAV_RESULT_FAILED

FORCE_ARM_MAGIC = 2989
FORCE_DISARM_MAGIC = 21196
RECENT_FRAMES = 32  # command frames remembered to recognise duplicated packets
#: How long (wall seconds) a frame counts as a copy of an earlier one. Link duplicates arrive
#: within a relay's delay; a *new* client that restarts its sequence at 0 and sends the same
#: bytes later is a new command. Wall time here is link behaviour (like a radio's dedupe), not
#: flight behaviour: GCS input arrives on wall time anyway.
DUPLICATE_WINDOW_S = 1.0


@dataclass(frozen=True, slots=True)
class Command:
    """A command with its parameters, the same for COMMAND_LONG and COMMAND_INT.

    For COMMAND_INT, x/y arrive as degE7 integers and are converted to degrees in p5/p6;
    `frame` is the MAV_FRAME (COMMAND_LONG: MAV_FRAME_GLOBAL_RELATIVE_ALT by convention).
    """

    command: int
    p1: float
    p2: float
    p3: float
    p4: float
    p5: float
    p6: float
    p7: float
    frame: int
    confirmation: int
    is_int: bool


Result = int | tuple[int, int]  # MAV_RESULT, optionally with result_param2
CommandHandler = Callable[[Command, Request], Result]


def finite(*values: float) -> bool:
    return all(math.isfinite(v) for v in values)


class CommandProtocol:
    """Dispatch table MAV_CMD -> handler; ACKs, duplicates, and the generic checks."""

    def __init__(self, gcs: GcsEndpoint, *, clock: Callable[[], float] = time.monotonic) -> None:
        self.gcs = gcs
        self._clock = clock
        self.handlers: dict[int, CommandHandler] = {}
        self.refused = 0  # DENIED answers (bad parameters, refused by the core)
        self.duplicates = 0  # answered again without acting
        self.nonfinite_refused = 0  # DENIED for ±inf (or NaN a handler refused) in a parameter
        self.handled = 0  # commands answered (ACKs sent)
        # key -> (wall time, (result, param2))
        self._recent_frames: dict[tuple, tuple[float, tuple[int, int]]] = {}
        self._last_by_sender: dict[tuple, tuple[tuple, float, tuple[int, int]]] = {}
        gcs.on("COMMAND_LONG", self._on_command_long)
        gcs.on("COMMAND_INT", self._on_command_int)

    def register(self, command: int, handler: CommandHandler) -> None:
        self.handlers[command] = handler

    # -- decoding ----------------------------------------------------------------------------
    def _on_command_long(self, req: Request) -> None:
        m = req.msg
        cmd = Command(
            int(m.command),
            m.param1, m.param2, m.param3, m.param4, m.param5, m.param6, m.param7,
            _M.MAV_FRAME_GLOBAL_RELATIVE_ALT, int(m.confirmation), False,
        )  # fmt: skip
        self._dispatch(cmd, req)

    def _on_command_int(self, req: Request) -> None:
        m = req.msg
        cmd = Command(
            int(m.command),
            m.param1, m.param2, m.param3, m.param4, m.x * 1e-7, m.y * 1e-7, m.z,
            int(m.frame), 0, True,
        )  # fmt: skip
        self._dispatch(cmd, req)

    # -- dispatch ----------------------------------------------------------------------------
    def _ack(self, req: Request, command: int, result: int, param2: int = 0) -> None:
        self.gcs.reply(
            req,
            _M.MAVLink_command_ack_message(
                command, result, 0, param2, req.src_system, req.src_component
            ),
        )

    def _dispatch(self, cmd: Command, req: Request) -> None:
        # The same socket too: a one-shot CLI process per command restarts its sequence at 0 and
        # sends byte-identical frames from a new port; those are new commands, not duplicates.
        sender = (req.src_system, req.src_component, id(req.link), req.peer)
        params = (cmd.command, cmd.p1, cmd.p2, cmd.p3, cmd.p4, cmd.p5, cmd.p6, cmd.p7, cmd.is_int)
        frame_key = (sender, req.raw)  # identical bytes incl. sequence: a duplicated packet
        now = self._clock()
        previous = None
        seen = self._recent_frames.get(frame_key)
        if seen is not None and now - seen[0] <= DUPLICATE_WINDOW_S:
            previous = seen[1]
        if previous is None and cmd.confirmation > 0:
            last = self._last_by_sender.get(sender)
            if last is not None and last[0] == params and now - last[1] <= 3 * DUPLICATE_WINDOW_S:
                previous = last[2]  # a retransmission (confirmation counts up)
        if previous is not None:
            self.duplicates += 1
            self._ack(req, cmd.command, previous[0], previous[1])
            return
        handler = self.handlers.get(cmd.command)
        values = (cmd.p1, cmd.p2, cmd.p3, cmd.p4, cmd.p5, cmd.p6, cmd.p7)
        if any(math.isinf(v) for v in values):
            self.nonfinite_refused += 1
            result: Result = DENIED
        elif handler is None:
            result = UNSUPPORTED
        else:
            try:
                result = handler(cmd, req)
            except (ValueError, TypeError, OverflowError):
                result = DENIED
        code, param2 = (result, 0) if isinstance(result, int) else result
        if code == DENIED:
            self.refused += 1
            if handler is not None and any(math.isnan(v) for v in values):
                self.nonfinite_refused += 1
        outcome = (int(code), int(param2))
        self._recent_frames.pop(frame_key, None)  # re-insert: newest last
        self._recent_frames[frame_key] = (now, outcome)
        while len(self._recent_frames) > RECENT_FRAMES:
            self._recent_frames.pop(next(iter(self._recent_frames)))
        self._last_by_sender.pop(sender, None)
        self._last_by_sender[sender] = (params, now, outcome)
        while len(self._last_by_sender) > RECENT_FRAMES:  # one entry per peer: keep it bounded
            self._last_by_sender.pop(next(iter(self._last_by_sender)))
        self.handled += 1
        self._ack(req, cmd.command, *outcome)
