"""VehicleState snapshots from the model: fields built lazily from one buffer, same numbers."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from sim.physics import VehicleModel, VehicleState, load_airframe
from sim.physics import layout as L


def _model() -> VehicleModel:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return VehicleModel(load_airframe("x500"), spawn_alt_m=5.0, seed=2)


def test_snapshot_fields_are_views_and_numbers_of_its_buffer():
    model = _model()
    state = model.advance([0.6, 0.55, 0.6, 0.55], 0.05)
    buf = state._buf
    assert np.shares_memory(state.pos_ned_m, buf) and np.shares_memory(state.q_wxyz, buf)
    assert state.pos_ned_m.tolist() == buf[L.V_POS : L.V_POS + 3].tolist()
    assert state.rotor_thrust_n.tolist() == buf[L.V_THRUST : L.V_THRUST + 4].tolist()
    assert type(state.time_s) is float and state.time_s == pytest.approx(0.05, abs=1e-12)
    assert type(state.battery_voltage_v) is float and 14.0 < state.battery_voltage_v < 16.8
    assert type(state.on_ground) is bool and state.on_ground is False
    assert state.pos_ned_m is state.pos_ned_m  # built once, then a plain slot read
    again = model.state()  # same instant, evaluated again: the same numbers
    for name in VehicleState.__dataclass_fields__:
        assert np.array_equal(getattr(state, name), getattr(again, name)), name


def test_constructed_state_has_no_buffer_and_unknown_names_raise():
    state = _model().state()
    plain = VehicleState(**{n: getattr(state, n) for n in VehicleState.__dataclass_fields__})
    assert getattr(plain, "_buf", None) is None
    assert np.array_equal(plain.vel_ned_m_s, state.vel_ned_m_s)
    with pytest.raises(AttributeError, match="no attribute 'altitude'"):
        _ = state.altitude  # type: ignore[attr-defined]
    assert "pos_ned_m=array(" in repr(state)
