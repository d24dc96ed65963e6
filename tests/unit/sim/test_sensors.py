"""Sensor models: noise statistics vs config (seeded), bias walk, baro, mag, GPS latency/loss."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from sim.geo import DEFAULT_HOME, GeoPoint, geodetic_to_ned
from sim.physics.state import VehicleState
from sim.sensors import (
    G0_M_S2,
    GPS_FIX_TYPE_3D_FIX,
    GPS_FIX_TYPE_NO_FIX,
    BaroConfig,
    GpsConfig,
    ImuConfig,
    MagConfig,
    SensorConfig,
    SensorSuite,
    earth_field_ned_gauss,
    isa_altitude_m,
    isa_pressure_pa,
    isa_temperature_c,
)

STEP_US = 2500


def make_state(
    *,
    pos=(0.0, 0.0, 0.0),
    vel=(0.0, 0.0, 0.0),
    q=(1.0, 0.0, 0.0, 0.0),
    omega=(0.0, 0.0, 0.0),
    motor_omega=(0.0, 0.0, 0.0, 0.0),
    time_s=0.0,
) -> VehicleState:
    z3 = np.zeros(3)
    return VehicleState(
        time_s=time_s,
        pos_ned_m=np.array(pos, float),
        vel_ned_m_s=np.array(vel, float),
        q_wxyz=np.array(q, float),
        omega_frd_rad_s=np.array(omega, float),
        accel_ned_m_s2=z3,
        specific_force_frd_m_s2=np.array([0.0, 0.0, -G0_M_S2]),
        motor_omega_rad_s=np.array(motor_omega, float),
        motor_current_a=np.zeros(4),
        rotor_thrust_n=np.zeros(4),
        force_frd_n=z3,
        moment_frd_nm=z3,
        battery_voltage_v=16.8,
        battery_current_a=0.0,
        battery_soc=1.0,
        wind_ned_m_s=z3,
        on_ground=False,
    )


IDEAL = SensorConfig.noiseless()


def suite(config: SensorConfig = IDEAL, seed: int = 1) -> SensorSuite:
    return SensorSuite(config, np.random.default_rng(seed), DEFAULT_HOME)


def imu_only(**kwargs) -> SensorConfig:
    return replace(IDEAL, imu=replace(IDEAL.imu, **kwargs))


def collect_imu(s: SensorSuite, n: int, state: VehicleState) -> tuple[np.ndarray, np.ndarray]:
    acc = np.empty((n, 3))
    gyr = np.empty((n, 3))
    for k in range(n):
        r = s.sample(state, (k + 1) * STEP_US)
        acc[k] = r.imu.accel_frd_m_s2
        gyr[k] = r.imu.gyro_frd_rad_s
    return acc, gyr


def test_imu_white_noise_std_matches_config():
    cfg = imu_only(accel_noise_m_s2=0.2, gyro_noise_rad_s=0.01)
    acc, gyr = collect_imu(suite(cfg), 20_000, make_state())
    assert np.std(acc - [0, 0, -G0_M_S2], axis=0) == pytest.approx([0.2] * 3, rel=0.03)
    assert np.std(gyr, axis=0) == pytest.approx([0.01] * 3, rel=0.03)
    assert np.abs(np.mean(acc - [0, 0, -G0_M_S2], axis=0)).max() < 0.01
    assert np.abs(np.mean(gyr, axis=0)).max() < 5e-4


def test_ideal_imu_reads_truth_exactly():
    state = make_state(omega=(0.1, -0.2, 0.3))
    acc, gyr = collect_imu(suite(), 10, state)
    assert np.array_equal(acc[-1], [0.0, 0.0, -G0_M_S2])
    assert np.array_equal(gyr[-1], [0.1, -0.2, 0.3])


def test_gyro_bias_walks_with_configured_sigma_per_sqrt_second():
    walk = 0.01  # rad/s per sqrt(s)
    s = suite(imu_only(gyro_bias_walk_rad_s_rt_s=walk))
    state = make_state()
    biases = []
    for k in range(20_000):
        r = s.sample(state, (k + 1) * STEP_US)
        biases.append(s.gyro_bias_frd_rad_s)
        assert r.imu.gyro_frd_rad_s == pytest.approx(tuple(biases[-1]), abs=1e-15)
    steps = np.diff(np.array(biases), axis=0)
    assert np.std(steps, axis=0) == pytest.approx([walk * math.sqrt(STEP_US * 1e-6)] * 3, rel=0.03)


def test_turn_on_bias_has_configured_spread_across_seeds():
    cfg = imu_only(accel_bias_init_m_s2=0.1)
    biases = np.array([suite(cfg, seed).accel_bias_frd_m_s2 for seed in range(400)])
    assert np.std(biases) == pytest.approx(0.1, rel=0.1)


def test_vibration_noise_scales_with_rotor_speed():
    cfg = imu_only(vib_accel_m_s2_per_rad_s=1e-3)
    slow, _ = collect_imu(suite(cfg), 8000, make_state(motor_omega=(500.0,) * 4))
    fast, _ = collect_imu(suite(cfg), 8000, make_state(motor_omega=(1000.0,) * 4))
    assert np.std(slow[:, 0]) == pytest.approx(0.5, rel=0.05)
    assert np.std(fast[:, 0]) / np.std(slow[:, 0]) == pytest.approx(2.0, rel=0.06)


def test_isa_reference_points_and_inversion():
    assert isa_pressure_pa(0.0) == pytest.approx(101_325.0)
    assert isa_pressure_pa(1000.0) == pytest.approx(89_874.6, abs=1.0)  # ICAO table
    assert isa_pressure_pa(11_000.0) == pytest.approx(22_632.0, abs=2.0)
    assert isa_temperature_c(0.0) == pytest.approx(15.0)
    for h in (-300.0, 0.0, 584.0, 3000.0, 10_500.0):
        assert isa_altitude_m(isa_pressure_pa(h)) == pytest.approx(h, abs=1e-6)


def test_isa_altitude_rejects_nonsense_pressure():
    with pytest.raises(ValueError, match="pressure"):
        isa_altitude_m(-5.0)
    with pytest.raises(ValueError, match="pressure"):
        isa_altitude_m(float("nan"))


def test_baro_reads_altitude_amsl_with_configured_noise():
    cfg = replace(IDEAL, baro=BaroConfig(alt_noise_m=0.5))
    s = suite(cfg)
    state = make_state(pos=(0.0, 0.0, -20.0))
    alts = []
    for k in range(40_000):
        r = s.sample(state, (k + 1) * STEP_US)
        if r.baro_updated:
            alts.append(isa_altitude_m(r.baro.pressure_pa))
            assert r.baro.pressure_alt_m == pytest.approx(alts[-1], abs=1e-6)
    assert len(alts) == 5001  # 50 Hz of 400 Hz: at t = 2.5 ms, then every multiple of 20 ms
    assert np.mean(alts) == pytest.approx(DEFAULT_HOME.alt_amsl_m + 20.0, abs=0.03)
    assert np.std(alts) == pytest.approx(0.5, rel=0.05)


def test_rates_follow_config_in_integer_microseconds():
    s = suite()
    state = make_state()
    counts = {"imu": 0, "baro": 0, "mag": 0, "gps": 0}
    for k in range(399):  # t = 2.5 ms .. 997.5 ms: one second of slots
        r = s.sample(state, (k + 1) * STEP_US)
        counts["imu"] += r.imu_updated
        counts["baro"] += r.baro_updated
        counts["mag"] += r.mag_updated
        counts["gps"] += r.gps_updated
    assert counts == {"imu": 399, "baro": 50, "mag": 100, "gps": 10}


def test_mag_is_wmm_field_at_home_rotated_into_body():
    field = earth_field_ned_gauss(DEFAULT_HOME, 2025.5)
    # NOAA WMM2025 at Canberra: total ~0.58 G, declination ~ +12.7 deg, inclination ~ -66 deg
    assert np.linalg.norm(field) == pytest.approx(0.581, abs=0.005)
    assert math.degrees(math.atan2(field[1], field[0])) == pytest.approx(12.7, abs=0.3)
    assert math.degrees(math.atan2(field[2], math.hypot(field[0], field[1]))) == pytest.approx(
        -66.0, abs=0.5
    )
    yaw = math.radians(90.0)  # nose east: body x = east, body y = south
    q = (math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2))
    r = suite().sample(make_state(q=q), STEP_US)
    assert r.mag.field_frd_gauss == pytest.approx((field[1], -field[0], field[2]), abs=1e-12)


def test_mag_noise_std_matches_config():
    cfg = replace(IDEAL, mag=MagConfig(noise_gauss=0.01))
    s = suite(cfg)
    xs = [s.sample(make_state(), (k + 1) * 10_000).mag.field_frd_gauss[0] for k in range(10_000)]
    assert np.std(xs) == pytest.approx(0.01, rel=0.04)


@pytest.mark.parametrize("lag_ms", [120.0, 200.0])
def test_gps_reports_position_from_configured_latency_ago(lag_ms):
    cfg = replace(IDEAL, gps=replace(IDEAL.gps, lag_ms=lag_ms))
    s = suite(cfg)
    v = 5.0  # m/s north
    reports = []
    for k in range(1, 1201):
        t_us = k * STEP_US
        r = s.sample(make_state(pos=(v * t_us * 1e-6, 0.0, -10.0), vel=(v, 0.0, 0.0)), t_us)
        if r.gps_updated and t_us > 500_000:
            reports.append((t_us, r.gps))
    assert len(reports) == 25  # 0.6 s .. 3.0 s at 10 Hz
    for t_us, gps in reports:
        assert gps.fix_type == GPS_FIX_TYPE_3D_FIX
        assert gps.measured_at_us == t_us - round(lag_ms * 1000)
        ned = geodetic_to_ned(GeoPoint(gps.lat_deg, gps.lon_deg, gps.alt_amsl_m), DEFAULT_HOME)
        assert ned[0] == pytest.approx(v * (t_us * 1e-6 - lag_ms * 1e-3), abs=1e-6)
        assert ned[2] == pytest.approx(-10.0, abs=1e-6)
        assert gps.vel_ned_m_s == pytest.approx((v, 0.0, 0.0))


def test_gps_fix_loss_and_recovery():
    s = suite()
    state = make_state()
    s.sample(state, STEP_US)
    s.set_gps_fix_lost(True)
    lost = [s.sample(state, t).gps for t in range(100_000, 300_001, 100_000)]
    assert all(g.fix_type == GPS_FIX_TYPE_NO_FIX and g.satellites == 0 for g in lost)
    s.set_gps_fix_lost(False)
    back = s.sample(state, 400_000).gps
    assert back.fix_type == GPS_FIX_TYPE_3D_FIX and back.satellites == 16
    assert back.lat_deg == pytest.approx(DEFAULT_HOME.lat_deg, abs=1e-9)


def test_gps_error_drifts_slowly_with_configured_sigma():
    gps = GpsConfig(
        pos_noise_h_m=0.0,
        pos_noise_v_m=0.0,
        drift_h_m=0.5,
        drift_v_m=0.5,
        drift_tau_s=5.0,
        vel_noise_m_s=0.0,
        lag_ms=0.0,
    )
    cfg = replace(IDEAL, imu=replace(IDEAL.imu, rate_hz=10.0), gps=gps)
    s = suite(cfg, seed=3)
    north = []
    for k in range(1, 12_001):  # 1200 s at 10 Hz = 240 correlation times
        g = s.sample(make_state(), k * 100_000).gps
        north.append(geodetic_to_ned(GeoPoint(g.lat_deg, g.lon_deg, g.alt_amsl_m), DEFAULT_HOME)[0])
    north = np.array(north)
    assert np.std(north) == pytest.approx(0.5, rel=0.2)
    lag1 = np.corrcoef(north[:-1], north[1:])[0, 1]
    assert lag1 == pytest.approx(math.exp(-0.1 / 5.0), abs=0.01)
    assert gps.eph_m == pytest.approx(math.sqrt(2) * 0.5)


def test_same_seed_same_readings_different_seed_different():
    cfg = SensorConfig()
    runs = []
    for seed in (7, 7, 8):
        s = suite(cfg, seed)
        runs.append([s.sample(make_state(), (k + 1) * STEP_US) for k in range(200)])
    assert runs[0] == runs[1]
    assert runs[0] != runs[2]


def test_bad_config_and_rng_are_refused_with_clear_errors():
    with pytest.raises(ValueError, match="accel_noise_m_s2"):
        ImuConfig(accel_noise_m_s2=-1.0)
    with pytest.raises(ValueError, match="rate_hz"):
        GpsConfig(rate_hz=0.0)
    with pytest.raises(ValueError, match="decimal_year"):
        MagConfig(decimal_year=1990.0)
    with pytest.raises(TypeError, match="Generator"):
        SensorSuite(SensorConfig(), 42, DEFAULT_HOME)  # type: ignore[arg-type]


def test_readings_are_the_same_from_a_snapshot_a_live_view_and_a_plain_state():
    """The kernel reads the truth as one vector: a VehicleModel snapshot (its own buffer), the
    live VehicleView and a hand-built VehicleState must give identical readings."""
    import dataclasses
    import warnings

    from sim.physics import VehicleModel, load_airframe

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        model = VehicleModel(load_airframe("x500"), spawn_alt_m=10.0, seed=5)
    view = model.view()
    suites = [suite(SensorConfig(), seed=4) for _ in range(3)]
    cmd = [model.hover_throttle() * 1.02] * 4
    for k in range(1, 401):  # 1 s: every sensor, GPS latency buffer included
        model.advance_fast(cmd, STEP_US * 1e-6, out=view.buf)
        snap = view.snapshot()
        plain = dataclasses.replace(snap)  # same numbers, no packed buffer
        t_us = k * STEP_US
        r = [s.sample(truth, t_us) for s, truth in zip(suites, (snap, view, plain), strict=True)]
        assert r[0] == r[1] == r[2]
    assert r[0].gps is not None and r[0].gps.fix_type == GPS_FIX_TYPE_3D_FIX


def test_latency_buffer_grows_beyond_its_first_size_and_keeps_the_lag():
    cfg = replace(IDEAL, gps=replace(IDEAL.gps, lag_ms=2000.0))
    s = suite(cfg)
    step_us = 1000  # 2000 truth rows inside the lag: the ring must grow past 256 rows
    for k in range(1, 5001):
        t_us = k * step_us
        r = s.sample(make_state(pos=(t_us * 1e-6, 0.0, -10.0), vel=(1.0, 0.0, 0.0)), t_us)
    assert r.gps is not None
    last = s.sample(make_state(pos=(5.001, 0.0, -10.0)), 5_100_000).gps
    assert last.measured_at_us == 5_100_000 - 2_000_000
    ned = geodetic_to_ned(GeoPoint(last.lat_deg, last.lon_deg, last.alt_amsl_m), DEFAULT_HOME)
    assert ned[0] == pytest.approx(3.1, abs=1e-6)
