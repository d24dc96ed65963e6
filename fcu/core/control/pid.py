"""PID with ArduPilot AC_PID semantics, for every loop in the fcu.

- NaN/inf target or measurement: ignored, the last output is returned (a bad sample never
  reaches the motors).
- Target, error and derivative low-pass filters in Hz (0 = off). D acts on the measurement
  (no derivative kick when the setpoint steps); its sign matches D on error for a still target.
- Feed-forward on the (filtered) target.
- Integrator clamped to ±imax and, while the actuator reports saturation, only allowed to shrink.
Units are whatever the loop uses: output = kp·e + ki·∫e dt − kd·d(meas)/dt + ff·target.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

_TWO_PI = 2.0 * math.pi


def lowpass_alpha(cutoff_hz: float, dt_s: float) -> float:
    """First-order low-pass blend factor for one step (1.0 = filter off)."""
    if cutoff_hz <= 0.0:
        return 1.0
    rc = 1.0 / (_TWO_PI * cutoff_hz)
    return dt_s / (dt_s + rc)


@dataclass(frozen=True, slots=True)
class PidStatus:
    """One PID's state after its last update, for logs and tuning plots."""

    target: float
    actual: float
    error: float
    p: float
    i: float
    d: float
    ff: float
    output: float
    limited: bool


class Pid:
    """Single-axis PID; pure, one instance per loop axis."""

    __slots__ = (
        "_alpha_d",
        "_alpha_dt_s",
        "_alpha_e",
        "_alpha_t",
        "_d_filt",
        "_d_term",
        "_err_filt",
        "_ff_term",
        "_filt_d_hz",
        "_filt_e_hz",
        "_filt_t_hz",
        "_initialised",
        "_integral",
        "_last_meas",
        "_last_output",
        "_limited",
        "_meas",
        "_p_term",
        "_target_filt",
        "ff",
        "imax",
        "kd",
        "ki",
        "kp",
    )

    def __init__(
        self,
        kp: float = 0.0,
        ki: float = 0.0,
        kd: float = 0.0,
        *,
        ff: float = 0.0,
        imax: float = math.inf,
        filt_t_hz: float = 0.0,
        filt_e_hz: float = 0.0,
        filt_d_hz: float = 0.0,
    ) -> None:
        self.kp, self.ki, self.kd, self.ff = kp, ki, kd, ff
        self.imax = imax
        self.filt_t_hz, self.filt_e_hz, self.filt_d_hz = filt_t_hz, filt_e_hz, filt_d_hz
        self._alpha_dt_s = -1.0  # filter blend factors cached for this dt (recomputed on change)
        self._alpha_t = self._alpha_e = self._alpha_d = 1.0
        self.reset()

    def set_gains(
        self,
        kp: float,
        ki: float,
        kd: float,
        *,
        ff: float = 0.0,
        imax: float = math.inf,
        filt_t_hz: float = 0.0,
        filt_e_hz: float = 0.0,
        filt_d_hz: float = 0.0,
    ) -> None:
        """Change gains without touching the state (the integrator is re-clamped)."""
        self.kp, self.ki, self.kd, self.ff = kp, ki, kd, ff
        self.imax = imax
        self.filt_t_hz, self.filt_e_hz, self.filt_d_hz = filt_t_hz, filt_e_hz, filt_d_hz
        self._alpha_dt_s = -1.0
        self._integral = max(-imax, min(imax, self._integral))

    def reset(self, integrator: float = 0.0) -> None:
        """Forget filter and derivative history; set the integrator (clamped to ±imax)."""
        self._integral = max(-self.imax, min(self.imax, integrator))
        self._initialised = False
        self._target_filt = 0.0
        self._err_filt = 0.0
        self._d_filt = 0.0
        self._last_meas = 0.0
        self._meas = 0.0
        self._last_output = 0.0
        self._p_term = 0.0
        self._d_term = 0.0
        self._ff_term = 0.0
        self._limited = False

    # Filter cut-offs (Hz, 0 = off); setting one drops the cached blend factors.
    @property
    def filt_t_hz(self) -> float:
        return self._filt_t_hz

    @filt_t_hz.setter
    def filt_t_hz(self, hz: float) -> None:
        self._filt_t_hz = hz
        self._alpha_dt_s = -1.0

    @property
    def filt_e_hz(self) -> float:
        return self._filt_e_hz

    @filt_e_hz.setter
    def filt_e_hz(self, hz: float) -> None:
        self._filt_e_hz = hz
        self._alpha_dt_s = -1.0

    @property
    def filt_d_hz(self) -> float:
        return self._filt_d_hz

    @filt_d_hz.setter
    def filt_d_hz(self, hz: float) -> None:
        self._filt_d_hz = hz
        self._alpha_dt_s = -1.0

    @property
    def integrator(self) -> float:
        """Current integral term (output units)."""
        return self._integral

    def update(
        self, target: float, measurement: float, dt_s: float, *, saturated: bool = False
    ) -> float:
        """One step; returns the output. `saturated`: the actuator is at a limit this cycle."""
        isfinite = math.isfinite
        if not (isfinite(target) and isfinite(measurement) and isfinite(dt_s) and dt_s > 0.0):
            return self._last_output
        if not self._initialised:
            self._initialised = True
            target_filt = self._target_filt = target
            err = self._err_filt = target - measurement
            self._last_meas = measurement
            d_filt = self._d_filt = 0.0
        else:
            if dt_s != self._alpha_dt_s:  # the loop rate is fixed: recompute only on a change
                self._alpha_dt_s = dt_s
                self._alpha_t = lowpass_alpha(self._filt_t_hz, dt_s)
                self._alpha_e = lowpass_alpha(self._filt_e_hz, dt_s)
                self._alpha_d = lowpass_alpha(self._filt_d_hz, dt_s)
            target_filt = self._target_filt
            target_filt += self._alpha_t * (target - target_filt)
            self._target_filt = target_filt
            err = self._err_filt
            err += self._alpha_e * ((target_filt - measurement) - err)
            self._err_filt = err
            meas_rate = (measurement - self._last_meas) / dt_s
            self._last_meas = measurement
            d_filt = self._d_filt
            d_filt += self._alpha_d * (-meas_rate - d_filt)
            self._d_filt = d_filt
        self._meas = measurement
        ki = self.ki
        if ki > 0.0:
            delta = ki * err * dt_s
            integral = self._integral
            # only shrink while saturated (AC_PID limit flag)
            if not saturated or delta * integral < 0.0:
                imax = self.imax
                integral = max(-imax, min(imax, integral + delta))
                self._integral = integral
        else:
            integral = self._integral = 0.0
        self._limited = saturated
        p_term = self._p_term = self.kp * err
        d_term = self._d_term = self.kd * d_filt
        ff_term = self._ff_term = self.ff * target_filt
        out = p_term + integral + d_term + ff_term
        self._last_output = out
        return out

    def status(self) -> PidStatus:
        """Terms of the last update."""
        return PidStatus(
            target=self._target_filt,
            actual=self._meas,
            error=self._err_filt,
            p=self._p_term,
            i=self._integral,
            d=self._d_term,
            ff=self._ff_term,
            output=self._last_output,
            limited=self._limited,
        )
