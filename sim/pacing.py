"""How fast sim time runs against the wall: `--speed 1|N|max`, as an injected clock.

The sim owns time (sim time = integer microseconds of physics stepped). Pacing only decides how
long the server *waits* before it publishes the next step; nothing in the physics or sensors
reads the wall clock. `PacedClock` maps sim time to wall time as `wall = anchor_wall +
(sim - anchor_sim) / speed`; `speed=None` means "max": never wait. Changing the speed re-anchors
at the current sim time, so a run-time SIM_SPEEDUP change does not jump.

`quantum_us` paces in bursts: the steps of one quantum (10 ms of sim time in `sim serve`) are
due together at the quantum's start, so a paced sim wakes from sleep once per quantum, not once
per 2.5 ms step. Waking a sleeping process (and a cold CPU) costs far more than a step run
back-to-back with the last, which is what bounds how many vehicles hold real time on a core. Sim
time then leads the wall by less than one quantum; `quantum_us=0` paces every step exactly.

`ManualWallClock` is the test double for the wall clock (seconds, advanced by hand).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import Protocol

WallClock = Callable[[], float]  # monotonic seconds


class Pacer(Protocol):
    """What the HIL server asks the pacing policy."""

    def delay_s(self, sim_time_us: int) -> float:
        """Wall seconds to wait before sim time `sim_time_us` may be published (0 = now)."""
        ...

    def reanchor(self, sim_time_us: int) -> None:
        """Declare that sim time `sim_time_us` is 'now' on the wall."""
        ...


def parse_speed(text: str) -> float | None:
    """Parse `--speed`: a positive real-time factor, or 'max' (returns None)."""
    cleaned = text.strip().lower()
    if cleaned in ("max", "inf", "0"):
        return None
    try:
        value = float(cleaned)
    except ValueError:
        raise ValueError(f"speed must be a positive number or 'max', got {text!r}") from None
    if not math.isfinite(value) or value <= 0.0:
        raise ValueError(f"speed must be a positive number or 'max', got {text!r}")
    return value


class PacedClock:
    """Sim time paced at `speed` x wall time; `speed=None` (max) never waits.

    Units: sim time in integer microseconds, wall time in seconds from `wall` (monotonic).
    """

    def __init__(self, speed: float | None, wall: WallClock = time.monotonic,
                 quantum_us: int = 0) -> None:  # fmt: skip
        if quantum_us < 0:
            raise ValueError(f"quantum_us must be >= 0, got {quantum_us!r}")
        self._quantum_us = int(quantum_us)
        self._wall = wall
        self._speed = self._checked(speed)
        self._anchor_wall_s = wall()
        self._anchor_sim_us = 0

    @staticmethod
    def _checked(speed: float | None) -> float | None:
        if speed is None:
            return None
        if not math.isfinite(speed) or speed <= 0.0:
            raise ValueError(f"speed must be > 0 or None (max), got {speed!r}")
        return float(speed)

    @property
    def speed(self) -> float | None:
        """Real-time factor, None = as fast as possible."""
        return self._speed

    def set_speed(self, speed: float | None, sim_time_us: int) -> None:
        """Change the factor at run time; re-anchors at `sim_time_us` so time does not jump."""
        self._speed = self._checked(speed)
        self.reanchor(sim_time_us)

    def reanchor(self, sim_time_us: int) -> None:
        """Make `sim_time_us` correspond to the wall clock's present."""
        self._anchor_wall_s = self._wall()
        self._anchor_sim_us = int(sim_time_us)

    def now_us(self) -> int:
        """The sim time the wall clock says it should be (max speed: the anchor)."""
        if self._speed is None:
            return self._anchor_sim_us
        elapsed_s = self._wall() - self._anchor_wall_s
        return self._anchor_sim_us + int(elapsed_s * self._speed * 1e6)

    def delay_s(self, sim_time_us: int) -> float:
        """Wall seconds until `sim_time_us` is due; 0 at max speed or when already late.

        When the sim has fallen more than a second behind (slow machine, debugger) it re-anchors
        instead of sprinting to catch up.
        """
        if self._speed is None:
            return 0.0
        ahead_us = sim_time_us - self._anchor_sim_us
        if self._quantum_us > 1:  # due with the first step of its quantum
            ahead_us -= ahead_us % self._quantum_us
        due_wall_s = self._anchor_wall_s + ahead_us * 1e-6 / self._speed
        delay = due_wall_s - self._wall()
        if delay < -1.0:
            self.reanchor(sim_time_us)
            return 0.0
        return max(0.0, delay)


class ManualWallClock:
    """A wall clock for tests: returns `now_s`, moved only by `advance`."""

    def __init__(self, start_s: float = 0.0) -> None:
        self.now_s = float(start_s)

    def __call__(self) -> float:
        return self.now_s

    def advance(self, dt_s: float) -> None:
        """Move the wall clock forward by `dt_s` seconds."""
        self.now_s += dt_s
