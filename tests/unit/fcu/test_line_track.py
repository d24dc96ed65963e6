"""The go-to target generator: a jerk-limited profile that stops exactly at the destination."""

import itertools
import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fcu.core.modes.track import LineTrack, stop_distance_m

DT = 0.0025  # the fcu's 400 Hz cycle
ACCEL, JERK = 2.5, 5.0  # WPNAV_ACCEL 250 cm/s², PSC_JERK_XY 5 m/s³


def _fly(track: LineTrack, events=(), max_s: float = 120.0) -> dict:
    """Advance until the target rests; the largest speed, acceleration and jerk on the way."""
    out = {"t": 0.0, "v": 0.0, "a": 0.0, "j": 0.0, "back": 0.0, "speeds": []}
    a_prev, s_prev, n = 0.0, 0.0, 0
    while track.rest is None and n * DT < max_s:
        for at_s, apply in events:
            if n == round(at_s / DT):
                apply(track)
        pos, vel = track.advance(DT)
        s = math.dist(track.start, pos)
        a = track.accel_ned_m_s2
        a_along = sum(x * d for x, d in zip(a, track.direction, strict=True))
        speed = math.hypot(*vel)
        out["v"] = max(out["v"], speed)
        out["a"] = max(out["a"], abs(a_along))
        out["j"] = max(out["j"], abs(a_along - a_prev) / DT)
        out["back"] = max(out["back"], s_prev - s)
        out["speeds"].append(speed)
        a_prev, s_prev, n = a_along, s, n + 1
    out["t"] = n * DT
    return out


def _track(length_m: float, **kw) -> LineTrack:
    kw = {"speed_xy": 10.0, "speed_up": 2.5, "speed_dn": 1.5, "accel_m_s2": ACCEL,
          "jerk_m_s3": JERK} | kw  # fmt: skip
    return LineTrack((0.0, 0.0, -10.0), (length_m * 0.6, length_m * 0.8, -10.0), **kw)


@pytest.mark.parametrize("length_m", [0.05, 0.5, 2.0, 10.0, 100.0])
def test_a_leg_ends_at_rest_on_the_destination_within_the_limits(length_m):
    track = _track(length_m)
    f = _fly(track)
    assert track.rest is not None and track.done
    assert track.rest[0] == pytest.approx(track.dest, abs=1e-9)
    assert track.rest[1] == (0.0, 0.0, 0.0) and track.rest[2] == (0.0, 0.0, 0.0)
    assert f["v"] <= 10.0 + 1e-2 and f["a"] <= ACCEL + 1e-9
    # jerk within the limit, but for the last step's snap to rest (a few hundredths of m/s²)
    assert f["j"] <= 3.0 * JERK
    assert f["back"] == 0.0  # never moves backwards


def test_the_profile_is_an_s_curve_not_a_trapezoid():
    """2 m from rest: the acceleration ramps (at most J per second) instead of stepping."""
    track = _track(2.0)
    accels = []
    while track.rest is None:
        track.advance(DT)
        accels.append(math.hypot(*track.accel_ned_m_s2))
    steps = [abs(b - a) for a, b in itertools.pairwise(accels)]
    assert max(steps[:-1]) <= JERK * DT * 1.02  # the last ramp may sit a hair above J
    assert accels[0] == pytest.approx(JERK * DT)  # starts from zero acceleration
    # a trapezoid needs 2·sqrt(L/a) = 1.79 s; the jerk limit costs some of that back
    assert 2.0 < len(accels) * DT < 2.6


def test_cruise_speed_is_reached_and_held_on_a_long_leg():
    f = _fly(_track(200.0))
    cruise = [v for v in f["speeds"] if v > 9.99]
    assert len(cruise) * DT > 10.0 and f["v"] < 10.0 + 1e-2


def test_a_pause_stops_smoothly_and_a_resume_finishes_the_leg():
    track = _track(100.0)
    stopped_at = []

    def pause(t: LineTrack) -> None:
        t.paused = True

    def check_and_resume(t: LineTrack) -> None:
        stopped_at.append((t.speed_m_s, t.position))
        t.paused = False

    f = _fly(track, events=((3.0, pause), (9.0, check_and_resume)))
    speed, where = stopped_at[0]
    assert speed == 0.0 and 5.0 < math.dist(track.start, where) < 50.0  # stopped mid-leg
    assert track.rest is not None and f["j"] <= 3.0 * JERK and f["back"] == 0.0


def test_a_lower_speed_limit_in_flight_is_met_without_a_jerk_spike():
    track = _track(150.0)
    f = _fly(track, events=((5.0, lambda t: t.set_speed_limits(3.0, 2.5, 1.5)),))
    assert track.rest is not None and f["j"] <= 3.0 * JERK
    tail = f["speeds"][round(9.0 / DT) : round(12.0 / DT)]
    assert max(tail) == pytest.approx(3.0, abs=0.01) and min(tail) > 2.9


def test_a_leg_can_start_with_the_previous_legs_speed():
    f = _fly(_track(30.0, v0_m_s=4.0))
    assert f["speeds"][0] == pytest.approx(4.0, abs=0.01)
    assert f["back"] == 0.0


def test_hold_freezes_the_target_and_it_starts_again_from_rest():
    track = _track(20.0)
    for _ in range(400):
        track.advance(DT)
    before = track.position
    pos, vel = track.advance(DT, hold=True)
    assert pos == before and vel == (0.0, 0.0, 0.0) and track.speed_m_s == 0.0
    f = _fly(track)
    assert track.rest is not None and f["j"] <= 3.0 * JERK


@settings(max_examples=60, deadline=None)
@given(
    v=st.floats(0.0, 15.0),
    a=st.floats(-ACCEL, ACCEL),
)
def test_stop_distance_is_what_a_jerk_limited_stop_covers(v, a):
    """Integrate the stop the formula describes (-J to the peak deceleration, hold, +J to rest)
    finely and compare distances."""
    d = stop_distance_m(v, a, JERK, ACCEL)
    dt, s, vv, aa = 1e-4, 0.0, v, a
    # the same decision as the formula: ramp down unless ramping out alone already stops it
    while vv > 0.0 or aa > 0.0:  # (still accelerating at rest moves it too)
        ramp_out_stops = aa < 0.0 and vv <= aa * aa / (2.0 * JERK)
        aa = min(0.0, aa + JERK * dt) if ramp_out_stops else max(-ACCEL, aa - JERK * dt)
        vv += aa * dt
        s += max(vv, 0.0) * dt
    assert d == pytest.approx(s, abs=0.02 + 0.01 * s)
