"""Quad mixer: normalised roll/pitch/yaw torque + collective -> per-motor thrust fraction 0..1.

Motor order and spin follow ArduCopter (AP_MotorsMatrix):
  X : 1 front-right CCW, 2 rear-left CCW, 3 front-left CW, 4 rear-right CW
  + : 1 right CCW, 2 left CCW, 3 front CW, 4 back CW (the paper's frame, eq. 7-9 inputs U1..U4)
Factors are normalised like ArduCopter: the largest roll/pitch factor is 0.5, yaw factors ±0.5
(CCW motors +: a CCW prop's reaction torque yaws the body clockwise = positive FRD yaw).

Saturation priority (ArduCopter output_armed_stabilizing, simplified):
 1. roll/pitch are scaled down only if their spread alone exceeds the 0..1 range;
 2. the collective moves (kept inside the headroom roll/pitch need) -> throttle limit flags;
 3. yaw gets whatever headroom is left and gives way first.
`saturated` per axis is fed back to the rate PIDs (integrator may only shrink).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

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


class Mixer:
    """Pure quad mixer for one frame type."""

    __slots__ = ("frame", "last", "pitch_factor", "roll_factor", "yaw_factor")

    def __init__(self, frame: str = "X") -> None:
        self.frame = "X" if frame.upper() == "X" else frame
        self.roll_factor, self.pitch_factor, self.yaw_factor = _factors(frame)
        self.last = MixerOutput((0.0, 0.0, 0.0, 0.0), False, False, False, False)

    def mix(self, roll: float, pitch: float, yaw: float, throttle: float) -> MixerOutput:
        """Mix normalised torques (±1) and collective (0..1 thrust fraction)."""
        if not (
            math.isfinite(roll) and math.isfinite(pitch) and math.isfinite(yaw)
            and math.isfinite(throttle)
        ):  # fmt: skip
            return self.last
        rf, pf, yf = self.roll_factor, self.pitch_factor, self.yaw_factor
        limit_rp = limit_yaw = limit_lo = limit_hi = False
        thr = throttle
        if thr < 0.0:
            thr, limit_lo = 0.0, True
        elif thr > 1.0:
            thr, limit_hi = 1.0, True
        rp = [
            roll * rf[0] + pitch * pf[0],
            roll * rf[1] + pitch * pf[1],
            roll * rf[2] + pitch * pf[2],
            roll * rf[3] + pitch * pf[3],
        ]
        rp_hi = max(rp)
        rp_lo = min(rp)
        spread = rp_hi - rp_lo
        if spread > 1.0:
            scale = 1.0 / spread
            rp = [v * scale for v in rp]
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
        # yaw gets what is left
        y_scale = 1.0
        if yaw != 0.0:
            for i in range(4):
                m = thr + rp[i]
                contrib = yaw * yf[i]
                if contrib > 0.0:
                    room = 1.0 - m
                    if contrib > room:
                        y_scale = min(y_scale, max(0.0, room) / contrib)
                elif contrib < 0.0:
                    room = m
                    if -contrib > room:
                        y_scale = min(y_scale, max(0.0, room) / -contrib)
        if y_scale < 1.0:
            limit_yaw = True
        y = yaw * y_scale
        out = []
        for i in range(4):
            v = thr + rp[i] + y * yf[i]
            v = v if v > 0.0 else 0.0  # as min(1, max(0, v)), -0.0 and NaN included
            out.append(v if v < 1.0 else 1.0)
        res = MixerOutput((out[0], out[1], out[2], out[3]), limit_rp, limit_yaw, limit_lo, limit_hi)  # type: ignore[arg-type]
        self.last = res
        return res
