"""Gesture classifier: hand observations over time -> one debounced, smoothed `GestureState`.

Per-frame finger counts flicker (motion blur, a finger at the contour's edge). A count becomes
the gesture only when it wins N of the last M frames (N-of-M debouncing); the hand's centre,
size and tilt are low-pass filtered with a time constant (first-order, dt from the frame
timestamps, so the behaviour does not depend on frame rate). Pure: time comes in with each
observation (`time_us`), no wall clock.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

from gcs.gesture.detector import HandObservation

NO_GESTURE = -1


@dataclass(frozen=True, slots=True)
class ClassifierConfig:
    """Debounce and smoothing settings."""

    window_m: int = 7  # M: frames considered
    votes_n: int = 5  # N: frames that must agree
    min_confidence: float = 0.4  # observations below this count as "no hand"
    smooth_tau_s: float = 0.12  # low-pass time constant of centre/size/tilt

    def __post_init__(self) -> None:
        if not 1 <= self.votes_n <= self.window_m:
            raise ValueError(f"need 1 <= votes_n <= window_m, got {self.votes_n}/{self.window_m}")
        if self.smooth_tau_s < 0 or not 0 <= self.min_confidence <= 1:
            raise ValueError("smooth_tau_s must be >= 0 and min_confidence in [0, 1]")


@dataclass(frozen=True, slots=True)
class GestureState:
    """The classifier's view at `time_us`: which gesture, for how long, and where the hand is."""

    time_us: int
    gesture: int  # finger count 0..5 that won the vote, or NO_GESTURE
    held_s: float  # how long `gesture` has been the debounced gesture
    hand_visible: bool  # a confident hand in this frame
    lost_s: float  # time since the last confident hand (0 while visible; inf if never seen)
    centre_norm: tuple[float, float]  # smoothed, see detector
    size_norm: float
    tilt_rad: float
    confidence: float


class GestureClassifier:
    """Stateful N-of-M debouncer + low-pass filter. Feed it every frame, in time order."""

    def __init__(self, config: ClassifierConfig | None = None) -> None:
        self.config = config or ClassifierConfig()
        self.reset()

    def reset(self) -> None:
        """Forget history (e.g. after a new calibration)."""
        self._votes: deque[int] = deque(maxlen=self.config.window_m)
        self._gesture = NO_GESTURE
        self._since_us: int | None = None
        self._last_time_us: int | None = None
        self._last_seen_us: int | None = None
        self._centre = (0.0, 0.0)
        self._size = 0.0
        self._tilt = 0.0
        self._have_pose = False

    def update(self, obs: HandObservation, time_us: int) -> GestureState:
        """Add one frame's observation taken at `time_us` (monotonic) and return the state."""
        if self._last_time_us is not None and time_us < self._last_time_us:
            raise ValueError(f"time went backwards: {time_us} < {self._last_time_us} us")
        dt_s = 0.0 if self._last_time_us is None else (time_us - self._last_time_us) * 1e-6
        self._last_time_us = time_us
        visible = bool(obs.found and obs.confidence >= self.config.min_confidence)
        self._votes.append(obs.fingers if visible else NO_GESTURE)
        winner = self._winner()
        if winner is not None and winner != self._gesture:
            self._gesture = winner
            self._since_us = time_us
        if self._since_us is None:
            self._since_us = time_us
        if visible:
            self._last_seen_us = time_us
            self._filter(obs, dt_s)
        lost_s = math.inf if self._last_seen_us is None else (time_us - self._last_seen_us) * 1e-6
        return GestureState(
            time_us=time_us,
            gesture=self._gesture,
            held_s=(time_us - self._since_us) * 1e-6,
            hand_visible=visible,
            lost_s=lost_s,
            centre_norm=self._centre,
            size_norm=self._size,
            tilt_rad=self._tilt,
            confidence=float(obs.confidence) if visible else 0.0,
        )

    def _winner(self) -> int | None:
        counts: dict[int, int] = {}
        for v in self._votes:
            counts[v] = counts.get(v, 0) + 1
        best = max(counts, key=counts.__getitem__)
        return best if counts[best] >= self.config.votes_n else None

    def _filter(self, obs: HandObservation, dt_s: float) -> None:
        if not self._have_pose:
            self._centre, self._size, self._tilt = obs.centre_norm, obs.size_norm, obs.tilt_rad
            self._have_pose = True
            return
        tau = self.config.smooth_tau_s
        a = 1.0 if tau == 0 else 1.0 - math.exp(-dt_s / tau)
        cx, cy = self._centre
        self._centre = (cx + a * (obs.centre_norm[0] - cx), cy + a * (obs.centre_norm[1] - cy))
        self._size += a * (obs.size_norm - self._size)
        self._tilt += a * (obs.tilt_rad - self._tilt)
