"""Straight-line target generator for GUIDED go-to, AUTO legs and RTL legs.

Moves a target point from `start` to `dest` (NED m) along the line with a jerk-limited
("S-curve") speed profile, as ArduCopter shapes its position targets (PSC_JERK_XY/Z with the
WPNAV accelerations): speed limited by the horizontal and vertical limits along the line's
direction, acceleration by `accel_m_s2`, its rate of change by `jerk_m_s3`, and braking so it
stops at the destination with speed and acceleration both reaching zero there. A trapezoidal
profile (acceleration switching from +a to -a at once) asks the vehicle for a lean reversal it
cannot fly in zero time: a 2 m GUIDED step overshot by 9-22 %; jerk-limited, the acceleration
feed-forward stays flyable.

Each step picks the jerk (+J, 0 or -J, or the exact value that lands on a limit) from two
time-optimal switching rules, whichever asks for less: the speed rule (reach the cruise speed
with zero acceleration: switch when v + a|a|/2J crosses it) and the distance rule (keep going
only while a jerk-limited stop from the next state still fits in the distance left,
`stop_distance_m`). The limits can change in flight (DO_CHANGE_SPEED) and the target can be
brought to a smooth stop and restarted (DO_PAUSE_CONTINUE); a new leg can start with the speed
the previous one had (`v0_m_s`), so a stream of position targets does not restart from rest at
every message. Within a millimetre of the destination, at under a millimetre per second and with
the acceleration all but zero, the target snaps to rest there.
"""

from __future__ import annotations

import math

from fcu.core.geometry import Vec3

#: within this distance of the destination (m), under this speed (m/s) and with the acceleration
#: within one step's jerk of zero, the target rests there
ARRIVE_M = 1e-3
ARRIVE_M_S = 1e-3


def stop_distance_m(v: float, a: float, jerk: float, accel: float) -> float:
    """Distance (m) a jerk-limited stop covers from speed `v` >= 0 and acceleration `a`.

    The stop ramps the acceleration down at `jerk` to at most `accel` of deceleration (less
    when the speed is low), holds it, and ramps it back to zero as the speed reaches zero.
    """
    if a < 0.0 and v <= a * a / (2.0 * jerk):
        # already braking hard enough: ramping the deceleration out alone stops the target
        disc = max(0.0, a * a - 2.0 * jerk * v)
        t = (-a - math.sqrt(disc)) / jerk
        return max(0.0, t * (v + t * (0.5 * a + t * jerk / 6.0)))
    peak = math.sqrt(jerk * v + 0.5 * a * a)  # deceleration of a stop that never holds it
    if peak > accel:
        peak = accel
    if peak <= 0.0:
        return 0.0
    t1 = (a + peak) / jerk  # acceleration a -> -peak
    v1 = v + t1 * (a - 0.5 * jerk * t1)
    d1 = t1 * (v + t1 * (0.5 * a - t1 * jerk / 6.0))
    v3 = peak * peak / (2.0 * jerk)  # speed the final ramp -peak -> 0 takes away
    t2 = max(0.0, (v1 - v3) / peak)  # holding -peak
    d2 = t2 * (v1 - 0.5 * peak * t2)
    v2 = v1 - peak * t2
    t3 = peak / jerk
    d3 = t3 * (v2 + t3 * (-0.5 * peak + t3 * jerk / 6.0))
    return d1 + d2 + d3


def _line_speed(direction: Vec3, speed_xy: float, speed_up: float, speed_dn: float) -> float:
    h = math.hypot(direction[0], direction[1])
    vz = direction[2]
    limit = math.inf
    if h > 1e-6:
        limit = speed_xy / h
    if vz < -1e-6:
        limit = min(limit, speed_up / -vz)
    elif vz > 1e-6:
        limit = min(limit, speed_dn / vz)
    return max(0.1, limit if math.isfinite(limit) else speed_xy)


