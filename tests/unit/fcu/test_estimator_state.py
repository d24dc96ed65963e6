"""The estimator's array-backed state: delayed-fusion ring, public views, bad IMU input."""

import math

import pytest

from fcu.core.estimator import Estimator, EstimatorConfig
from fcu.core.estimator.navstate import NavHealth, NavState, make_nav_state
from fcu.core.estimator.position import HISTORY_LEN, PositionFilter
from fcu.core.sensors import ImuSample, SensorFrame


def test_history_ring_keeps_the_newest_states_after_wrapping():
    pf = PositionFilter(0.35, 0.003)
    for ax in pf.axes:
        ax.reset(0.0, 1.0, pos_var=1.0, vel_var=0.1, time_us=0)
    t = 0
    for _ in range(3 * HISTORY_LEN + 5):  # 1 m/s along every axis, no acceleration
        t += 2500
        pf.predict(t, (0.0, 0.0, 0.0), 0.0025)
    assert pf.history_len == HISTORY_LEN
    now = pf.axes[0].p
    # 0.3 s ago is inside the ring: the state then, 0.3 m behind
    assert pf.state_at(t - 300_000)[0] == pytest.approx(now - 0.3, abs=1e-9)
    # older than the ring: the oldest record kept (HISTORY_LEN - 1 steps back)
    oldest = now - (HISTORY_LEN - 1) * 0.0025
    assert pf.state_at(t - 5_000_000)[0] == pytest.approx(oldest, abs=1e-9)
    # a correction since is applied to past states as well
    assert pf.fuse(0, 0, now + 0.2, 0.25, time_us=t)
    moved = pf.axes[0].p - now
    assert moved > 0.0
    assert pf.state_at(t - 300_000)[0] == pytest.approx(now - 0.3 + moved, abs=1e-9)


def test_filter_state_is_visible_through_the_axis_and_attitude_views(frames):
    est = Estimator(EstimatorConfig())
    for i in range(800):
        nav = est.update(frames(i), 0.0025)
    n, e, d = est.position.axes
    assert nav.pos_ned_m == (n.p, e.p, d.p)
    assert nav.vel_ned_m_s == (n.v, e.v, d.v)
    assert nav.q_wxyz == est.attitude.q_wxyz
    assert est.attitude.initialised and est.attitude.age_s == pytest.approx(799 * 0.0025)
    est.attitude.reset()
    assert not est.attitude.initialised and est.attitude.q_wxyz == (1.0, 0.0, 0.0, 0.0)


@pytest.mark.parametrize(
    "imu",
    [None, ImuSample(0, (0.0, "x", 1.0), (0.0, 0.0, 0.0)), ImuSample(0, (0.0, 0.0), (0.0,) * 3),
     ImuSample(0, (0.0, 0.0, math.nan), (0.0, 0.0, 0.0))],
)  # fmt: skip
def test_a_bad_imu_sample_is_skipped_not_a_crash(frames, imu):
    est = Estimator(EstimatorConfig())
    for i in range(400):
        est.update(frames(i), 0.0025)
    q = est.attitude.q_wxyz
    good = frames(400)
    nav = est.update(SensorFrame(good.time_us, imu), 0.0025)  # type: ignore[arg-type]
    assert all(math.isfinite(v) for v in nav.q_wxyz)
    assert max(abs(a - b) for a, b in zip(nav.q_wxyz, q, strict=True)) < 1e-3  # last IMU reused


def test_fast_nav_state_constructor_builds_an_equal_frozen_state():
    args = (5, (1.0, 0.0, 0.0, 0.0), (0.0,) * 3, (0.1,) * 3, (1.0, 2.0, 3.0), (0.0,) * 3,
            (0.0,) * 3, -35.0, 149.0, 600.0, True, NavHealth(True))  # fmt: skip
    fast = make_nav_state(*args)
    assert fast == NavState(*args) and hash(fast) == hash(NavState(*args))
    with pytest.raises(AttributeError):
        fast.time_us = 6  # type: ignore[misc]
