"""Land detector (ArduCopter land_detector.cpp): landed after 1 s of low throttle, no climb
and steady acceleration; takeoff detected as soon as the collective rises above half hover.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

LAND_TRIGGER_S = 1.0
MAYBE_LANDED_S = 0.2
ACCEL_STATIONARY_M_S2 = 1.0
DESCENT_RATE_LOW_M_S = 1.0
ACCEL_FILTER_HZ = 1.0


# Layout of the detector's float64 array.
LANDED, MAYBE_LANDED, COUNT_S, ACCEL_FILT = 0, 1, 2, 3
LAND_SIZE = 6


@njit(cache=True)
def land_step(d: np.ndarray, armed: bool, throttle: float, throttle_hover: float,
              spooled_up: bool, limit_lower: bool, an: float, ae: float, ad: float,
              vel_d_m_s: float, dt_s: float) -> bool:  # fmt: skip
    """One land-detector step on `d` (layout above); returns `landed`.

    Throttle and hover are thrust fractions, acceleration m/s² NED (kinematic), velocity m/s.
    """
    a = dt_s / (dt_s + 1.0 / (2.0 * math.pi * ACCEL_FILTER_HZ))
    f0, f1, f2 = d[ACCEL_FILT], d[ACCEL_FILT + 1], d[ACCEL_FILT + 2]
    f0 = f0 + a * (an - f0)
    f1 = f1 + a * (ae - f1)
    f2 = f2 + a * (ad - f2)
    d[ACCEL_FILT], d[ACCEL_FILT + 1], d[ACCEL_FILT + 2] = f0, f1, f2
    if not armed:
        d[LANDED] = d[MAYBE_LANDED] = 1.0
        d[COUNT_S] = 0.0
        return True
    if d[LANDED] != 0.0:
        if spooled_up and throttle > 0.5 * throttle_hover:
            d[LANDED] = d[MAYBE_LANDED] = 0.0
            d[COUNT_S] = 0.0
        return d[LANDED] != 0.0
    at_lower = limit_lower or throttle <= max(0.05, 0.25 * throttle_hover)
    stationary = math.sqrt(f0**2 + f1**2 + f2**2) <= ACCEL_STATIONARY_M_S2
    slow = abs(vel_d_m_s) < DESCENT_RATE_LOW_M_S
    if at_lower and stationary and slow:
        d[COUNT_S] += dt_s
    else:
        d[COUNT_S] = 0.0
    d[MAYBE_LANDED] = 1.0 if d[COUNT_S] >= MAYBE_LANDED_S else 0.0
    if d[COUNT_S] >= LAND_TRIGGER_S:
        d[LANDED] = 1.0
    return d[LANDED] != 0.0


class LandDetector:
    """Tracks `landed` (ArduCopter ap.land_complete) from controller outputs and the estimate.

    State is the float64 array `d` (layout above), which the Autopilot's output kernel steps.
    """

    __slots__ = ("d",)

    def __init__(self) -> None:
        self.d = np.zeros(LAND_SIZE)
        self.d[LANDED] = self.d[MAYBE_LANDED] = 1.0

    @property
    def landed(self) -> bool:
        """On the ground (ap.land_complete)."""
        return bool(self.d[LANDED])

    @landed.setter
    def landed(self, value: bool) -> None:
        self.d[LANDED] = 1.0 if value else 0.0

    @property
    def maybe_landed(self) -> bool:
        """Low throttle and still for MAYBE_LANDED_S (ap.land_complete_maybe)."""
        return bool(self.d[MAYBE_LANDED])

    @maybe_landed.setter
    def maybe_landed(self, value: bool) -> None:
        self.d[MAYBE_LANDED] = 1.0 if value else 0.0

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
        a = accel_ned_m_s2
        return land_step(self.d, bool(armed), float(throttle), float(throttle_hover),
                         bool(spooled_up), bool(limit_lower), float(a[0]), float(a[1]),
                         float(a[2]), float(vel_d_m_s), float(dt_s))  # fmt: skip
