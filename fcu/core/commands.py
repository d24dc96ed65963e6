"""Typed requests and replies between protocol handlers and the core (no MAVLink bytes here)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntEnum


class CommandResult(IntEnum):
    """Reply to a command; values mirror MAV_RESULT so COMMAND_ACK can carry them unchanged."""

    ACCEPTED = 0
    TEMPORARILY_REJECTED = 1
    DENIED = 2
    UNSUPPORTED = 3
    FAILED = 4
    IN_PROGRESS = 5
    CANCELLED = 6


class Severity(IntEnum):
    """STATUSTEXT severities (MAV_SEVERITY)."""

    EMERGENCY = 0
    ALERT = 1
    CRITICAL = 2
    ERROR = 3
    WARNING = 4
    NOTICE = 5
    INFO = 6
    DEBUG = 7


@dataclass(frozen=True, slots=True)
class PilotInput:
    """Pilot sticks, in the vehicle's angle sign convention.

    roll  -1..1  (+1 = right wing down), pitch -1..1 (+1 = nose up, i.e. stick back),
    yaw   -1..1  (+1 = clockwise seen from above), throttle 0..1 (0.5 = mid stick).
    Defaults: centred sticks, zero throttle. Non-finite values are replaced by the default and
    everything is clamped (`sanitised`).
    """

    roll: float = 0.0
    pitch: float = 0.0
    yaw: float = 0.0
    throttle: float = 0.0

    def sanitised(self) -> PilotInput:
        """Copy with NaN -> default and values clamped to their ranges."""

        def c(v: float, lo: float, hi: float, default: float) -> float:
            try:
                v = float(v)
            except (TypeError, ValueError):
                return default
            if not math.isfinite(v):
                return default
            return lo if v < lo else hi if v > hi else v

        return PilotInput(
            c(self.roll, -1.0, 1.0, 0.0),
            c(self.pitch, -1.0, 1.0, 0.0),
            c(self.yaw, -1.0, 1.0, 0.0),
            c(self.throttle, 0.0, 1.0, 0.0),
        )
