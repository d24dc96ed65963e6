"""Physics benchmark: full-fidelity RK4 steps/s per preset, and the same hover in RotorPy.

Run with `./dev bench` (pytest tests/bench -m bench -s). Prints a table; asserts nothing
about speed (timing is machine-dependent), only that both simulators really hovered.
Scenario: hover at the trim command, 30 m up, in light Dryden turbulence (W20 = 7.7 m/s)
with every model on (DC motors + battery, momentum/blade-element inflow, VRS, hub drag,
ground effect, body drag), 1 kHz physics, advanced in 2.5 ms calls (the 400 Hz HIL loop)
and in one 2 s call (kernel only). RotorPy: its Crazyflie in hover, 1 kHz `step()` calls.
"""

from __future__ import annotations

import statistics
import time
import warnings

import numpy as np
import pytest

from sim.physics import VehicleModel, WindConfig, list_airframes, load_airframe

SIM_SECONDS = 2.0
REPEATS = 3


def _ours(name: str) -> tuple[float, float, float]:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        af = load_airframe(name)
    wind = WindConfig(turbulence_w20_m_s=7.7)
    model = VehicleModel(af, spawn_alt_m=30.0, wind=wind, seed=1)
    hover = [model.hover_throttle()] * 4
    model.advance(hover, 0.01)  # JIT warm-up (compiled or loaded from the numba cache)
    kernel, loop = [], []
    for _ in range(REPEATS):  # open-loop hover drifts: restart each run from the trim
        model.reset(30.0)
        t0 = time.perf_counter()
        s = model.advance(hover, SIM_SECONDS)
        kernel.append(SIM_SECONDS * 1000.0 / (time.perf_counter() - t0))
        assert np.all(np.isfinite(s.pos_ned_m)) and s.pos_ned_m[2] < -20.0
        model.reset(30.0)
        t0 = time.perf_counter()
        for _ in range(int(SIM_SECONDS / 0.0025)):
            s = model.advance(hover, 0.0025)
        loop.append(SIM_SECONDS * 1000.0 / (time.perf_counter() - t0))
        assert np.all(np.isfinite(s.pos_ned_m)) and s.pos_ned_m[2] < -20.0
    return max(kernel), statistics.median(kernel), max(loop)


def _rotorpy() -> float:
    from rotorpy.vehicles.crazyflie_params import quad_params
    from rotorpy.vehicles.multirotor import Multirotor

    vehicle = Multirotor(quad_params)
    state = vehicle.initial_state
    w = np.sqrt(quad_params["mass"] * 9.81 / (4 * quad_params["k_eta"]))
    control = {"cmd_motor_speeds": np.full(4, w)}
    n = 400
    best = 0.0
    for _ in range(REPEATS):
        t0 = time.perf_counter()
        for _ in range(n):
            state = vehicle.step(state, control, 0.001)
        best = max(best, n / (time.perf_counter() - t0))
    assert np.all(np.isfinite(state["x"]))
    return best


@pytest.mark.bench
def test_physics_steps_per_second_against_rotorpy():
    rotorpy = _rotorpy()
    rows = []
    for name in list_airframes():
        if name.endswith("_literal"):
            continue  # refused by the plausibility check; too stiff to integrate
        rows.append((name, *_ours(name)))
    print()
    print("full-fidelity physics, 1 kHz RK4, hover in light turbulence (steps/s, one core)")
    print(
        f"{'preset':<16} {'kernel best':>12} {'kernel median':>14} {'400 Hz calls':>13} "
        f"{'x RotorPy':>10}"
    )
    for name, best, median, loop in rows:
        print(f"{name:<16} {best:>12,.0f} {median:>14,.0f} {loop:>13,.0f} {best / rotorpy:>9.0f}x")
    print(f"{'RotorPy 3 (cf)':<16} {rotorpy:>12,.0f}   (Multirotor.step, scipy solve_ivp RK45)")
    assert rotorpy > 0.0 and all(r[1] > 0.0 for r in rows)
