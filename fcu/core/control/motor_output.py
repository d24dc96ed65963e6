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

import numpy as np
from numba import njit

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


@njit(cache=True)
def thrust_to_actuator(thrust_norm: float, expo: float) -> float:
    """Invert thrust = (1-e)·a + e·a² for a in [0, 1]."""
    t = 0.0 if thrust_norm < 0.0 else 1.0 if thrust_norm > 1.0 else thrust_norm
    if abs(expo) < 1e-6:
        return t
    disc = (1.0 - expo) * (1.0 - expo) + 4.0 * expo * t
    a = ((expo - 1.0) + math.sqrt(max(0.0, disc))) / (2.0 * expo)
    return 0.0 if a < 0.0 else 1.0 if a > 1.0 else a


# Layout of the output's float64 array: MOT_* shaping, spool and battery state, last commands.
SPIN_ARM, SPIN_MIN, SPIN_MAX, EXPO, VOLT_MAX, VOLT_MIN, SPOOL_TIME = range(7)
SPOOL_FRAC, VOLT_FILT, LIFT_MAX, SPOOL, CMD = 7, 8, 9, 10, 11
MOT_SIZE = 15


@njit(cache=True)
def motor_step(o: np.ndarray, t0: float, t1: float, t2: float, t3: float, armed: bool,
               want_flight: bool, dt_s: float) -> None:  # fmt: skip
    """Spool and shape thrust fractions into ESC commands 0..1, written at CMD of `o`."""
    if not armed:
        o[SPOOL_FRAC] = 0.0
        o[SPOOL] = 0.0  # SHUT_DOWN
        o[CMD] = o[CMD + 1] = o[CMD + 2] = o[CMD + 3] = 0.0
        return
    spool_time = o[SPOOL_TIME]
    step = dt_s / spool_time if spool_time > 0.0 else 1.0
    if want_flight:
        frac = min(1.0, o[SPOOL_FRAC] + step)
        o[SPOOL] = 3.0 if frac >= 1.0 else 2.0  # THROTTLE_UNLIMITED / SPOOLING_UP
    else:
        frac = max(0.0, o[SPOOL_FRAC] - step)
        o[SPOOL] = 1.0 if frac <= 0.0 else 4.0  # GROUND_IDLE / SPOOLING_DOWN
    o[SPOOL_FRAC] = frac
    spin_arm = o[SPIN_ARM]
    if frac <= 0.0:
        o[CMD] = o[CMD + 1] = o[CMD + 2] = o[CMD + 3] = spin_arm
        return
    inv_lift = 1.0 / o[LIFT_MAX]
    expo = o[EXPO]
    spin_min = o[SPIN_MIN]
    span = o[SPIN_MAX] - spin_min
    a0 = thrust_to_actuator(t0 * inv_lift, expo)
    o[CMD] = spin_arm + (spin_min + span * a0 - spin_arm) * frac
    a1 = thrust_to_actuator(t1 * inv_lift, expo)
    o[CMD + 1] = spin_arm + (spin_min + span * a1 - spin_arm) * frac
    a2 = thrust_to_actuator(t2 * inv_lift, expo)
    o[CMD + 2] = spin_arm + (spin_min + span * a2 - spin_arm) * frac
    a3 = thrust_to_actuator(t3 * inv_lift, expo)
    o[CMD + 3] = spin_arm + (spin_min + span * a3 - spin_arm) * frac


class MotorOutput:
    """Stateful spool + per-motor shaping (state in the float64 array `o`)."""

    __slots__ = ("_s", "o")

    def __init__(self, shaping: MotorShaping) -> None:
        self.o = np.zeros(MOT_SIZE)
        self.set_shaping(shaping)
        self.o[VOLT_FILT] = 1.0
        self.o[LIFT_MAX] = 1.0

    def set_shaping(self, shaping: MotorShaping) -> None:
        """Apply new MOT_* values."""
        self._s = s = shaping
        self.o[:7] = (s.spin_arm, s.spin_min, s.spin_max, s.thrust_expo, s.bat_volt_max_v,
                      s.bat_volt_min_v, s.spool_time_s)  # fmt: skip

    @property
    def spool_state(self) -> SpoolState:
        """Spool state after the last `output`."""
        return SpoolState(int(self.o[SPOOL]))

    @property
    def lift_max(self) -> float:
        """Thrust available now relative to a full battery (1.0 without compensation)."""
        return float(self.o[LIFT_MAX])

    def update_battery(self, voltage_v: float, dt_s: float) -> None:
        """Feed the battery voltage (filtered 0.5 Hz) for compensation."""
        s = self._s
        o = self.o
        if s.bat_volt_max_v <= 0.0 or not math.isfinite(voltage_v) or voltage_v <= 0.0:
            o[LIFT_MAX] = 1.0
            return
        lo = max(s.bat_volt_min_v, 0.25 * s.bat_volt_max_v)
        v = min(max(voltage_v, lo), s.bat_volt_max_v) / s.bat_volt_max_v
        alpha = dt_s / (dt_s + 1.0 / (2.0 * math.pi * 0.5))
        volt_filt = float(o[VOLT_FILT])
        volt_filt += alpha * (v - volt_filt)
        o[VOLT_FILT] = volt_filt
        e = s.thrust_expo
        o[LIFT_MAX] = max(0.1, (1.0 - e) * volt_filt + e * volt_filt**2)

    def output(self, thrust_norm: Vec4, *, armed: bool, want_flight: bool, dt_s: float) -> Vec4:
        """ESC commands 0..1 for the four motors."""
        t0, t1, t2, t3 = thrust_norm
        motor_step(self.o, float(t0), float(t1), float(t2), float(t3), bool(armed),
                   bool(want_flight), float(dt_s))  # fmt: skip
        v = self.o.tolist()
        return (v[CMD], v[CMD + 1], v[CMD + 2], v[CMD + 3])
