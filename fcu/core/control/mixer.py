"""Quad mixer: normalised roll/pitch/yaw torque + collective -> per-motor thrust fraction 0..1.

Motor order and spin follow ArduCopter (AP_MotorsMatrix):
  X : 1 front-right CCW, 2 rear-left CCW, 3 front-left CW, 4 rear-right CW
  + : 1 right CCW, 2 left CCW, 3 front CW, 4 back CW (the paper's frame, eq. 7-9 inputs U1..U4)
Factors are normalised like ArduCopter: the largest roll/pitch factor is 0.5, yaw factors ±0.5
(CCW motors +: a CCW prop's reaction torque yaws the body clockwise = positive FRD yaw).

Saturation priority (ArduCopter output_armed_stabilizing, simplified):
 1. roll/pitch are scaled down if their spread alone exceeds the 0..1 range, or if the motor
    they push lowest would need the collective raised above `throttle_avg_max`;
 2. the collective moves (kept inside the headroom roll/pitch need, raised at most to
    `throttle_avg_max`) -> throttle limit flags;
 3. yaw gets whatever headroom is left and gives way first.
`throttle_avg_max` is ArduCopter's cap on how far attitude control may lift the average thrust
above what the altitude loop asked for: the throttle blended towards hover by the throttle-mix
ratio (ATC_THR_MIX_*; see `throttle_avg_max`). Without it a saturated roll oscillation at zero
throttle lifts the collective to fit, and the vehicle climbs away.
`saturated` per axis is fed back to the rate PIDs (integrator may only shrink).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from fcu.core.frozen_build import positional_builder

Vec4 = tuple[float, float, float, float]


@dataclass(frozen=True, slots=True)
class MixerOutput:
    """Result of one mix; thrust fractions in motor order."""

    thrust_norm: Vec4
    limit_roll_pitch: bool
    limit_yaw: bool
    limit_throttle_lower: bool
    limit_throttle_upper: bool

    @property
    def saturated(self) -> bool:
        """Any axis limited this cycle."""
        return (
            self.limit_roll_pitch
            or self.limit_yaw
            or self.limit_throttle_lower
            or self.limit_throttle_upper
        )


_build_mixer_output = positional_builder(MixerOutput)


def _factors(frame: str) -> tuple[Vec4, Vec4, Vec4]:
    """(roll, pitch, yaw) factors per motor for 'X' or '+' ."""
    if frame.upper() == "X":
        angles = (45.0, -135.0, -45.0, 135.0)
    elif frame == "+":
        angles = (90.0, -90.0, 0.0, 180.0)
    else:
        raise ValueError(f"unknown frame {frame!r}: expected 'X' or '+'")
    yaw = (1.0, 1.0, -1.0, -1.0)  # CCW, CCW, CW, CW
    roll = [math.cos(math.radians(a + 90.0)) for a in angles]
    pitch = [math.cos(math.radians(a)) for a in angles]
    # clean tiny residuals, then normalise to max 0.5 like ArduCopter
    roll = [0.0 if abs(r) < 1e-9 else r for r in roll]
    pitch = [0.0 if abs(p) < 1e-9 else p for p in pitch]
    rmax = max(abs(r) for r in roll)
    pmax = max(abs(p) for p in pitch)
    rp_max = max(rmax, pmax)
    r4 = tuple(0.5 * r / rp_max for r in roll)
    p4 = tuple(0.5 * p / rp_max for p in pitch)
    y4 = tuple(0.5 * y for y in yaw)
    return r4, p4, y4  # type: ignore[return-value]


# Layout of the mixer's float64 array: per-motor factors, then the last mix's result.
ROLL_F, PITCH_F, YAW_F, THRUST, LIM_RP, LIM_YAW, LIM_LO, LIM_HI = 0, 4, 8, 12, 16, 17, 18, 19
MIX_COUNT = 20  # mixes done: tells a cached MixerOutput it is stale
MIX_SIZE = 21


@njit(cache=True)
def throttle_avg_max(throttle: float, throttle_hover: float, mix: float) -> float:
    """Highest average thrust attitude control may ask for (AC_AttitudeControl_Multi).

    The collective in, or that collective blended towards hover by the throttle-mix ratio `mix`
    (0.1 landed .. 0.5 auto .. 0.9 attitude first), whichever is higher; all thrust fractions.
    """
    blend = throttle * max(0.0, 1.0 - mix) + throttle_hover * mix
    return throttle if throttle > blend else blend


@njit(cache=True)
def mixer_step(m: np.ndarray, roll: float, pitch: float, yaw: float, throttle: float,
               thr_avg_max: float) -> None:  # fmt: skip
    """Mix normalised torques (±1) and collective (0..1) into `m` (layout above) in place.

    `thr_avg_max` (0..1, see `throttle_avg_max`) caps how far the collective is raised so that
    roll/pitch fit; 1 leaves only the 0..1 range. Non-finite input leaves the last result
    untouched.
    """
    if not (
        math.isfinite(roll) and math.isfinite(pitch) and math.isfinite(yaw)
        and math.isfinite(throttle) and math.isfinite(thr_avg_max)
    ):  # fmt: skip
        return
    limit_rp = limit_yaw = limit_lo = limit_hi = False
    thr = throttle
    if thr < 0.0:
        thr, limit_lo = 0.0, True
    elif thr > 1.0:
        thr, limit_hi = 1.0, True
    rp0 = roll * m[ROLL_F] + pitch * m[PITCH_F]
    rp1 = roll * m[ROLL_F + 1] + pitch * m[PITCH_F + 1]
    rp2 = roll * m[ROLL_F + 2] + pitch * m[PITCH_F + 2]
    rp3 = roll * m[ROLL_F + 3] + pitch * m[PITCH_F + 3]
    rp_hi = max(max(max(rp0, rp1), rp2), rp3)
    rp_lo = min(min(min(rp0, rp1), rp2), rp3)
    spread = rp_hi - rp_lo
    if spread > 1.0:
        scale = 1.0 / spread
        rp0, rp1, rp2, rp3 = rp0 * scale, rp1 * scale, rp2 * scale, rp3 * scale
        rp_hi *= scale
        rp_lo *= scale
        limit_rp = True
    avg_max = min(max(thr_avg_max, thr), 1.0)
    if rp_lo < 0.0 and avg_max < -rp_lo:  # lifting the collective this far is not allowed
        scale = avg_max / -rp_lo
        rp0, rp1, rp2, rp3 = rp0 * scale, rp1 * scale, rp2 * scale, rp3 * scale
        rp_hi *= scale
        rp_lo *= scale
        limit_rp = True
    # collective kept inside the headroom roll/pitch need
    if thr + rp_hi > 1.0:
        thr = 1.0 - rp_hi
        limit_hi = True
    if thr + rp_lo < 0.0:
        thr = -rp_lo
        limit_lo = True
    rp = (rp0, rp1, rp2, rp3)
    # yaw gets what is left
    y_scale = 1.0
    if yaw != 0.0:
        for i in range(4):
            mi = thr + rp[i]
            contrib = yaw * m[YAW_F + i]
            if contrib > 0.0:
                room = 1.0 - mi
                if contrib > room:
                    y_scale = min(y_scale, max(0.0, room) / contrib)
            elif contrib < 0.0:
                room = mi
                if -contrib > room:
                    y_scale = min(y_scale, max(0.0, room) / -contrib)
    if y_scale < 1.0:
        limit_yaw = True
    y = yaw * y_scale
    for i in range(4):
        v = thr + rp[i] + y * m[YAW_F + i]
        v = v if v > 0.0 else 0.0  # as min(1, max(0, v)), -0.0 and NaN included
        m[THRUST + i] = v if v < 1.0 else 1.0
    m[LIM_RP] = 1.0 if limit_rp else 0.0
    m[LIM_YAW] = 1.0 if limit_yaw else 0.0
    m[LIM_LO] = 1.0 if limit_lo else 0.0
    m[LIM_HI] = 1.0 if limit_hi else 0.0
    m[MIX_COUNT] += 1.0


class Mixer:
    """Pure quad mixer for one frame type (factors and last result in the float64 array `m`)."""

    __slots__ = ("_last", "_last_count", "frame", "m", "pitch_factor", "roll_factor", "yaw_factor")

    def __init__(self, frame: str = "X") -> None:
        self.frame = "X" if frame.upper() == "X" else frame
        self.roll_factor, self.pitch_factor, self.yaw_factor = _factors(frame)
        self.m = np.zeros(MIX_SIZE)
        self.m[ROLL_F : ROLL_F + 4] = self.roll_factor
        self.m[PITCH_F : PITCH_F + 4] = self.pitch_factor
        self.m[YAW_F : YAW_F + 4] = self.yaw_factor
        self._last = MixerOutput((0.0, 0.0, 0.0, 0.0), False, False, False, False)
        self._last_count = 0.0

    @property
    def last(self) -> MixerOutput:
        """Result of the last mix (all zero / unlimited before the first), built when asked."""
        v = self.m.tolist()
        if v[MIX_COUNT] != self._last_count:
            self._last_count = v[MIX_COUNT]
            self._last = _build_mixer_output(
                (v[THRUST], v[THRUST + 1], v[THRUST + 2], v[THRUST + 3]), v[LIM_RP] != 0.0,
                v[LIM_YAW] != 0.0, v[LIM_LO] != 0.0, v[LIM_HI] != 0.0,
            )  # fmt: skip
        return self._last

    def mix(self, roll: float, pitch: float, yaw: float, throttle: float,
            throttle_avg_max: float = 1.0) -> MixerOutput:  # fmt: skip
        """Mix normalised torques (±1) and collective (0..1 thrust fraction); the collective is
        raised for roll/pitch at most to `throttle_avg_max` (1 = only the 0..1 range)."""
        mixer_step(self.m, float(roll), float(pitch), float(yaw), float(throttle),
                   float(throttle_avg_max))  # fmt: skip
        return self.last
