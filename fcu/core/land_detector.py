"""Land detector (ArduCopter land_detector.cpp): landed after 1 s of low throttle, no climb
and steady acceleration; takeoff detected as soon as the collective rises above half hover.
"""

from __future__ import annotations

import math

LAND_TRIGGER_S = 1.0
MAYBE_LANDED_S = 0.2
ACCEL_STATIONARY_M_S2 = 1.0
DESCENT_RATE_LOW_M_S = 1.0
ACCEL_FILTER_HZ = 1.0


class LandDetector:
    """Tracks `landed` (ArduCopter ap.land_complete) from controller outputs and the estimate."""

    __slots__ = ("_accel_filt", "_count_s", "landed", "maybe_landed")

    def __init__(self) -> None:
        self.landed = True
        self.maybe_landed = True
        self._count_s = 0.0
        self._accel_filt = (0.0, 0.0, 0.0)

    def update(
        self,
        *,
        armed: bool,
        throttle: float,
        throttle_hover: float,
        spooled_up: bool,
        limit_lower: bool,
        accel_ned_m_s2: tuple[float, float, float],
        vel_d_m_s: float,
        dt_s: float,
    ) -> bool:
        """One step; returns `landed`."""
        a = dt_s / (dt_s + 1.0 / (2.0 * math.pi * ACCEL_FILTER_HZ))
        f = self._accel_filt
        self._accel_filt = (
            f[0] + a * (accel_ned_m_s2[0] - f[0]),
            f[1] + a * (accel_ned_m_s2[1] - f[1]),
            f[2] + a * (accel_ned_m_s2[2] - f[2]),
        )
        if not armed:
            self.landed = True
            self.maybe_landed = True
            self._count_s = 0.0
            return True
        if self.landed:
            if spooled_up and throttle > 0.5 * throttle_hover:
                self.landed = False
                self.maybe_landed = False
                self._count_s = 0.0
            return self.landed
        at_lower = limit_lower or throttle <= max(0.05, 0.25 * throttle_hover)
        fa = self._accel_filt
        stationary = math.sqrt(fa[0] ** 2 + fa[1] ** 2 + fa[2] ** 2) <= ACCEL_STATIONARY_M_S2
        slow = abs(vel_d_m_s) < DESCENT_RATE_LOW_M_S
        if at_lower and stationary and slow:
            self._count_s += dt_s
        else:
            self._count_s = 0.0
        self.maybe_landed = self._count_s >= MAYBE_LANDED_S
        if self._count_s >= LAND_TRIGGER_S:
            self.landed = True
        return self.landed
