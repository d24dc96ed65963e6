"""Straight-line target generator for GUIDED go-to and RTL legs.

Moves a target point from `start` to `dest` (NED m) with a trapezoidal speed profile: speed
limited by the horizontal and vertical limits along the line's direction, acceleration
`accel_m_s2`, and braking so it stops exactly at the destination.
"""

from __future__ import annotations

import math

from fcu.core.geometry import Vec3


class LineTrack:
    """Target moving along a segment; `advance(dt)` returns (pos_ned, vel_ned)."""

    __slots__ = ("_dir", "_len", "_s", "_speed", "_v", "accel", "dest", "start")

    def __init__(self, start: Vec3, dest: Vec3, *, speed_xy: float, speed_up: float,
                 speed_dn: float, accel_m_s2: float) -> None:  # fmt: skip
        self.start, self.dest = start, dest
        d = (dest[0] - start[0], dest[1] - start[1], dest[2] - start[2])
        length = math.sqrt(d[0] ** 2 + d[1] ** 2 + d[2] ** 2)
        self._len = length
        self._dir = (d[0] / length, d[1] / length, d[2] / length) if length > 1e-9 else (0.0,) * 3
        h = math.hypot(self._dir[0], self._dir[1])
        vz = self._dir[2]
        limit = math.inf
        if h > 1e-6:
            limit = speed_xy / h
        if vz < -1e-6:
            limit = min(limit, speed_up / -vz)
        elif vz > 1e-6:
            limit = min(limit, speed_dn / vz)
        self._speed = max(0.1, limit if math.isfinite(limit) else speed_xy)
        self.accel = max(0.1, accel_m_s2)
        self._s = 0.0
        self._v = 0.0

    @property
    def done(self) -> bool:
        """Target reached the destination."""
        return self._s >= self._len - 1e-6

    @property
    def length_m(self) -> float:
        """Segment length."""
        return self._len

    def advance(self, dt_s: float, *, hold: bool = False) -> tuple[Vec3, Vec3]:
        """Move the target by one step (`hold` freezes it while the vehicle lags)."""
        if not hold:
            remaining = max(0.0, self._len - self._s)
            v = min(
                self._v + self.accel * dt_s, self._speed, math.sqrt(2.0 * self.accel * remaining)
            )
            self._v = v
            self._s = min(self._len, self._s + v * dt_s)
        else:
            self._v = 0.0
        d, s = self._dir, self._s
        pos = (self.start[0] + d[0] * s, self.start[1] + d[1] * s, self.start[2] + d[2] * s)
        vel = (d[0] * self._v, d[1] * self._v, d[2] * self._v)
        return pos, vel
