"""Body-rate loop: rad/s error (FRD) -> normalised torque (-1..1 per axis). No I/O.

Normalised torque follows ArduCopter's roll/pitch/yaw "in" values: 1.0 on roll means the mixer
applies a ±0.5 thrust-fraction differential across the frame (see `mixer`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from fcu.core.control.pid import Pid, PidStatus, pid_reset, pid_status, pid_step
from fcu.core.frozen_build import positional_builder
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


_build_rate_status = positional_builder(RateControlStatus)


@njit(cache=True)
def _unit(v: float) -> float:
    return -1.0 if v < -1.0 else 1.0 if v > 1.0 else v


@njit(cache=True)
def rate_step(roll: np.ndarray, pitch: np.ndarray, yaw: np.ndarray, torque: np.ndarray,
              sp_x: float, sp_y: float, sp_z: float, rate_x: float, rate_y: float,
              rate_z: float, dt_s: float, sat_roll: bool, sat_pitch: bool,
              sat_yaw: bool) -> None:  # fmt: skip
    """Three PID arrays (pid layout) on body rates; normalised torque (±1) into `torque`."""
    torque[0] = _unit(pid_step(roll, sp_x, rate_x, dt_s, sat_roll))
    torque[1] = _unit(pid_step(pitch, sp_y, rate_y, dt_s, sat_pitch))
    torque[2] = _unit(pid_step(yaw, sp_z, rate_z, dt_s, sat_yaw))


@njit(cache=True)
def rate_relax(roll: np.ndarray, pitch: np.ndarray, yaw: np.ndarray) -> None:
    """Zero the three integrators (and filter history), as `Pid.reset(0.0)`."""
    pid_reset(roll, 0.0)
    pid_reset(pitch, 0.0)
    pid_reset(yaw, 0.0)


class RateController:
    """Three AC_PID-style loops on body rates."""

    __slots__ = ("_pitch", "_roll", "_yaw", "torque")

    def __init__(self, roll: RateGains, pitch: RateGains, yaw: RateGains) -> None:
        self._roll, self._pitch, self._yaw = Pid(), Pid(), Pid()
        self.set_gains(roll, pitch, yaw)
        self.torque = np.zeros(3)  # last normalised torque (roll, pitch, yaw)

    @property
    def pids(self) -> tuple[Pid, Pid, Pid]:
        """The roll, pitch and yaw PIDs."""
        return self._roll, self._pitch, self._yaw

    @property
    def pid_arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The roll, pitch and yaw PID state arrays (for the fused output kernel)."""
        return self._roll.s, self._pitch.s, self._yaw.s

    @property
    def torque_norm(self) -> Vec3:
        """Normalised torque (roll, pitch, yaw) of the last update."""
        return tuple(self.torque.tolist())  # type: ignore[return-value]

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
        sp, r = rate_sp_frd_rad_s, rate_frd_rad_s
        rate_step(self._roll.s, self._pitch.s, self._yaw.s, self.torque, float(sp[0]),
                  float(sp[1]), float(sp[2]), float(r[0]), float(r[1]), float(r[2]),
                  float(dt_s), bool(saturated[0]), bool(saturated[1]),
                  bool(saturated[2]))  # fmt: skip
        return self.torque_norm

    def reset(self) -> None:
        """Clear integrators and filters (on arming, on landing)."""
        self._roll.reset()
        self._pitch.reset()
        self._yaw.reset()
        self.torque[:] = 0.0

    def relax_integrators(self) -> None:
        """Zero the integrators only (ArduCopter does this while landed)."""
        rate_relax(self._roll.s, self._pitch.s, self._yaw.s)

    def status(self) -> RateControlStatus:
        """PID terms of the last update."""
        return _build_rate_status(pid_status(self._roll.s), pid_status(self._pitch.s),
                                  pid_status(self._yaw.s))  # fmt: skip
