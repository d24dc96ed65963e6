"""Straight-line target generator for GUIDED go-to, AUTO legs and RTL legs.

Moves a target point from `start` to `dest` (NED m) with a trapezoidal speed profile: speed
limited by the horizontal and vertical limits along the line's direction, acceleration
`accel_m_s2`, and braking so it stops exactly at the destination. The limits can change in
flight (DO_CHANGE_SPEED) and the target can be brought to a smooth stop and restarted
(DO_PAUSE_CONTINUE); a new leg can start with the speed the previous one had (`v0_m_s`), so a
stream of position targets does not restart from rest at every message.
"""

from __future__ import annotations

import math

from fcu.core.geometry import Vec3


def _line_speed(direction: Vec3, speed_xy: float, speed_up: float, speed_dn: float) -> float:
    h = math.hypot(direction[0], direction[1])
    vz = direction[2]
    limit = math.inf
    if h > 1e-6:
        limit = speed_xy / h
    if vz < -1e-6:
        limit = min(limit, speed_up / -vz)
    elif vz > 1e-6:
        limit = min(limit, speed_dn / vz)
    return max(0.1, limit if math.isfinite(limit) else speed_xy)


class LineTrack:
    """Target moving along a segment; `advance(dt)` returns (pos_ned, vel_ned)."""

    __slots__ = (
        "_a", "_dir", "_len", "_s", "_speed", "_v", "accel", "dest", "paused", "rest", "start",
    )  # fmt: skip

    def __init__(self, start: Vec3, dest: Vec3, *, speed_xy: float, speed_up: float,
                 speed_dn: float, accel_m_s2: float, v0_m_s: float = 0.0) -> None:  # fmt: skip
        self.start, self.dest = start, dest
        d = (dest[0] - start[0], dest[1] - start[1], dest[2] - start[2])
        length = math.sqrt(d[0] ** 2 + d[1] ** 2 + d[2] ** 2)
        self._len = length
        self._dir = (d[0] / length, d[1] / length, d[2] / length) if length > 1e-9 else (0.0,) * 3
        self._speed = _line_speed(self._dir, speed_xy, speed_up, speed_dn)
        self.accel = max(0.1, accel_m_s2)
        self._s = 0.0
        self._v = max(0.0, min(v0_m_s, self._speed)) if math.isfinite(v0_m_s) else 0.0
        self.paused = False
        self._a = 0.0
        #: (pos, vel, accel) once the target rests at the destination, else None: every later
        #: `advance` returns exactly these (speed and acceleration stay 0 whatever the limits,
        #: `hold` or a pause say), so a caller may use them instead of advancing
        self.rest: tuple[Vec3, Vec3, Vec3] | None = None

    @property
    def accel_ned_m_s2(self) -> Vec3:
        """The target's acceleration in the last step (feed-forward for the controllers)."""
        if self.rest is not None:
            return self.rest[2]
        d, a = self._dir, self._a
        return (d[0] * a, d[1] * a, d[2] * a)

    @property
    def done(self) -> bool:
        """Target reached the destination."""
        return self._s >= self._len - 1e-6

    @property
    def length_m(self) -> float:
        """Segment length."""
        return self._len

    @property
    def direction(self) -> Vec3:
        """Unit vector start -> dest (zeros for a zero-length leg)."""
        return self._dir

    @property
    def speed_m_s(self) -> float:
        """Current target speed along the line."""
        return self._v

    @property
    def position(self) -> Vec3:
        """Current target point."""
        d, s = self._dir, self._s
        return (self.start[0] + d[0] * s, self.start[1] + d[1] * s, self.start[2] + d[2] * s)

    def set_speed_limits(self, speed_xy: float, speed_up: float, speed_dn: float) -> None:
        """New cruise limits (m/s); the target speeds up or brakes at `accel` to meet them."""
        self._speed = _line_speed(self._dir, speed_xy, speed_up, speed_dn)

    def advance(self, dt_s: float, *, hold: bool = False) -> tuple[Vec3, Vec3]:
        """Move the target by one step (`hold` freezes it while the vehicle lags)."""
        rest = self.rest
        if rest is not None:
            return rest[0], rest[1]
        if not hold:
            remaining = max(0.0, self._len - self._s)
            cruise = 0.0 if self.paused else self._speed
            v, a_dt = self._v, self.accel * dt_s
            v = min(v + a_dt, cruise) if v <= cruise else max(cruise, v - a_dt)
            v = min(v, math.sqrt(2.0 * self.accel * remaining))  # brake to stop at dest
            self._a = (v - self._v) / dt_s if dt_s > 0.0 else 0.0
            self._v = v
            self._s = min(self._len, self._s + v * dt_s)
        else:
            self._v = 0.0
            self._a = 0.0
        d, s, v, p0 = self._dir, self._s, self._v, self.start
        pos = (p0[0] + d[0] * s, p0[1] + d[1] * s, p0[2] + d[2] * s)
        vel = (d[0] * v, d[1] * v, d[2] * v)
        if v == 0.0 and self._a == 0.0 and s >= self._len:
            self.rest = (pos, vel, self.accel_ned_m_s2)
        return pos, vel
