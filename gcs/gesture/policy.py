"""Gesture policy: debounced gesture state + time -> vehicle setpoint and one-shot actions.

Vocabulary (defaults; every entry is a `GestureVocabulary` field, finger counts 0..5):

- open palm (5) held `engage_hold_s` = ENGAGED. Dead-man: nothing moves the vehicle unless
  engaged; any other gesture or a lost hand disengages. The hand pose at the moment of engaging
  is the neutral point.
- while engaged: horizontal hand offset from neutral -> roll (attitude mode) or rightward
  velocity (velocity mode); vertical offset (hand up) -> pitch forward / forward velocity;
  apparent size (hand towards the camera = bigger) -> climb, away -> descend; hand tilt
  (top leaning right) -> yaw rate right. Each has a dead zone around neutral.
  (`climb_from="height"` swaps: hand up -> climb, hand towards camera -> forward.)
- two fingers ("V") held `action_hold_s` (1.5 s) -> TAKEOFF (and ARM first, only if
  `arm_by_gesture` is set); fist (0) held 1.5 s -> LAND. Each fires once per hold.
- hand lost > `hover_after_lost_s` (0.3 s) -> hover (level / zero velocity, hold altitude);
  lost > `land_after_lost_s` while believed airborne -> LAND (once).

Every output is clamped (`max_*`) and rate-limited (`*_slew_*`), including the way back to
hover. Pure: time comes from `GestureState.time_us`; no I/O.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from enum import StrEnum

from gcs.gesture.classifier import NO_GESTURE, GestureState


class ControlMode(StrEnum):
    """What the setpoint stream commands."""

    ATTITUDE = "attitude"  # roll/pitch angles + yaw rate + climb rate (SET_ATTITUDE_TARGET)
    VELOCITY = "velocity"  # body-frame horizontal velocity + climb + yaw rate (LOCAL_NED)


class Action(StrEnum):
    """One-shot commands the policy asks the sender for."""

    ARM = "arm"
    TAKEOFF = "takeoff"
    LAND = "land"


@dataclass(frozen=True, slots=True)
class GestureVocabulary:
    """Which finger count means what, and how long it must be held (s)."""

    engage: int = 5
    takeoff: int = 2
    land: int = 0
    engage_hold_s: float = 0.5
    action_hold_s: float = 1.5

    def __post_init__(self) -> None:
        codes = (self.engage, self.takeoff, self.land)
        if len(set(codes)) != 3 or not all(0 <= c <= 5 for c in codes):
            raise ValueError(f"engage/takeoff/land must be distinct counts 0..5, got {codes}")
        if self.engage_hold_s < 0 or self.action_hold_s < 0:
            raise ValueError("hold times must be >= 0 s")


@dataclass(frozen=True, slots=True)
class PolicyConfig:
    """Mapping gains, limits and timeouts. Offsets are in normalised image units (-1..1)."""

    mode: ControlMode = ControlMode.ATTITUDE
    vocabulary: GestureVocabulary = field(default_factory=GestureVocabulary)
    arm_by_gesture: bool = False
    climb_from: str = "size"  # "size" or "height"
    dead_zone_norm: float = 0.08  # offset below this is neutral
    full_offset_norm: float = 0.45  # offset at which the command saturates
    size_dead_zone: float = 0.12  # relative size change below this is neutral
    full_size_change: float = 0.5  # relative size change for full climb
    tilt_dead_zone_rad: float = math.radians(12.0)
    full_tilt_rad: float = math.radians(45.0)
    max_tilt_rad: float = math.radians(15.0)
    max_speed_m_s: float = 2.0
    max_climb_m_s: float = 1.0
    max_yaw_rate_rad_s: float = math.radians(45.0)
    tilt_slew_rad_s: float = math.radians(60.0)  # rate limit on roll/pitch setpoints
    accel_slew_m_s2: float = 2.0  # rate limit on velocity setpoints
    climb_slew_m_s2: float = 2.0
    yaw_slew_rad_s2: float = math.radians(180.0)
    hover_after_lost_s: float = 0.3
    land_after_lost_s: float = 5.0
    takeoff_alt_m: float = 2.5

    def __post_init__(self) -> None:
        if self.climb_from not in ("size", "height"):
            raise ValueError(f"climb_from must be 'size' or 'height', got {self.climb_from!r}")
        if not 0 <= self.dead_zone_norm < self.full_offset_norm:
            raise ValueError("need 0 <= dead_zone_norm < full_offset_norm")
        if not 0 <= self.size_dead_zone < self.full_size_change:
            raise ValueError("need 0 <= size_dead_zone < full_size_change")
        if not 0 <= self.tilt_dead_zone_rad < self.full_tilt_rad:
            raise ValueError("need 0 <= tilt_dead_zone_rad < full_tilt_rad")
        if not 0 < self.hover_after_lost_s <= self.land_after_lost_s:
            raise ValueError("need 0 < hover_after_lost_s <= land_after_lost_s")
        limits = (self.max_tilt_rad, self.max_speed_m_s, self.max_climb_m_s,
                  self.max_yaw_rate_rad_s, self.tilt_slew_rad_s, self.accel_slew_m_s2,
                  self.climb_slew_m_s2, self.yaw_slew_rad_s2)  # fmt: skip
        if not all(v > 0 and math.isfinite(v) for v in limits):
            raise ValueError("limits and slew rates must be positive and finite")


@dataclass(frozen=True, slots=True)
class Setpoint:
    """One command to stream. Attitude mode uses roll/pitch; velocity mode uses vel_*.

    roll/pitch: rad, FRD body (roll right +, pitch nose-up +; forward flight = negative pitch).
    vel_fwd/vel_right: m/s in the heading-aligned body frame. climb_m_s: up + (NED down = -).
    yaw_rate_rad_s: + = clockwise seen from above (NED).
    """

    mode: ControlMode
    roll_rad: float = 0.0
    pitch_rad: float = 0.0
    vel_fwd_m_s: float = 0.0
    vel_right_m_s: float = 0.0
    climb_m_s: float = 0.0
    yaw_rate_rad_s: float = 0.0

    def is_hover(self) -> bool:
        """True when every component is zero (level attitude / zero velocity, hold altitude)."""
        return all(
            v == 0.0
            for v in (
                self.roll_rad,
                self.pitch_rad,
                self.vel_fwd_m_s,
                self.vel_right_m_s,
                self.climb_m_s,
                self.yaw_rate_rad_s,
            )
        )


@dataclass(frozen=True, slots=True)
class PolicyOutput:
    """Setpoint to stream now, actions to send once, and why (for preview and logs)."""

    time_us: int
    setpoint: Setpoint
    engaged: bool
    actions: tuple[Action, ...]
    status: str  # "idle", "engaging", "engaged", "hold", "hover", "lost-land"


def _shape(value: float, dead: float, full: float) -> float:
    """Dead zone then linear to +-1 at `full`, clipped: the stick curve of a hand axis."""
    mag = abs(value)
    if mag <= dead:
        return 0.0
    return math.copysign(min(1.0, (mag - dead) / (full - dead)), value)


def _slew(current: float, target: float, rate: float, dt_s: float) -> float:
    step = rate * dt_s
    return current + max(-step, min(step, target - current))


class GesturePolicy:
    """Stateful: engaged flag, neutral reference, last setpoint (for rate limits), airborne."""

    def __init__(self, config: PolicyConfig | None = None) -> None:
        self.config = config or PolicyConfig()
        self.reset()

    def reset(self) -> None:
        """Back to idle: not engaged, hover setpoint, no pending holds."""
        self._engaged = False
        self._neutral: tuple[float, float, float, float] | None = None  # cx, cy, size, tilt
        self._setpoint = Setpoint(self.config.mode)
        self._last_time_us: int | None = None
        self._last_gesture = NO_GESTURE
        self._fired = False  # the current hold already fired its action
        self._airborne = False
        self._lost_land_sent = False

    @property
    def engaged(self) -> bool:
        """Dead-man state: True only while the engage gesture is held."""
        return self._engaged

    def note_airborne(self, airborne: bool) -> None:
        """Tell the policy whether the vehicle flies (e.g. from telemetry); enables lost-land."""
        self._airborne = airborne

    def update(self, state: GestureState) -> PolicyOutput:
        """One step at `state.time_us`; call for every frame, in time order."""
        c = self.config
        if self._last_time_us is not None and state.time_us < self._last_time_us:
            raise ValueError(f"time went backwards: {state.time_us} < {self._last_time_us} us")
        dt_s = 0.0 if self._last_time_us is None else (state.time_us - self._last_time_us) * 1e-6
        self._last_time_us = state.time_us
        actions: list[Action] = []
        vocab = c.vocabulary
        target = Setpoint(c.mode)
        status = "idle"
        lost = not state.hand_visible
        if lost and state.lost_s > c.hover_after_lost_s:
            self._engaged = False
            status = "hover"
            if state.lost_s > c.land_after_lost_s and self._airborne and not self._lost_land_sent:
                actions.append(Action.LAND)
                self._lost_land_sent = True
                self._airborne = False
            if self._lost_land_sent:
                status = "lost-land"
        elif lost:
            target = self._setpoint  # brief dropout: hold the last command
            status = "hold"
        else:
            self._lost_land_sent = False
            g = state.gesture
            if g != self._last_gesture:
                self._last_gesture, self._fired = g, False
            if g == vocab.engage and state.held_s >= vocab.engage_hold_s:
                if not self._engaged:
                    self._engaged = True
                    self._neutral = (*state.centre_norm, state.size_norm, state.tilt_rad)
                    self._airborne = True  # the operator flies it: treat as airborne
                target = self._command(state)
                status = "engaged"
            else:
                self._engaged = False
                status = "engaging" if g == vocab.engage else "idle"
                held = g in (vocab.takeoff, vocab.land) and state.held_s >= vocab.action_hold_s
                if held and not self._fired:
                    self._fired = True
                    if g == vocab.takeoff:
                        if c.arm_by_gesture:
                            actions.append(Action.ARM)
                        actions.append(Action.TAKEOFF)
                        self._airborne = True
                    else:
                        actions.append(Action.LAND)
                        self._airborne = False
                if g == NO_GESTURE:
                    status = "idle"
        self._setpoint = self._limit(target, dt_s)
        return PolicyOutput(state.time_us, self._setpoint, self._engaged, tuple(actions), status)

    def _command(self, state: GestureState) -> Setpoint:
        c = self.config
        assert self._neutral is not None
        cx0, cy0, size0, tilt0 = self._neutral
        right = _shape(state.centre_norm[0] - cx0, c.dead_zone_norm, c.full_offset_norm)
        up = _shape(cy0 - state.centre_norm[1], c.dead_zone_norm, c.full_offset_norm)
        rel_size = state.size_norm / size0 - 1.0 if size0 > 0 else 0.0
        closer = _shape(rel_size, c.size_dead_zone, c.full_size_change)
        yaw = _shape(state.tilt_rad - tilt0, c.tilt_dead_zone_rad, c.full_tilt_rad)
        forward, climb = (up, closer) if c.climb_from == "size" else (closer, up)
        if c.mode is ControlMode.ATTITUDE:
            return Setpoint(
                c.mode,
                roll_rad=right * c.max_tilt_rad,
                pitch_rad=-forward * c.max_tilt_rad,  # nose down = forward
                climb_m_s=climb * c.max_climb_m_s,
                yaw_rate_rad_s=yaw * c.max_yaw_rate_rad_s,
            )
        return Setpoint(
            c.mode,
            vel_fwd_m_s=forward * c.max_speed_m_s,
            vel_right_m_s=right * c.max_speed_m_s,
            climb_m_s=climb * c.max_climb_m_s,
            yaw_rate_rad_s=yaw * c.max_yaw_rate_rad_s,
        )

    def _limit(self, target: Setpoint, dt_s: float) -> Setpoint:
        """Clamp each component to its maximum, then slew from the last output."""
        c = self.config
        prev = self._setpoint

        def clamp(v: float, lim: float) -> float:
            return max(-lim, min(lim, v)) if math.isfinite(v) else 0.0

        return replace(
            target,
            roll_rad=_slew(
                prev.roll_rad, clamp(target.roll_rad, c.max_tilt_rad), c.tilt_slew_rad_s, dt_s
            ),
            pitch_rad=_slew(
                prev.pitch_rad, clamp(target.pitch_rad, c.max_tilt_rad), c.tilt_slew_rad_s, dt_s
            ),
            vel_fwd_m_s=_slew(
                prev.vel_fwd_m_s,
                clamp(target.vel_fwd_m_s, c.max_speed_m_s),
                c.accel_slew_m_s2,
                dt_s,
            ),
            vel_right_m_s=_slew(
                prev.vel_right_m_s,
                clamp(target.vel_right_m_s, c.max_speed_m_s),
                c.accel_slew_m_s2,
                dt_s,
            ),
            climb_m_s=_slew(
                prev.climb_m_s, clamp(target.climb_m_s, c.max_climb_m_s), c.climb_slew_m_s2, dt_s
            ),
            yaw_rate_rad_s=_slew(
                prev.yaw_rate_rad_s,
                clamp(target.yaw_rate_rad_s, c.max_yaw_rate_rad_s),
                c.yaw_slew_rad_s2,
                dt_s,
            ),
        )
