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


def _fuse_gps_one_call_at_a_time(est, frame, gps):
    """The GPS fusion as six PositionFilter.fuse calls (the reference gps_fuse_step fuses)."""
    from fcu.core.estimator.estimator import (
        LAST_BARO,
        LAST_GPS_FUSED,
        LAST_GPS_GOOD,
        SENSOR_TIMEOUT_US,
    )
    from fcu.core.estimator.geodesy import lla_to_ne_m

    cfg, t, pf = est.cfg, frame.time_us, est.position
    est._last_gps_good_us = t
    est._s[LAST_GPS_GOOD] = t
    measured_at = min(gps.time_us, t - int(cfg.gps_delay_s * 1e6))
    lat0, lon0, alt0 = est.origin
    n, e = lla_to_ne_m(gps.lat_deg, gps.lon_deg, lat0, lon0)
    r_pos = max(cfg.gps_pos_noise_m, gps.eph_m) ** 2
    r_vel = cfg.gps_vel_noise_m_s**2
    v = gps.vel_ned_m_s
    r_veld = cfg.gps_veld_noise_m_s**2
    for axis, index, value, var in ((0, 0, n, r_pos), (1, 0, e, r_pos), (0, 1, v[0], r_vel),
                                    (1, 1, v[1], r_vel), (2, 1, v[2], r_veld)):  # fmt: skip
        pf.fuse(axis, index, value, var, time_us=t, measured_at_us=measured_at)
    if t - est._s[LAST_BARO] > SENSOR_TIMEOUT_US:
        pf.fuse(2, 0, -(gps.alt_amsl_m - alt0), max(gps.epv_m, 1.0) ** 2, time_us=t,
                measured_at_us=measured_at)  # fmt: skip
    est._s[LAST_GPS_FUSED] = t


@pytest.mark.parametrize("baro", [True, False])
def test_gps_fix_fused_in_one_kernel_call_equals_the_fuse_calls_in_turn(frames, baro):
    import dataclasses

    from fcu.core.estimator.estimator import estimator_outputs

    fast, ref = Estimator(EstimatorConfig()), Estimator(EstimatorConfig())
    slow_fuse = ref._fuse_gps

    def reference(frame, gps):
        if ref.origin is None:
            return slow_fuse(frame, gps)
        _fuse_gps_one_call_at_a_time(ref, frame, gps)
        return estimator_outputs(ref.attitude.a, ref.position.f, ref._s, float(frame.time_us))

    ref._fuse_gps = reference  # type: ignore[method-assign]
    fused = 0
    for i in range(2400):
        f = frames(i, baro=baro)
        if f.gps is not None and i > 1200:  # the vehicle drifting north-east at 0.5 m/s
            g = f.gps
            lat = g.lat_deg + 4.5e-6 * (i - 1200) / 400
            gps = dataclasses.replace(g, lat_deg=lat, vel_ned_m_s=(0.5, 0.5, 0.1))
            f = dataclasses.replace(f, gps=gps)
            fused += 1
        a, b = fast.update(f, 0.0025), ref.update(f, 0.0025)
        assert a == b
    assert fast._state.tobytes() == ref._state.tobytes() and fused == 29
    assert fast.state.health.horiz_pos_ok and fast.state.pos_ned_m[0] > 0.5
