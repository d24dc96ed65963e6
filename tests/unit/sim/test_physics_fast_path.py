"""The lockstep fast path (`advance_fast` + `VehicleView`) equals `advance()` + `state()`."""

from __future__ import annotations

import dataclasses
import warnings

import numpy as np
import pytest

from sim.physics import Gust, VehicleModel, VehicleView, WindConfig, load_airframe
from sim.physics import layout as L

STEP_S = 0.0025


def _af(name="x500"):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return load_airframe(name)


def _pair(airframe, **kwargs):
    return VehicleModel(airframe, **kwargs), VehicleModel(airframe, **kwargs)


def _assert_same(state, view):
    snap = view.snapshot()
    for field in dataclasses.fields(state):
        a = getattr(state, field.name)
        b = getattr(snap, field.name)
        assert np.array_equal(a, b), (field.name, a, b)
        assert np.array_equal(np.signbit(a), np.signbit(b)), field.name


def _fly_both(old, fast, commands, duration_s=STEP_S):
    view = fast.view()
    for cmd in commands:
        state = old.advance(cmd, duration_s)
        fast.advance_fast(np.asarray(cmd, dtype=np.float64), duration_s, out=view.buf)
        assert np.array_equal(old.state_vector(), fast.state_vector())
        _assert_same(state, view)
    return state


@pytest.mark.parametrize("name", ["x500", "iris", "kisilowski2020", "crazyflie"])
def test_fast_path_matches_snapshot_path_in_turbulent_manoeuvres(name):
    wind = WindConfig(
        steady_ned_m_s=(2.0, -1.0, 0.0),
        turbulence_w20_m_s=7.7,
        gusts=(Gust(start_s=0.2, duration_s=0.3, peak_ned_m_s=(3.0, 0.0, 1.0)),),
    )
    old, fast = _pair(_af(name), spawn_alt_m=20.0, wind=wind, seed=7)
    hover = old.hover_throttle()
    rng = np.random.default_rng(1)
    commands = [np.clip(hover + rng.normal(0.0, 0.15, 4), -0.2, 1.2) for _ in range(300)]
    state = _fly_both(old, fast, commands)
    assert abs(state.pos_ned_m[2] + 20.0) < 20.0  # it really flew, not NaN


def test_fast_path_matches_through_takeoff_touchdown_and_ground_friction():
    old, fast = _pair(_af("x500"), seed=2)
    hover = old.hover_throttle()
    state = _fly_both(old, fast, [[hover * 1.3] * 4] * 300)
    assert state.pos_ned_m[2] < -0.3 and not state.on_ground  # took off
    state = _fly_both(old, fast, [[0.0, -0.0, 0.0, 0.0]] * 600 + [[0.3, 0.0, 0.3, 0.0]] * 40)
    assert state.on_ground  # came back down, then yawed on the ground


def test_fast_path_matches_for_first_order_motors_and_inductive_windings():
    base = _af("x500")
    for motor in (
        dataclasses.replace(base.motor, model="first_order"),
        dataclasses.replace(base.motor, inductance_h=2e-5),
    ):
        af = dataclasses.replace(base, motor=motor)
        old, fast = _pair(af, spawn_alt_m=5.0, seed=4, physics_rate_hz=4000.0)
        hover = old.hover_throttle()
        _fly_both(old, fast, [[hover, hover * 1.1, hover, hover * 0.9]] * 100)


def test_mixing_paths_and_durations_keeps_one_trajectory():
    old, fast = _pair(_af("iris"), spawn_alt_m=10.0, wind=WindConfig(turbulence_w20_m_s=5.0))
    hover = [old.hover_throttle()] * 4
    view = VehicleView()
    for k, duration in enumerate([0.0025, 0.0025, 0.001, 0.0, 0.01, 0.0025, 0.004]):
        state = old.advance(hover, duration)
        if k % 2:
            fast.advance(hover, duration)
            fast.outputs_into(view.buf)
        else:
            fast.advance_fast(hover, duration, out=view.buf)  # a list works too
        _assert_same(state, view)
    fast.reset(10.0)
    old.reset(10.0)
    fast.advance_fast(np.array(hover), 0.0025)
    fast.outputs_into(view.buf)
    _assert_same(old.advance(hover, 0.0025), view)


