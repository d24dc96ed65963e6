"""Position/velocity Kalman filter, one decoupled 3-state filter per NED axis.

State per axis x = [p (m), v (m/s), b (m/s², accelerometer bias along the axis)], driven by the
IMU acceleration rotated to NED (prediction at 400 Hz):
    p' = v,  v' = a_meas - b + w_a,  b' = w_b
The mean is propagated every IMU step; the covariance is propagated in closed form only when a
measurement arrives (exact for this linear time-invariant model with white w_a, w_b), which keeps
the 400 Hz path to a handful of float operations. Measurements are scalar position or velocity.
Delayed measurements (GPS) are compared against the state stored at the measurement time in a
short history ring and the correction is applied to the current state (the standard
delayed-state approximation).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

HISTORY_S = 0.5
HISTORY_LEN = int(HISTORY_S * 400) + 8

# Layout of one axis' float64 array, and of the PositionFilter's (three axes, then the running
# correction sum pN pE pD vN vE vD and the history ring's head and length).
P, V, B, P00, P01, P02, P11, P12, P22, Q_A, Q_B, COV_TIME_US, REJECTS = range(13)
AXIS_SIZE = 13
CORR = 3 * AXIS_SIZE
HIST_HEAD, HIST_COUNT = CORR + 6, CORR + 7
PF_SIZE = CORR + 8


@njit(cache=True)
def axis_reset(k: np.ndarray, pos: float, vel: float, pos_var: float, vel_var: float,
               time_us: float) -> None:  # fmt: skip
    """Restart one axis at a known position/velocity with the given variances."""
    k[P], k[V], k[B] = pos, vel, 0.0
    k[P00], k[P01], k[P02] = pos_var, 0.0, 0.0
    k[P11], k[P12] = vel_var, 0.0
    k[P22] = 0.05**2
    k[COV_TIME_US] = time_us
    k[REJECTS] = 0.0


@njit(cache=True)
def axis_predict(k: np.ndarray, accel: float, dt_s: float) -> None:
    """Mean propagation with the measured acceleration (m/s²)."""
    a = accel - k[B]
    k[P] += (k[V] + 0.5 * a * dt_s) * dt_s
    k[V] += a * dt_s


@njit(cache=True)
def axis_propagate(k: np.ndarray, time_us: float) -> None:
    """Closed-form P ← F P Fᵀ + Q over the time since the last propagation."""
    T = (time_us - k[COV_TIME_US]) * 1e-6
    if T <= 0.0:
        return
    k[COV_TIME_US] = time_us
    T2 = T * T
    T3 = T2 * T
    # F = [[1, T, -T²/2], [0, 1, -T], [0, 0, 1]]
    p00, p01, p02, p11, p12, p22 = k[P00], k[P01], k[P02], k[P11], k[P12], k[P22]
    h = -0.5 * T2
    # rows of F P
    a00 = p00 + T * p01 + h * p02
    a01 = p01 + T * p11 + h * p12
    a02 = p02 + T * p12 + h * p22
    a11 = p11 - T * p12
    a12 = p12 - T * p22
    # (F P) Fᵀ
    n00 = a00 + T * a01 + h * a02
    n01 = a01 - T * a02
    n02 = a02
    n11 = a11 - T * a12
    n12 = a12
    n22 = p22
    qa, qb = k[Q_A], k[Q_B]
    T4 = T3 * T
    T5 = T4 * T
    n00 += qa * T3 / 3.0 + qb * T5 / 20.0
    n01 += qa * T2 / 2.0 + qb * T4 / 8.0
    n02 += -qb * T3 / 6.0
    n11 += qa * T + qb * T3 / 3.0
    n12 += -qb * T2 / 2.0
    n22 += qb * T
    k[P00], k[P01], k[P02], k[P11], k[P12], k[P22] = n00, n01, n02, n11, n12, n22


@njit(cache=True)
def axis_fuse(k: np.ndarray, index: int, innovation: float, noise_var: float,
              gate_sigma: float) -> tuple:  # fmt: skip
    """Scalar update of position (index 0) or velocity (1); returns (accepted, dp, dv)."""
    if index == 0:
        c0, c1, c2 = k[P00], k[P01], k[P02]
    else:
        c0, c1, c2 = k[P01], k[P11], k[P12]
    s = (c0 if index == 0 else c1) + noise_var
    if s <= 0.0 or not math.isfinite(innovation):
        return False, 0.0, 0.0
    if innovation * innovation > gate_sigma * gate_sigma * s and k[REJECTS] < 20.0:
        k[REJECTS] += 1.0
        return False, 0.0, 0.0
    k[REJECTS] = 0.0
    k0, k1, k2 = c0 / s, c1 / s, c2 / s
    k[P] += k0 * innovation
    k[V] += k1 * innovation
    k[B] += k2 * innovation
    # P ← P - K (H P)
    k[P00] -= k0 * c0
    k[P01] -= k0 * c1
    k[P02] -= k0 * c2
    k[P11] -= k1 * c1
    k[P12] -= k1 * c2
    k[P22] -= k2 * c2
    b = k[B]
    k[B] = max(-2.0, min(2.0, b))
    return True, k0 * innovation, k1 * innovation


@njit(cache=True)
def filter_predict(f: np.ndarray, hist: np.ndarray, time_us: float, an: float, ae: float,
                   ad: float, dt_s: float) -> None:  # fmt: skip
    """Propagate the three means and record the state (minus corrections) in the ring."""
    n, e, d = f[0:AXIS_SIZE], f[AXIS_SIZE : 2 * AXIS_SIZE], f[2 * AXIS_SIZE : CORR]
    axis_predict(n, an, dt_s)
    axis_predict(e, ae, dt_s)
    axis_predict(d, ad, dt_s)
    head = int(f[HIST_HEAD])
    r = hist[head]
    r[0] = time_us
    r[1] = n[P] - f[CORR]
    r[2] = e[P] - f[CORR + 1]
    r[3] = d[P] - f[CORR + 2]
    r[4] = n[V] - f[CORR + 3]
    r[5] = e[V] - f[CORR + 4]
    r[6] = d[V] - f[CORR + 5]
    f[HIST_HEAD] = (head + 1) % HISTORY_LEN
    if f[HIST_COUNT] < HISTORY_LEN:
        f[HIST_COUNT] += 1.0


@njit(cache=True)
def filter_state_at(f: np.ndarray, hist: np.ndarray, time_us: float, i: int) -> float:
    """Element i of (pN, pE, pD, vN, vE, vD) at or just before `time_us`, corrected since."""
    count = int(f[HIST_COUNT])
    head = int(f[HIST_HEAD])
    newest = (head - 1) % HISTORY_LEN
    if count == 0 or time_us >= hist[newest, 0]:
        axis = i % 3
        return f[axis * AXIS_SIZE + (P if i < 3 else V)]
    rec = (head - count) % HISTORY_LEN  # the oldest
    for j in range(count):
        r = (newest - j) % HISTORY_LEN
        if hist[r, 0] <= time_us:
            rec = r
            break
    return hist[rec, 1 + i] + f[CORR + i]


@njit(cache=True)
def filter_fuse(f: np.ndarray, hist: np.ndarray, axis: int, index: int, value: float,
                noise_var: float, time_us: float, delayed: bool,
                measured_at_us: float) -> bool:  # fmt: skip
    """Fuse a position (index 0) or velocity (1) of one axis (0 N, 1 E, 2 D)."""
    k = f[axis * AXIS_SIZE : (axis + 1) * AXIS_SIZE]
    axis_propagate(k, time_us)
    if not delayed:
        predicted = k[P] if index == 0 else k[V]
    else:
        predicted = filter_state_at(f, hist, measured_at_us, axis + 3 * index)
    ok, dp, dv = axis_fuse(k, index, value - predicted, noise_var, 5.0)
    if not ok:
        return False
    f[CORR + axis] += dp
    f[CORR + axis + 3] += dv
    return True


def _slot(index: int, doc: str) -> property:
    def get(self: AxisKalman) -> float:
        return float(self.k[index])

    def set_(self: AxisKalman, value: float) -> None:
        self.k[index] = value

    return property(get, set_, doc=doc)


class AxisKalman:
    """[p, v, b] filter for one axis (state in the float64 array `k`, layout above)."""

    __slots__ = ("k",)

    p = _slot(P, "Position (m).")
    v = _slot(V, "Velocity (m/s).")
    b = _slot(B, "Accelerometer bias along the axis (m/s²).")
    p00 = _slot(P00, "Position variance (m²).")
    p01 = _slot(P01, "Position-velocity covariance.")
    p02 = _slot(P02, "Position-bias covariance.")
    p11 = _slot(P11, "Velocity variance (m²/s²).")
    p12 = _slot(P12, "Velocity-bias covariance.")
    p22 = _slot(P22, "Bias variance.")
    q_a = _slot(Q_A, "Acceleration process noise density.")
    q_b = _slot(Q_B, "Bias process noise density.")

    def __init__(self, q_a: float, q_b: float, *, buf: np.ndarray | None = None) -> None:
        self.k = np.zeros(AXIS_SIZE) if buf is None else buf
        self.q_a, self.q_b = q_a, q_b
        self.reset(0.0, 0.0, pos_var=100.0, vel_var=25.0, time_us=0)

    @property
    def cov_time_us(self) -> int:
        """Time the covariance was last propagated to (µs)."""
        return int(self.k[COV_TIME_US])

    @property
    def rejects(self) -> int:
        """Consecutive gated-out measurements."""
        return int(self.k[REJECTS])

    def reset(
        self, pos: float, vel: float, *, pos_var: float, vel_var: float, time_us: int
    ) -> None:
        """Restart at a known position/velocity with the given variances."""
        axis_reset(self.k, float(pos), float(vel), float(pos_var), float(vel_var), float(time_us))

    def predict(self, accel: float, dt_s: float) -> None:
        """Mean propagation with the measured acceleration (m/s²)."""
        k = self.k
        a = accel - float(k[B])
        k[P] += (float(k[V]) + 0.5 * a * dt_s) * dt_s
        k[V] += a * dt_s

    def propagate_covariance(self, time_us: int) -> None:
        """Closed-form P ← F P Fᵀ + Q over the time since the last propagation."""
        axis_propagate(self.k, float(time_us))

    def fuse(
        self, index: int, innovation: float, noise_var: float, gate_sigma: float = 5.0
    ) -> tuple[float, float] | None:
        """Scalar update of position (index 0) or velocity (index 1) with a given innovation.

        Returns the (position, velocity) correction applied, or None (counting a rejection) when
        the innovation fails the gate; after 20 consecutive rejections the measurement is
        accepted anyway so the filter can't lock itself out.
        """
        ok, dp, dv = axis_fuse(self.k, int(index), float(innovation), float(noise_var),
                               float(gate_sigma))  # fmt: skip
        return (dp, dv) if ok else None


class PositionFilter:
    """Three AxisKalman filters (N, E, D) plus the state history for delayed fusion.

    The history stores each state minus the running sum of corrections made so far, so a past
    state "as corrected since" is `record + correction_sum_now` — O(1), no rewriting. All state
    is in the float64 array `f` (axes, corrections, ring index) and the ring `hist` (rows of
    time_us, pN, pE, pD, vN, vE, vD), which the Estimator's kernel updates in place.
    """

    __slots__ = ("axes", "f", "hist")

    def __init__(self, accel_noise: float, bias_noise: float, *,
                 buf: np.ndarray | None = None) -> None:  # fmt: skip
        self.f = np.zeros(PF_SIZE) if buf is None else buf
        self.hist = np.zeros((HISTORY_LEN, 7))
        qa, qb = accel_noise * accel_noise, bias_noise * bias_noise
        f = self.f
        self.axes = tuple(
            AxisKalman(qa, qb, buf=f[i * AXIS_SIZE : (i + 1) * AXIS_SIZE]) for i in range(3)
        )

    def set_noise(self, accel_noise: float, bias_noise: float) -> None:
        """Change process noise (m/s², m/s³)."""
        for ax in self.axes:
            ax.q_a, ax.q_b = accel_noise * accel_noise, bias_noise * bias_noise

    def clear_history(self) -> None:
        """Drop the history (after a reset of the state)."""
        self.f[CORR:PF_SIZE] = 0.0

    @property
    def history_len(self) -> int:
        """States recorded in the ring."""
        return int(self.f[HIST_COUNT])

    def predict(
        self, time_us: int, accel_ned_m_s2: tuple[float, float, float], dt_s: float
    ) -> None:
        """Propagate the means and record the state for delayed measurements."""
        a = accel_ned_m_s2
        filter_predict(self.f, self.hist, float(time_us), float(a[0]), float(a[1]),
                       float(a[2]), float(dt_s))  # fmt: skip

    def state_at(self, time_us: int) -> tuple[float, float, float, float, float, float]:
        """(pN, pE, pD, vN, vE, vD) at or just before `time_us`, with later corrections applied."""
        t = float(time_us)
        return tuple(filter_state_at(self.f, self.hist, t, i) for i in range(6))  # type: ignore[return-value]

    def fuse(self, axis: int, index: int, value: float, noise_var: float, *, time_us: int,
             measured_at_us: int | None = None) -> bool:  # fmt: skip
        """Fuse a position (index 0) or velocity (index 1) of one axis (0 N, 1 E, 2 D)."""
        delayed = measured_at_us is not None
        return filter_fuse(self.f, self.hist, int(axis), int(index), float(value),
                           float(noise_var), float(time_us), delayed,
                           float(measured_at_us) if delayed else 0.0)  # fmt: skip
