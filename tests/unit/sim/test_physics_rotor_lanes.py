"""The four-rotor lockstep solve (`rotor_lanes.rotor_loads4`) against the one-rotor reference.

Each lane must give bit for bit the eight numbers of `rotor_aero.rotor_loads_with` for its
rotor (the lockstep only interleaves the rotors' Newton steps), over every path of the solve:
stopped rotor, inflow model off, hover in still air, climb, axial descent through the vortex
ring and windmill states, descent with in-plane speed (the general solver's fallback), climb
beyond the blades' reach, ground effect and the VRS fluctuation.
"""

from __future__ import annotations

import itertools
import warnings

import numpy as np
import pytest

from sim.physics import EnvironmentConfig, VehicleModel, load_airframe
from sim.physics import layout as L
from sim.physics.dynamics import air_density
from sim.physics.entry import entry_point
from sim.physics.rotor_aero import rotor_constants, rotor_loads_with
from sim.physics.rotor_lanes import LANE_GENERAL, rotor_loads4


def _params(name: str = "x500", **env) -> np.ndarray:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        af = load_airframe(name)
    return VehicleModel(af, environment=EnvironmentConfig(**env)).params


def _lanes(p, rows, vrs_on: bool, ge_on: bool):
    """rotor_loads4 on 4 input rows (omega, vx, vy, vz, noise, ge_height): outputs, modes."""
    y = np.zeros(L.N_OUT)
    for i, (w, vx, vy, vz, noise, ge_h) in enumerate(rows):
        y[L.Y_L_W + i] = w
        y[L.Y_L_VX + i] = vx
        y[L.Y_L_VY + i] = vy
        y[L.Y_L_VZ + i] = vz
        y[L.Y_L_NOISE + i] = noise
        y[L.Y_L_GE_H + i] = ge_h
    rc = rotor_constants(air_density(-10.0, p), p)
    rotor_loads4(y, rc, p, vrs_on, ge_on)
    out = [
        (
            y[L.Y_THRUST + i],
            y[L.Y_ROTOR_Q + i],
            y[L.Y_L_HFX + i],
            y[L.Y_L_HFY + i],
            y[L.Y_L_RMX + i],
            y[L.Y_L_RMY + i],
            y[L.Y_INDUCED_V + i],
        )
        for i in range(4)
    ]
    return out, [y[L.Y_L_MODE + i] for i in range(4)], rc


def _reference(p, row, rc, vrs_on: bool, ge_on: bool):
    w, vx, vy, vz, noise, ge_h = row
    t, q, hfx, hfy, rmx, rmy, v_i, _sev = rotor_loads_with(
        w, vx, vy, vz, rc, p, vrs_on, noise, ge_h, ge_on, p[L.P_GE_MAX]
    )
    return (t, q, hfx, hfy, rmx, rmy, v_i)


# (omega rad/s, hub air velocity FRD m/s, VRS noise, disc height m): every solver path
_W = (0.0, 1e-7, 150.0, 700.0)
_V = [
    (0.0, 0.0, 0.0),  # hover in still air (closed form)
    (0.3, -0.2, -0.05),  # slow climb, turbulence-like
    (0.0, 0.0, -4.0),  # axial climb
    (0.0, 0.0, -200.0),  # climbing faster than the blades push air: no thrust
    (0.1, 0.0, 0.02),  # barely descending
    (0.0, 0.0, 6.0),  # axial descent: vortex ring
    (0.0, 0.0, 25.0),  # fast axial descent: windmill
    (2.0, 1.0, 8.0),  # descent with some in-plane speed
    (14.0, -6.0, 5.0),  # descent in fast forward flight: the general solver
    (20.0, 3.0, 0.0),  # level forward flight
]
_ROWS = [
    (w, *v, noise, ge_h)
    for w, v, (noise, ge_h) in itertools.product(_W, _V, ((0.0, 30.0), (1.7, 0.05)))
]


@pytest.mark.parametrize("vrs_on, ge_on", [(True, True), (False, False), (True, False)])
def test_lanes_equal_the_one_rotor_solver_bit_for_bit_on_every_path(vrs_on, ge_on):
    p = _params()
    modes_seen = set()
    for start in range(0, len(_ROWS), 4):
        rows = _ROWS[start : start + 4]
        rows += [_ROWS[0]] * (4 - len(rows))
        out, modes, rc = _lanes(p, rows, vrs_on, ge_on)
        modes_seen.update(modes)
        for i, row in enumerate(rows):
            assert out[i] == _reference(p, row, rc, vrs_on, ge_on), row
    assert LANE_GENERAL in modes_seen  # the fallback path really ran


def test_lanes_mix_paths_across_rotors_without_crosstalk():
    """One rotor's path (stopped, windmill, general, climb) does not change another's."""
    p = _params()
    rows = [
        (0.0, 0.0, 0.0, 3.0, 0.0, 30.0),
        (700.0, 0.0, 0.0, 25.0, 0.5, 30.0),
        (700.0, 14.0, -6.0, 5.0, -1.0, 0.1),
        (700.0, 0.3, -0.2, -0.05, 0.0, 30.0),
    ]
    mixed, _, rc = _lanes(p, rows, True, True)
    for i, row in enumerate(rows):
        alone, _, _ = _lanes(p, [row] * 4, True, True)
        assert mixed[i] == alone[0] == _reference(p, row, rc, True, True)
    assert mixed[0] == (0.0,) * 7  # stopped rotor: no loads at all


def test_lanes_with_the_inflow_model_off_give_the_quadratic_laws():
    p = _params(rotor_inflow=False)
    rows = [(700.0, 3.0, -1.0, 2.0, 0.0, 30.0)] * 4
    out, _, rc = _lanes(p, rows, True, False)
    rho_ratio = rc[0]
    assert out[0][0] == p[L.P_B] * 700.0**2 * rho_ratio  # T = b w^2
    assert out[0][1] == p[L.P_D] * 700.0**2 * rho_ratio  # Q = d w^2
    assert out[0] == _reference(p, rows[0], rc, True, False)


def test_entry_point_of_a_typed_kernel_skips_the_dispatcher_with_the_same_result():
    from sim.physics.dynamics import advance_mem, outputs

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        model = VehicleModel(load_airframe("x500"), spawn_alt_m=10.0)
    fast = entry_point(advance_mem)
    assert fast is not advance_mem and callable(fast)
    assert entry_point(outputs) is outputs  # compiled lazily: no single signature
    assert entry_point(len) is len
    noise = np.zeros((3, L.N_NOISE))
    mem_a = model._mem.copy()
    mem_b = model._mem.copy()
    for mem in (mem_a, mem_b):
        mem[L.M_HDR, L.M_N_STEPS] = 3
        mem[L.M_HDR, L.M_DT] = 0.0025 / 3
        mem[L.M_HDR, L.M_FRESH] = 1.0
    va, vb = np.zeros(L.N_VIEW), np.zeros(L.N_VIEW)
    assert fast(mem_a, noise, va, 0.6, 0.6, 0.6, 0.6) == advance_mem(
        mem_b, noise, vb, 0.6, 0.6, 0.6, 0.6
    )
    assert np.array_equal(mem_a, mem_b) and np.array_equal(va, vb)
    with pytest.raises(TypeError):
        fast(mem_a, noise, va, None, 0.6, 0.6, 0.6)  # still checks its arguments
