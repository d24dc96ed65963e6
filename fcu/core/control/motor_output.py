"""Motor output shaping (ArduCopter AP_MotorsMulticopter): thrust fraction -> ESC command 0..1.

Steps, per motor:
 1. battery compensation: divide by the thrust available at the present voltage,
    lift_max = (1 - expo)·v + expo·v² with v = V / MOT_BAT_VOLT_MAX (ω ∝ voltage);
 2. thrust linearisation: invert thrust = (1 - expo)·a + expo·a² (the sim's thrust ∝ ω² and
    ω ∝ command, so MOT_THST_EXPO = 1 makes thrust linear in the controller's output);
 3. map a ∈ [0, 1] to [MOT_SPIN_MIN, MOT_SPIN_MAX].
Spool state: disarmed -> 0; armed on the ground -> MOT_SPIN_ARM; spooling blends from
MOT_SPIN_ARM to the flight output over MOT_SPOOL_TIME.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntEnum

Vec4 = tuple[float, float, float, float]


class SpoolState(IntEnum):
    """ArduCopter spool states."""

    SHUT_DOWN = 0
    GROUND_IDLE = 1
    SPOOLING_UP = 2
    THROTTLE_UNLIMITED = 3
    SPOOLING_DOWN = 4


@dataclass(frozen=True, slots=True)
class MotorShaping:
    """MOT_* parameters as plain numbers."""

    spin_arm: float
    spin_min: float
    spin_max: float
    thrust_expo: float
    bat_volt_max_v: float
    bat_volt_min_v: float
    spool_time_s: float


def thrust_to_actuator(thrust_norm: float, expo: float) -> float:
    """Invert thrust = (1-e)·a + e·a² for a in [0, 1]."""
    t = 0.0 if thrust_norm < 0.0 else 1.0 if thrust_norm > 1.0 else thrust_norm
    if abs(expo) < 1e-6:
        return t
    disc = (1.0 - expo) * (1.0 - expo) + 4.0 * expo * t
    a = ((expo - 1.0) + math.sqrt(max(0.0, disc))) / (2.0 * expo)
    return 0.0 if a < 0.0 else 1.0 if a > 1.0 else a


class MotorOutput:
    """Stateful spool + per-motor shaping."""

    __slots__ = ("_lift_max", "_s", "_spool_frac", "_volt_filt", "spool_state")

    def __init__(self, shaping: MotorShaping) -> None:
        self._s = shaping
        self._spool_frac = 0.0
        self._volt_filt = 1.0
        self._lift_max = 1.0
        self.spool_state = SpoolState.SHUT_DOWN

    def set_shaping(self, shaping: MotorShaping) -> None:
        """Apply new MOT_* values."""
        self._s = shaping

    @property
    def lift_max(self) -> float:
        """Thrust available now relative to a full battery (1.0 without compensation)."""
        return self._lift_max

    def update_battery(self, voltage_v: float, dt_s: float) -> None:
        """Feed the battery voltage (filtered 0.5 Hz) for compensation."""
        s = self._s
        if s.bat_volt_max_v <= 0.0 or not math.isfinite(voltage_v) or voltage_v <= 0.0:
            self._lift_max = 1.0
            return
        lo = max(s.bat_volt_min_v, 0.25 * s.bat_volt_max_v)
        v = min(max(voltage_v, lo), s.bat_volt_max_v) / s.bat_volt_max_v
        alpha = dt_s / (dt_s + 1.0 / (2.0 * math.pi * 0.5))
        self._volt_filt += alpha * (v - self._volt_filt)
        e = s.thrust_expo
        self._lift_max = max(0.1, (1.0 - e) * self._volt_filt + e * self._volt_filt**2)

    def output(self, thrust_norm: Vec4, *, armed: bool, want_flight: bool, dt_s: float) -> Vec4:
        """ESC commands 0..1 for the four motors."""
        s = self._s
        if not armed:
            self._spool_frac = 0.0
            self.spool_state = SpoolState.SHUT_DOWN
            return (0.0, 0.0, 0.0, 0.0)
        step = dt_s / s.spool_time_s if s.spool_time_s > 0.0 else 1.0
        if want_flight:
            self._spool_frac = min(1.0, self._spool_frac + step)
            self.spool_state = (
                SpoolState.THROTTLE_UNLIMITED if self._spool_frac >= 1.0 else SpoolState.SPOOLING_UP
            )
        else:
            self._spool_frac = max(0.0, self._spool_frac - step)
            self.spool_state = (
                SpoolState.GROUND_IDLE if self._spool_frac <= 0.0 else SpoolState.SPOOLING_DOWN
            )
        frac = self._spool_frac
        if frac <= 0.0:
            return (s.spin_arm, s.spin_arm, s.spin_arm, s.spin_arm)
        inv_lift = 1.0 / self._lift_max
        expo = s.thrust_expo
        spin_arm = s.spin_arm
        spin_min = s.spin_min
        span = s.spin_max - spin_min
        t0, t1, t2, t3 = thrust_norm
        to_act = thrust_to_actuator
        return (
            spin_arm + (spin_min + span * to_act(t0 * inv_lift, expo) - spin_arm) * frac,
            spin_arm + (spin_min + span * to_act(t1 * inv_lift, expo) - spin_arm) * frac,
            spin_arm + (spin_min + span * to_act(t2 * inv_lift, expo) - spin_arm) * frac,
            spin_arm + (spin_min + span * to_act(t3 * inv_lift, expo) - spin_arm) * frac,
        )
