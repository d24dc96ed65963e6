"""Flight metrics: pure functions over recorded arrays (no I/O, no simulation).

Why: a sweep compares runs by a few numbers; each is defined here once, on plain numpy arrays,
so it can be tested on synthetic signals with known answers. Units are SI (m, m/s, s, J) and
degrees only where the name says `_deg`. Positions are NED in metres relative to home; a NaN
target row means "no target set yet" and is left out of tracking statistics.
"""

from __future__ import annotations

import math

import numpy as np

#: Names of the metrics `flight_metrics` returns, in table order.
METRIC_NAMES = (
    "crash",
    "crash_reason",
    "track_rms_3d_m",
    "track_rms_vert_m",
    "overshoot_pct",
    "settling_time_s",
    "energy_j",
    "max_tilt_deg",
    "max_speed_m_s",
    "final_dist_m",
    "flight_time_s",
)


def tracking_rms_m(pos_ned_m: np.ndarray, target_ned_m: np.ndarray) -> tuple[float, float]:
    """(3D, vertical) RMS of true position minus target, m, over rows with a target.

    3D: sqrt(mean(|p - p_sp|^2)); vertical: sqrt(mean((p_d - p_sp_d)^2)). NaN when no row has
    a target. `pos_ned_m` and `target_ned_m` are (n, 3).
    """
    ok = np.all(np.isfinite(target_ned_m), axis=1)
    if not np.any(ok):
        return math.nan, math.nan
    err = pos_ned_m[ok] - target_ned_m[ok]
    rms_3d = float(np.sqrt(np.mean(np.sum(err * err, axis=1))))
    rms_v = float(np.sqrt(np.mean(err[:, 2] ** 2)))
    return rms_3d, rms_v


def overshoot_pct(signal: np.ndarray, start: float, target: float) -> float:
    """Peak excursion past the target, as % of the step size |target - start|.

    max(0, max over samples of (s - target) * sign(target - start)) / |target - start| * 100.
    0 for a response that never passes the target; NaN for a zero-size step or no samples.
    """
    size = target - start
    if size == 0.0 or signal.size == 0:
        return math.nan
    past = (signal - target) * math.copysign(1.0, size)
    return float(max(0.0, float(np.max(past))) / abs(size) * 100.0)


def settling_time_s(
    time_s: np.ndarray,
    signal: np.ndarray,
    start: float,
    target: float,
    t0_s: float,
    *,
    band_frac: float = 0.02,
    band_min: float = 0.0,
) -> float:
    """Time from the step command `t0_s` until the signal stays inside the settling band.

    Band half-width = max(band_frac * |target - start|, band_min) around `target` (2 % of the
    step by default; `band_min` keeps sensor-noise-limited responses from never settling).
    The settling instant is the first sample after which every later sample is inside the
    band; 0 if always inside; NaN if the last sample is outside (not settled yet).
    """
    if signal.size == 0:
        return math.nan
    band = max(band_frac * abs(target - start), band_min)
    outside = np.abs(signal - target) > band
    if outside[-1]:
        return math.nan
    idx = np.flatnonzero(outside)
    if idx.size == 0:
        return max(0.0, float(time_s[0]) - t0_s)
    return float(time_s[idx[-1] + 1]) - t0_s


def final_value(time_s: np.ndarray, signal: np.ndarray, *, tail_s: float = 1.0) -> float:
    """Steady-state value of a response: the mean of its samples in the last `tail_s` seconds."""
    if signal.size == 0:
        return math.nan
    tail = time_s >= time_s[-1] - tail_s
    return float(np.mean(signal[tail]))


def energy_j(time_s: np.ndarray, power_w: np.ndarray) -> float:
    """Battery energy drawn, J: the trapezoidal integral of V * I over time (I > 0 = drawing)."""
    if time_s.size < 2:
        return 0.0
    return float(np.sum(0.5 * (power_w[1:] + power_w[:-1]) * np.diff(time_s)))


def tilt_deg(q_wxyz: np.ndarray) -> np.ndarray:
    """Angle between body down (FRD z) and world down, degrees, per row of (n, 4) quaternions.

    cos(tilt) = R[2, 2] = 1 - 2 (x^2 + y^2) for a unit quaternion rotating body -> world.
    """
    x, y = q_wxyz[:, 1], q_wxyz[:, 2]
    c = np.clip(1.0 - 2.0 * (x * x + y * y), -1.0, 1.0)
    return np.degrees(np.arccos(c))


def max_speed_m_s(vel_ned_m_s: np.ndarray) -> float:
    """Largest ground-truth speed |v|, m/s (0 for no samples)."""
    if vel_ned_m_s.size == 0:
        return 0.0
    return float(np.sqrt(np.max(np.sum(vel_ned_m_s * vel_ned_m_s, axis=1))))


def impact_speed_m_s(vel_ned_m_s: np.ndarray, on_ground: np.ndarray) -> float:
    """Largest speed at a touchdown (a sample on the ground after one in the air), m/s.

    The speed is taken on the last airborne sample before contact. 0 when no touchdown.
    """
    if on_ground.size < 2:
        return 0.0
    touch = np.flatnonzero(on_ground[1:] & ~on_ground[:-1])
    if touch.size == 0:
        return 0.0
    v = vel_ned_m_s[touch]
    return float(np.sqrt(np.max(np.sum(v * v, axis=1))))


def crash_reason(
    max_tilt: float,
    impact_speed: float,
    divergences: int,
    *,
    tilt_limit_deg: float,
    impact_limit_m_s: float,
) -> str:
    """Why the run counts as a crash ("" if it does not).

    A crash is any of: the physics diverged (the sim's reset-to-spawn guard fired), the tilt
    exceeded `tilt_limit_deg` (60° by default: a quad past that is falling, not flying), or a
    touchdown faster than `impact_limit_m_s` (3 m/s by default; ArduCopter lands at 0.5 m/s).
    """
    reasons = []
    if divergences > 0:
        reasons.append("diverged")
    if max_tilt > tilt_limit_deg:
        reasons.append("tilt")
    if impact_speed > impact_limit_m_s:
        reasons.append("impact")
    return "+".join(reasons)


def flight_time_s(time_s: np.ndarray, on_ground: np.ndarray) -> float:
    """Time spent off the ground, s: sample period x number of airborne samples."""
    if time_s.size < 2:
        return 0.0
    dt = float(time_s[1] - time_s[0])
    return float(np.count_nonzero(~on_ground)) * dt


def final_distance_m(pos_ned_m: np.ndarray, target_ned_m: np.ndarray) -> float:
    """Distance from the last position to the last target, m (NaN without a target)."""
    if pos_ned_m.size == 0 or not np.all(np.isfinite(target_ned_m[-1])):
        return math.nan
    return float(np.linalg.norm(pos_ned_m[-1] - target_ned_m[-1]))


def wrap_pi(angle_rad: np.ndarray) -> np.ndarray:
    """Angles wrapped to [-pi, pi)."""
    return (angle_rad + np.pi) % (2.0 * np.pi) - np.pi


def yaw_rad(q_wxyz: np.ndarray) -> np.ndarray:
    """Heading (NED yaw, 0 = north, + clockwise seen from above), rad, per quaternion row."""
    w, x, y, z = q_wxyz[:, 0], q_wxyz[:, 1], q_wxyz[:, 2], q_wxyz[:, 3]
    return np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
