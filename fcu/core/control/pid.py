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

import numpy as np
from numba import njit

from fcu.core.frozen_build import positional_builder

_TWO_PI = 2.0 * math.pi

# Layout of a PID's flat float64 state (gains first, then state), so numba kernels of the
# controllers that own PIDs update them in place in one call.
KP, KI, KD, FF, IMAX, FILT_T_HZ, FILT_E_HZ, FILT_D_HZ = 0, 1, 2, 3, 4, 5, 6, 7
ALPHA_DT, ALPHA_T, ALPHA_E, ALPHA_D = 8, 9, 10, 11  # blend factors cached for one dt
INTEGRAL, INITIALISED, TARGET_FILT, ERR_FILT, D_FILT, LAST_MEAS = 12, 13, 14, 15, 16, 17
MEAS, LAST_OUTPUT, P_TERM, D_TERM, FF_TERM, LIMITED = 18, 19, 20, 21, 22, 23
PID_SIZE = 24


@njit(cache=True)
def lowpass_alpha(cutoff_hz: float, dt_s: float) -> float:
    """First-order low-pass blend factor for one step (1.0 = filter off)."""
    if cutoff_hz <= 0.0:
        return 1.0
    rc = 1.0 / (_TWO_PI * cutoff_hz)
    return dt_s / (dt_s + rc)


@njit(cache=True)
def pid_clamp_integral(s: np.ndarray, value: float) -> None:
    """Integrator := value limited to ±IMAX (as max(-imax, min(imax, value)))."""
    imax = s[IMAX]
    v = value if value < imax else imax
    s[INTEGRAL] = v if v > -imax else -imax


@njit(cache=True)
def pid_reset(s: np.ndarray, integrator: float) -> None:
    """Forget filter and derivative history; set the integrator (clamped to ±imax)."""
    pid_clamp_integral(s, integrator)
    for k in range(INITIALISED, PID_SIZE):
        s[k] = 0.0


@njit(cache=True)
def pid_step(s: np.ndarray, target: float, measurement: float, dt_s: float,
             saturated: bool) -> float:  # fmt: skip
    """One AC_PID update of the PID stored in `s` (layout above); returns the output."""
    if not (
        math.isfinite(target) and math.isfinite(measurement) and math.isfinite(dt_s)
        and dt_s > 0.0
    ):  # fmt: skip
        return s[LAST_OUTPUT]
    if s[INITIALISED] == 0.0:
        s[INITIALISED] = 1.0
        target_filt = target
        s[TARGET_FILT] = target
        err = target - measurement
        s[ERR_FILT] = err
        s[LAST_MEAS] = measurement
        d_filt = 0.0
        s[D_FILT] = 0.0
    else:
        if dt_s != s[ALPHA_DT]:  # the loop rate is fixed: recompute only on a change
            s[ALPHA_DT] = dt_s
            s[ALPHA_T] = lowpass_alpha(s[FILT_T_HZ], dt_s)
            s[ALPHA_E] = lowpass_alpha(s[FILT_E_HZ], dt_s)
            s[ALPHA_D] = lowpass_alpha(s[FILT_D_HZ], dt_s)
        target_filt = s[TARGET_FILT]
        target_filt += s[ALPHA_T] * (target - target_filt)
        s[TARGET_FILT] = target_filt
        err = s[ERR_FILT]
        err += s[ALPHA_E] * ((target_filt - measurement) - err)
        s[ERR_FILT] = err
        meas_rate = (measurement - s[LAST_MEAS]) / dt_s
        s[LAST_MEAS] = measurement
        d_filt = s[D_FILT]
        d_filt += s[ALPHA_D] * (-meas_rate - d_filt)
        s[D_FILT] = d_filt
    s[MEAS] = measurement
    ki = s[KI]
    if ki > 0.0:
        delta = ki * err * dt_s
        integral = s[INTEGRAL]
        # only shrink while saturated (AC_PID limit flag)
        if not saturated or delta * integral < 0.0:
            pid_clamp_integral(s, integral + delta)
        integral = s[INTEGRAL]
    else:
        integral = 0.0
        s[INTEGRAL] = 0.0
    s[LIMITED] = 1.0 if saturated else 0.0
    p_term = s[KP] * err
    d_term = s[KD] * d_filt
    ff_term = s[FF] * target_filt
    s[P_TERM] = p_term
    s[D_TERM] = d_term
    s[FF_TERM] = ff_term
    out = p_term + integral + d_term + ff_term
    s[LAST_OUTPUT] = out
    return out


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


_build_pid_status = positional_builder(PidStatus)


