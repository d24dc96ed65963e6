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
from collections import deque

HISTORY_S = 0.5


class AxisKalman:
    """[p, v, b] filter for one axis."""

    __slots__ = (
        "b",
        "cov_time_us",
        "p",
        "p00", "p01", "p02", "p11", "p12", "p22",
        "q_a",
        "q_b",
        "rejects",
        "v",
    )  # fmt: skip

    def __init__(self, q_a: float, q_b: float) -> None:
        self.q_a, self.q_b = q_a, q_b
        self.reset(0.0, 0.0, pos_var=100.0, vel_var=25.0, time_us=0)

    def reset(
        self, pos: float, vel: float, *, pos_var: float, vel_var: float, time_us: int
    ) -> None:
        """Restart at a known position/velocity with the given variances."""
        self.p, self.v, self.b = pos, vel, 0.0
        self.p00, self.p01, self.p02 = pos_var, 0.0, 0.0
        self.p11, self.p12 = vel_var, 0.0
        self.p22 = 0.05**2
        self.cov_time_us = time_us
        self.rejects = 0

    def predict(self, accel: float, dt_s: float) -> None:
        """Mean propagation with the measured acceleration (m/s²)."""
        a = accel - self.b
        self.p += (self.v + 0.5 * a * dt_s) * dt_s
        self.v += a * dt_s

    def propagate_covariance(self, time_us: int) -> None:
        """Closed-form P ← F P Fᵀ + Q over the time since the last propagation."""
        T = (time_us - self.cov_time_us) * 1e-6
        if T <= 0.0:
            return
        self.cov_time_us = time_us
        T2 = T * T
        T3 = T2 * T
        # F = [[1, T, -T²/2], [0, 1, -T], [0, 0, 1]]
        p00, p01, p02, p11, p12, p22 = self.p00, self.p01, self.p02, self.p11, self.p12, self.p22
        h = -0.5 * T2
        # rows of F P
        a00 = p00 + T * p01 + h * p02
        a01 = p01 + T * p11 + h * p12
        a02 = p02 + T * p12 + h * p22
        a11 = p11 - T * p12
        a12 = p12 - T * p22
        a10 = p01 - T * p02
        # (F P) Fᵀ
        n00 = a00 + T * a01 + h * a02
        n01 = a01 - T * a02
        n02 = a02
        n11 = a11 - T * a12
        n12 = a12
        n22 = p22
        del a10
        qa, qb = self.q_a, self.q_b
        T4 = T3 * T
        T5 = T4 * T
        n00 += qa * T3 / 3.0 + qb * T5 / 20.0
        n01 += qa * T2 / 2.0 + qb * T4 / 8.0
        n02 += -qb * T3 / 6.0
        n11 += qa * T + qb * T3 / 3.0
        n12 += -qb * T2 / 2.0
        n22 += qb * T
        self.p00, self.p01, self.p02, self.p11, self.p12, self.p22 = n00, n01, n02, n11, n12, n22

    def fuse(
        self, index: int, innovation: float, noise_var: float, gate_sigma: float = 5.0
    ) -> tuple[float, float] | None:
        """Scalar update of position (index 0) or velocity (index 1) with a given innovation.

        Returns the (position, velocity) correction applied, or None (counting a rejection) when
        the innovation fails the gate; after 20 consecutive rejections the measurement is
        accepted anyway so the filter can't lock itself out.
        """
        if index == 0:
            c0, c1, c2 = self.p00, self.p01, self.p02
        else:
            c0, c1, c2 = self.p01, self.p11, self.p12
        s = (c0 if index == 0 else c1) + noise_var
        if s <= 0.0 or not math.isfinite(innovation):
            return None
        if innovation * innovation > gate_sigma * gate_sigma * s and self.rejects < 20:
            self.rejects += 1
            return None
        self.rejects = 0
        k0, k1, k2 = c0 / s, c1 / s, c2 / s
        self.p += k0 * innovation
        self.v += k1 * innovation
        self.b += k2 * innovation
        # P ← P - K (H P)
        self.p00 -= k0 * c0
        self.p01 -= k0 * c1
        self.p02 -= k0 * c2
        self.p11 -= k1 * c1
        self.p12 -= k1 * c2
        self.p22 -= k2 * c2
        self.b = max(-2.0, min(2.0, self.b))
        return (k0 * innovation, k1 * innovation)


class PositionFilter:
    """Three AxisKalman filters (N, E, D) plus the state history for delayed fusion.

    The history stores each state minus the running sum of corrections made so far, so a past
    state "as corrected since" is `record + correction_sum_now` — O(1), no rewriting.
    """

    __slots__ = ("_corr", "axes", "history")

    def __init__(self, accel_noise: float, bias_noise: float) -> None:
        qa, qb = accel_noise * accel_noise, bias_noise * bias_noise
        self.axes = (AxisKalman(qa, qb), AxisKalman(qa, qb), AxisKalman(qa, qb))
        self._corr = [0.0] * 6  # pN pE pD vN vE vD
        self.history: deque[tuple[int, float, float, float, float, float, float]] = deque(
            maxlen=int(HISTORY_S * 400) + 8
        )

    def set_noise(self, accel_noise: float, bias_noise: float) -> None:
        """Change process noise (m/s², m/s³)."""
        for ax in self.axes:
            ax.q_a, ax.q_b = accel_noise * accel_noise, bias_noise * bias_noise

    def clear_history(self) -> None:
        """Drop the history (after a reset of the state)."""
        self.history.clear()
        self._corr = [0.0] * 6

    def predict(
        self, time_us: int, accel_ned_m_s2: tuple[float, float, float], dt_s: float
    ) -> None:
        """Propagate the means and record the state for delayed measurements."""
        n, e, d = self.axes
        n.predict(accel_ned_m_s2[0], dt_s)
        e.predict(accel_ned_m_s2[1], dt_s)
        d.predict(accel_ned_m_s2[2], dt_s)
        c = self._corr
        self.history.append(
            (time_us, n.p - c[0], e.p - c[1], d.p - c[2], n.v - c[3], e.v - c[4], d.v - c[5])
        )

    def state_at(self, time_us: int) -> tuple[float, float, float, float, float, float]:
        """(pN, pE, pD, vN, vE, vD) at or just before `time_us`, with later corrections applied."""
        hist = self.history
        if not hist or time_us >= hist[-1][0]:
            n, e, d = self.axes
            return (n.p, e.p, d.p, n.v, e.v, d.v)
        rec = hist[0]
        for r in reversed(hist):
            if r[0] <= time_us:
                rec = r
                break
        c = self._corr
        return (
            rec[1] + c[0], rec[2] + c[1], rec[3] + c[2], rec[4] + c[3], rec[5] + c[4], rec[6] + c[5]
        )  # fmt: skip

    def fuse(self, axis: int, index: int, value: float, noise_var: float, *, time_us: int,
             measured_at_us: int | None = None) -> bool:  # fmt: skip
        """Fuse a position (index 0) or velocity (index 1) of one axis (0 N, 1 E, 2 D)."""
        kf = self.axes[axis]
        kf.propagate_covariance(time_us)
        if measured_at_us is None:
            predicted = kf.p if index == 0 else kf.v
        else:
            predicted = self.state_at(measured_at_us)[axis + 3 * index]
        corr = kf.fuse(index, value - predicted, noise_var)
        if corr is None:
            return False
        self._corr[axis] += corr[0]
        self._corr[axis + 3] += corr[1]
        return True
