"""Body-rate loop: rad/s error (FRD) -> normalised torque (-1..1 per axis). No I/O.

Normalised torque follows ArduCopter's roll/pitch/yaw "in" values: 1.0 on roll means the mixer
applies a ±0.5 thrust-fraction differential across the frame (see `mixer`).
"""

from __future__ import annotations

from dataclasses import dataclass

from fcu.core.control.pid import Pid, PidStatus
from fcu.core.geometry import Vec3


@dataclass(frozen=True, slots=True)
class RateGains:
    """ATC_RAT_<axis>_* in SI (rates in rad/s)."""

    p: float
    i: float
    d: float
    ff: float
    imax: float
    filt_t_hz: float
    filt_e_hz: float
    filt_d_hz: float


@dataclass(frozen=True, slots=True)
class RateControlStatus:
    """Roll, pitch, yaw PID terms of the last update."""

    roll: PidStatus
    pitch: PidStatus
    yaw: PidStatus


class RateController:
    """Three AC_PID-style loops on body rates."""

    __slots__ = ("_pitch", "_roll", "_yaw", "torque_norm")

    def __init__(self, roll: RateGains, pitch: RateGains, yaw: RateGains) -> None:
        self._roll, self._pitch, self._yaw = Pid(), Pid(), Pid()
        self.set_gains(roll, pitch, yaw)
        self.torque_norm: Vec3 = (0.0, 0.0, 0.0)

    def set_gains(self, roll: RateGains, pitch: RateGains, yaw: RateGains) -> None:
        """Apply new gains (state kept)."""
        for pid, g in ((self._roll, roll), (self._pitch, pitch), (self._yaw, yaw)):
            pid.set_gains(
                g.p, g.i, g.d, ff=g.ff, imax=g.imax,
                filt_t_hz=g.filt_t_hz, filt_e_hz=g.filt_e_hz, filt_d_hz=g.filt_d_hz,
            )  # fmt: skip

    def update(
        self,
        rate_frd_rad_s: Vec3,
        rate_sp_frd_rad_s: Vec3,
        dt_s: float,
        *,
        saturated: tuple[bool, bool, bool] = (False, False, False),
    ) -> Vec3:
        """Return normalised torque (roll, pitch, yaw), each clamped to ±1."""
        r = self._roll.update(rate_sp_frd_rad_s[0], rate_frd_rad_s[0], dt_s, saturated=saturated[0])
        p = self._pitch.update(
            rate_sp_frd_rad_s[1], rate_frd_rad_s[1], dt_s, saturated=saturated[1]
        )
        y = self._yaw.update(rate_sp_frd_rad_s[2], rate_frd_rad_s[2], dt_s, saturated=saturated[2])
        out = (
            -1.0 if r < -1.0 else 1.0 if r > 1.0 else r,
            -1.0 if p < -1.0 else 1.0 if p > 1.0 else p,
            -1.0 if y < -1.0 else 1.0 if y > 1.0 else y,
        )
        self.torque_norm = out
        return out

    def reset(self) -> None:
        """Clear integrators and filters (on arming, on landing)."""
        self._roll.reset()
        self._pitch.reset()
        self._yaw.reset()
        self.torque_norm = (0.0, 0.0, 0.0)

    def relax_integrators(self) -> None:
        """Zero the integrators only (ArduCopter does this while landed)."""
        for pid in (self._roll, self._pitch, self._yaw):
            pid.reset(0.0)

    def status(self) -> RateControlStatus:
        """PID terms of the last update."""
        return RateControlStatus(self._roll.status(), self._pitch.status(), self._yaw.status())