def pid_status(s: np.ndarray) -> PidStatus:
    """PidStatus of the PID stored in `s` (one `tolist`, no dataclass __init__: the 50 Hz
    internals snapshot builds seven of these)."""
    return pid_status_at(s.tolist(), 0)


#: The PidStatus fields' indices in a PID state array, in field order: a buffer gathered with
#: these (`numpy.take`) holds a PidStatus in 9 consecutive numbers (`pid_status_from`).
PID_STATUS_INDEX = (TARGET_FILT, MEAS, ERR_FILT, P_TERM, INTEGRAL, D_TERM, FF_TERM, LAST_OUTPUT,
                    LIMITED)  # fmt: skip


def pid_status_from(w: list, k: int) -> PidStatus:
    """PidStatus from the 9 numbers at `w[k:k + 9]` (gathered with PID_STATUS_INDEX)."""
    return _build_pid_status(w[k], w[k + 1], w[k + 2], w[k + 3], w[k + 4], w[k + 5], w[k + 6],
                             w[k + 7], w[k + 8] != 0.0)  # fmt: skip


def pid_status_at(v: list, o: int) -> PidStatus:
    """PidStatus of the PID whose state starts at index `o` of `v` (a `tolist` of a buffer
    holding several: the internals snapshot reads each kernel buffer once)."""
    return _build_pid_status(v[o + TARGET_FILT], v[o + MEAS], v[o + ERR_FILT], v[o + P_TERM],
                             v[o + INTEGRAL], v[o + D_TERM], v[o + FF_TERM], v[o + LAST_OUTPUT],
                             v[o + LIMITED] != 0.0)  # fmt: skip


def _gain_property(index: int, doc: str, *, drops_alphas: bool = False) -> property:
    def get(self: Pid) -> float:
        return float(self.s[index])

    def set_(self: Pid, value: float) -> None:
        self.s[index] = value
        if drops_alphas:
            self.s[ALPHA_DT] = -1.0

    return property(get, set_, doc=doc)


class Pid:
    """Single-axis PID; pure, one instance per loop axis.

    State lives in the float64 array `s` (layout: the module's index constants) so that the
    controllers' numba kernels can run several PIDs in one call; `update` is one kernel call.
    """

    __slots__ = ("s",)

    kp = _gain_property(KP, "Proportional gain.")
    ki = _gain_property(KI, "Integral gain (per s).")
    kd = _gain_property(KD, "Derivative gain (s).")
    ff = _gain_property(FF, "Feed-forward gain on the filtered target.")
    imax = _gain_property(IMAX, "Integrator limit (output units).")
    # Filter cut-offs (Hz, 0 = off); setting one drops the cached blend factors.
    filt_t_hz = _gain_property(FILT_T_HZ, "Target filter (Hz, 0 off).", drops_alphas=True)
    filt_e_hz = _gain_property(FILT_E_HZ, "Error filter (Hz, 0 off).", drops_alphas=True)
    filt_d_hz = _gain_property(FILT_D_HZ, "Derivative filter (Hz, 0 off).", drops_alphas=True)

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
        self.s = np.zeros(PID_SIZE)
        s = self.s
        s[ALPHA_T] = s[ALPHA_E] = s[ALPHA_D] = 1.0
        self._put_gains(kp, ki, kd, ff, imax, filt_t_hz, filt_e_hz, filt_d_hz)
        self.reset()

    def _put_gains(self, kp: float, ki: float, kd: float, ff: float, imax: float,
                   filt_t_hz: float, filt_e_hz: float, filt_d_hz: float) -> None:  # fmt: skip
        s = self.s
        s[KP], s[KI], s[KD], s[FF], s[IMAX] = kp, ki, kd, ff, imax
        s[FILT_T_HZ], s[FILT_E_HZ], s[FILT_D_HZ] = filt_t_hz, filt_e_hz, filt_d_hz
        s[ALPHA_DT] = -1.0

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
        self._put_gains(kp, ki, kd, ff, imax, filt_t_hz, filt_e_hz, filt_d_hz)
        pid_clamp_integral(self.s, float(self.s[INTEGRAL]))

    def reset(self, integrator: float = 0.0) -> None:
        """Forget filter and derivative history; set the integrator (clamped to ±imax)."""
        pid_reset(self.s, float(integrator))

    @property
    def integrator(self) -> float:
        """Current integral term (output units)."""
        return float(self.s[INTEGRAL])

    def update(
        self, target: float, measurement: float, dt_s: float, *, saturated: bool = False
    ) -> float:
        """One step; returns the output. `saturated`: the actuator is at a limit this cycle."""
        return pid_step(self.s, float(target), float(measurement), float(dt_s), bool(saturated))

    def status(self) -> PidStatus:
        """Terms of the last update."""
        return pid_status(self.s)