class LineTrack:
    """Target moving along a segment; `advance(dt)` returns (pos_ned, vel_ned)."""

    __slots__ = (
        "_a", "_dir", "_len", "_s", "_speed", "_v", "accel", "dest", "jerk", "paused", "rest",
        "start",
    )  # fmt: skip

    def __init__(self, start: Vec3, dest: Vec3, *, speed_xy: float, speed_up: float,
                 speed_dn: float, accel_m_s2: float, jerk_m_s3: float = 5.0,
                 v0_m_s: float = 0.0) -> None:  # fmt: skip
        self.start, self.dest = start, dest
        d = (dest[0] - start[0], dest[1] - start[1], dest[2] - start[2])
        length = math.sqrt(d[0] ** 2 + d[1] ** 2 + d[2] ** 2)
        self._len = length
        self._dir = (d[0] / length, d[1] / length, d[2] / length) if length > 1e-9 else (0.0,) * 3
        self._speed = _line_speed(self._dir, speed_xy, speed_up, speed_dn)
        self.accel = max(0.1, accel_m_s2)
        self.jerk = max(0.1, jerk_m_s3)
        self._s = 0.0
        self._v = max(0.0, min(v0_m_s, self._speed)) if math.isfinite(v0_m_s) else 0.0
        self.paused = False
        self._a = 0.0
        #: (pos, vel, accel) once the target rests at the destination, else None: every later
        #: `advance` returns exactly these (speed and acceleration stay 0 whatever the limits,
        #: `hold` or a pause say), so a caller may use them instead of advancing
        self.rest: tuple[Vec3, Vec3, Vec3] | None = None

    @property
    def accel_ned_m_s2(self) -> Vec3:
        """The target's acceleration in the last step (feed-forward for the controllers)."""
        if self.rest is not None:
            return self.rest[2]
        d, a = self._dir, self._a
        return (d[0] * a, d[1] * a, d[2] * a)

    @property
    def done(self) -> bool:
        """Target reached the destination."""
        return self._s >= self._len - 1e-6

    @property
    def length_m(self) -> float:
        """Segment length."""
        return self._len

    @property
    def direction(self) -> Vec3:
        """Unit vector start -> dest (zeros for a zero-length leg)."""
        return self._dir

    @property
    def speed_m_s(self) -> float:
        """Current target speed along the line."""
        return self._v

    @property
    def position(self) -> Vec3:
        """Current target point."""
        d, s = self._dir, self._s
        return (self.start[0] + d[0] * s, self.start[1] + d[1] * s, self.start[2] + d[2] * s)

    def set_speed_limits(self, speed_xy: float, speed_up: float, speed_dn: float) -> None:
        """New cruise limits (m/s); the target speeds up or brakes at `accel` to meet them."""
        self._speed = _line_speed(self._dir, speed_xy, speed_up, speed_dn)

    def advance(self, dt_s: float, *, hold: bool = False) -> tuple[Vec3, Vec3]:
        """Move the target by one step (`hold` freezes it while the vehicle lags)."""
        rest = self.rest
        if rest is not None:
            return rest[0], rest[1]
        if hold:
            self._v = 0.0
            self._a = 0.0
        elif dt_s > 0.0:
            self._shape(dt_s)
        d, s, v, p0 = self._dir, self._s, self._v, self.start
        pos = (p0[0] + d[0] * s, p0[1] + d[1] * s, p0[2] + d[2] * s)
        vel = (d[0] * v, d[1] * v, d[2] * v)
        if v == 0.0 and self._a == 0.0 and s >= self._len:
            self.rest = (pos, vel, self.accel_ned_m_s2)
        return pos, vel

    def _shape(self, dt: float) -> None:
        """One jerk-limited step of (distance, speed, acceleration) along the line."""
        s, v, a = self._s, self._v, self._a
        jerk, accel, length = self.jerk, self.accel, self._len
        cruise = 0.0 if self.paused else self._speed
        j_dt = jerk * dt
        left = length - s
        if (
            a < 0.0
            and 0.0 < v <= a * a / (2.0 * jerk)
            and (cruise == 0.0 or left <= 2.0 * v * v / -a)
        ):
            # the last ramp of a stop (at the destination, or a pause): the jerk a²/2v brings
            # speed and acceleration to zero together (J on the switching curve; the step that
            # crossed it can leave it a hair, ~1 %, above)
            a_next = min(0.0, a + a * a / (2.0 * v) * dt)
        else:
            # speed rule: the time-optimal switch onto the cruise speed (v + a|a|/2J = cruise),
            # landing on it with the exact jerk once on the switching curve
            sigma = v + a * abs(a) / (2.0 * jerk) - cruise
            if sigma > 0.0:
                if a > 0.0 and v < cruise:
                    a_next = a - min(jerk, a * a / (2.0 * (cruise - v))) * dt
                else:
                    a_next = a - j_dt
            elif a < 0.0 and v > cruise:
                a_next = a + min(jerk, a * a / (2.0 * (v - cruise))) * dt
            elif sigma < 0.0:
                a_next = a + j_dt
            else:
                a_next = a
            if abs(a_next) < 1e-12 or (abs(a) <= j_dt and abs(cruise - v) <= j_dt * dt):
                a_next = 0.0 if abs(cruise - v) <= j_dt * dt else a_next
            if a_next > a - j_dt:
                # distance rule: the most forward acceleration after which a stop still fits
                brake = a - j_dt
                for cand in (a + j_dt, a):
                    if cand > accel:
                        cand = accel
                    v2 = v + 0.5 * (a + cand) * dt
                    if v2 < 0.0:
                        v2 = 0.0
                    if stop_distance_m(v2, cand, jerk, accel) <= left - 0.5 * (v + v2) * dt:
                        brake = cand
                        break
                if brake < a_next:
                    a_next = brake
        if a_next > accel:
            a_next = accel
        elif a_next < -accel:
            a_next = -accel
        v_next = v + 0.5 * (a + a_next) * dt
        if v_next <= 0.0:  # stopped (a pause, or the last millimetres): no reversing
            v_next = 0.0
            if a_next < 0.0:
                a_next = 0.0
        s_next = s + 0.5 * (v + v_next) * dt
        if s_next >= length or (
            length - s_next <= ARRIVE_M and v_next <= ARRIVE_M_S and abs(a_next) <= j_dt
        ):
            s_next, v_next, a_next = length, 0.0, 0.0
        self._s, self._v, self._a = s_next, v_next, a_next