def test_view_layout_indices_name_the_state_fields():
    model = VehicleModel(_af())
    model.reset(3.0, motor_omega_rad_s=(0.0, 0.0, 0.0, 0.0))
    model.advance([0.0] * 4, 0.05)
    view = model.view()
    state = model.state()
    assert view.buf[L.V_TIME] == state.time_s == pytest.approx(0.05)
    assert np.array_equal(view.buf[L.V_POS : L.V_POS + 3], state.pos_ned_m)
    assert view.buf[L.V_VEL + 2] > 0.4  # falling after 50 ms with the motors off
    assert view.buf[L.V_BATT_SOC] == state.battery_soc
    assert view.buf[L.V_ON_GROUND] == 0.0
    assert L.N_VIEW == L.V_ON_GROUND + 1
    assert len(dataclasses.fields(state)) == 17  # every VehicleState field has a V_ slot


def test_view_arrays_are_read_only_and_live():
    model = VehicleModel(_af())
    model.reset(3.0, motor_omega_rad_s=(0.0, 0.0, 0.0, 0.0))
    view = model.view()
    z0 = float(view.pos_ned_m[2])
    with pytest.raises(ValueError):
        view.pos_ned_m[0] = 1.0
    model.advance_fast(np.zeros(4), 0.1, out=view.buf)
    assert view.pos_ned_m[2] > z0 + 0.04  # same array object, new numbers
    kept = view.snapshot()
    model.advance_fast(np.zeros(4), 0.1, out=view.buf)
    assert kept.pos_ned_m[2] < view.pos_ned_m[2]  # the snapshot did not move


def test_fast_path_rejects_bad_input_without_stepping():
    model = VehicleModel(_af())
    x0 = model.state_vector()
    with pytest.raises(ValueError, match="finite"):
        model.advance_fast(np.array([0.5, np.nan, 0.5, 0.5]), STEP_S)
    with pytest.raises(ValueError, match="4 numbers"):
        model.advance_fast([0.5, 0.5, 0.5], STEP_S)
    with pytest.raises(ValueError, match="4 numbers"):
        model.advance_fast(np.zeros(5), STEP_S)
    with pytest.raises(ValueError, match="duration_s"):
        model.advance_fast(np.zeros(4), -1.0)
    with pytest.raises(ValueError, match="duration_s"):
        model.advance_fast(np.zeros(4), float("inf"))
    with pytest.raises(ValueError, match="out must be"):
        model.advance_fast(np.zeros(4), STEP_S, out=np.zeros(L.N_VIEW, dtype=np.float32))
    with pytest.raises(ValueError, match="out must be"):
        model.outputs_into(np.zeros(3))
    with pytest.raises(ValueError, match="buf must be"):
        VehicleView(np.zeros(10))
    assert np.array_equal(model.state_vector(), x0)


def test_fast_path_refuses_a_too_stiff_airframe_like_advance():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        af = load_airframe("kisilowski2020_literal", force=True)
    model = VehicleModel(af)
    with pytest.raises(ValueError, match="too stiff"):
        model.advance_fast(np.zeros(4), STEP_S)


def test_snapshots_are_independent_copies_with_the_dataclass_behaviour():
    """advance() snapshots are views into one fresh vector per call: a kept state does not
    move, fields/replace/pickle behave as for any VehicleState."""
    import pickle

    model = VehicleModel(_af(), spawn_alt_m=5.0, seed=3)
    hover = [model.hover_throttle()] * 4
    kept = model.advance([0.0] * 4, 0.05)
    z_kept = float(kept.pos_ned_m[2])
    later = model.advance(hover, 0.05)
    assert float(kept.pos_ned_m[2]) == z_kept != float(later.pos_ned_m[2])
    assert len(dataclasses.fields(kept)) == 17
    moved = dataclasses.replace(kept, time_s=1.0)
    assert moved.time_s == 1.0 and np.array_equal(moved.pos_ned_m, kept.pos_ned_m)
    thawed = pickle.loads(pickle.dumps(kept))
    assert np.array_equal(thawed.q_wxyz, kept.q_wxyz) and thawed.on_ground == kept.on_ground
    with pytest.raises(dataclasses.FrozenInstanceError):
        kept.time_s = 2.0  # type: ignore[misc]


def test_refused_command_leaves_the_noise_stream_untouched():
    a, b = _pair(_af("iris"), spawn_alt_m=10.0, wind=WindConfig(turbulence_w20_m_s=5.0), seed=9)
    hover = [a.hover_throttle()] * 4
    with pytest.raises(ValueError, match="finite"):
        a.advance([0.5, float("nan"), 0.5, 0.5], STEP_S)
    with pytest.raises(ValueError, match="finite"):
        a.advance_fast(np.array([0.5, 0.5, float("inf"), 0.5]), STEP_S)
    for _ in range(5):
        a.advance(hover, STEP_S)
        b.advance(hover, STEP_S)
    assert np.array_equal(a.state_vector(), b.state_vector())
