"""Physics benchmark: full-fidelity RK4 steps/s per preset, and the same hover in RotorPy.

Run with `./dev bench` (pytest tests/bench -m bench -s). Prints tables; asserts nothing
about speed (timing is machine-dependent), only that the simulators really hovered.
Scenario: hover at the trim command, 30 m up, in light Dryden turbulence (W20 = 7.7 m/s)
with every model on (DC motors + battery, momentum/blade-element inflow, VRS, hub drag,
ground effect, body drag), 1 kHz physics, advanced in 2.5 ms calls (the 400 Hz HIL loop)
and in one 2 s call (kernel only). RotorPy: its Crazyflie in hover, 1 kHz `step()` calls.

Per 400 Hz cycle (issue 3/10 figure): physics (3 RK4 sub-steps) + sensors on both paths the
product uses — `VehicleModel.advance` + `SensorSuite.sample` (the in-process harness and
sweeps) and `SimWorld.step` (the HIL / lockstep world) — replaying the commands of a
closed-loop altitude hold, thread CPU time, best of N.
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


LOCKSTEP_STEPS = 800  # 2 s of 400 Hz lockstep
LOCKSTEP_REPEATS = 5


def _lockstep_us(name: str, turbulence_w20_m_s: float) -> tuple[float, float, float, float]:
    """Best-of-N µs per 2.5 ms lockstep step (CPU time of this thread, so other processes'
    load on a shared machine inflates it less): snapshot path, fast path with and without the
    view, and the kernel floor (3 RK4 sub-steps + one output evaluation, no Python)."""
    from sim.physics import layout as L
    from sim.physics.dynamics import advance_mem

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        af = load_airframe(name)
    wind = WindConfig(turbulence_w20_m_s=turbulence_w20_m_s)
    model = VehicleModel(af, spawn_alt_m=30.0, wind=wind, seed=1)
    hover = np.full(4, model.hover_throttle())
    view = model.view()
    model.advance(hover, 0.01)
    model.advance_fast(hover, 0.0025, out=view.buf)  # warm-up (numba cache)

    def best(run) -> float:
        times = []
        for _ in range(LOCKSTEP_REPEATS):
            model.reset(30.0)
            t0 = time.thread_time()
            run()
            times.append(time.thread_time() - t0)
        return min(times) / LOCKSTEP_STEPS * 1e6

    def old() -> None:
        for _ in range(LOCKSTEP_STEPS):
            model.advance(hover, 0.0025)

    def fast() -> None:
        for _ in range(LOCKSTEP_STEPS):
            model.advance_fast(hover, 0.0025, out=view.buf)

    def fast_no_view() -> None:
        for _ in range(LOCKSTEP_STEPS):
            model.advance_fast(hover, 0.0025)

    noise = np.zeros((3, L.N_NOISE))
    mem = model._mem.copy()  # the model memory with a fresh-noise header: no RNG, no refills
    mem[L.M_HDR, L.M_N_STEPS] = 3
    mem[L.M_HDR, L.M_DT] = 0.0025 / 3
    mem[L.M_HDR, L.M_FRESH] = 1.0
    c0, c1, c2, c3 = hover.tolist()

    def kernel() -> None:
        mem[L.M_X, : L.N_STATE] = model._x
        for _ in range(LOCKSTEP_STEPS):  # same work, one numba call per step
            advance_mem(mem, noise, view.buf, c0, c1, c2, c3)

    result = best(old), best(fast), best(fast_no_view), best(kernel)
    assert np.all(np.isfinite(view.buf)) and view.pos_ned_m[2] < -20.0
    return result


@pytest.mark.bench
def test_lockstep_step_cost_snapshot_vs_fast_path():
    rows = []
    for name in ("kisilowski2020", "x500", "iris"):
        for w20 in (0.0, 7.7):
            rows.append((name, w20, *_lockstep_us(name, w20)))
    print()
    print("µs per 400 Hz lockstep step (advance 2.5 ms = 3 RK4 sub-steps + read-out), thread CPU")
    print(
        f"{'preset':<16} {'W20 m/s':>7} {'advance+state':>14} {'fast+view':>10} "
        f"{'fast only':>10} {'kernel':>7} {'speed-up':>9}"
    )
    for name, w20, old, fast, fast_nv, kern in rows:
        print(
            f"{name:<16} {w20:>7.1f} {old:>14.1f} {fast:>10.1f} {fast_nv:>10.1f} {kern:>7.1f} "
            f"{old / fast:>8.1f}x"
        )
    assert all(r[3] > 0.0 for r in rows)


CYCLE_US = 2500
CYCLE_STEPS = 800  # 2 s of 400 Hz
CYCLE_REPEATS = 7


def _hold_commands(model: VehicleModel, n: int, seed: int) -> list[tuple[float, ...]]:
    """n commands of a closed-loop altitude hold (PD on NED z and vz, seeded per-motor
    dither of 0.2 %), as an autopilot would send them: tuples of 4 floats."""
    rng = np.random.default_rng(seed)
    hover = model.hover_throttle()
    z_sp = float(model.state().pos_ned_m[2])
    cmds = []
    state = model.state()
    for _ in range(n):
        z, vz = float(state.pos_ned_m[2]), float(state.vel_ned_m_s[2])
        base = hover * (1.0 + 0.4 * (z - z_sp) + 0.15 * vz)
        cmd = tuple(float(c) for c in np.clip(base + 0.002 * rng.standard_normal(4), 0.0, 1.0))
        cmds.append(cmd)
        state = model.advance(cmd, CYCLE_US * 1e-6)
    return cmds


def _cycle_us(name: str) -> tuple[float, float, float, float]:
    """Best-of-N thread-CPU µs per 400 Hz cycle: (advance, sample, advance + sample, SimWorld.step)
    replaying the same closed-loop commands from the same state on both paths."""
    from sim.geo import DEFAULT_HOME
    from sim.sensors import SensorConfig, SensorSuite
    from sim.world import SimWorld

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        af = load_airframe(name)

    def model() -> VehicleModel:
        return VehicleModel(af, spawn_alt_m=10.0, seed=1)

    rec = model()
    _hold_commands(rec, 400, seed=2)  # settle
    x0 = rec.state_vector()
    cmds = _hold_commands(rec, CYCLE_STEPS, seed=3)
    harness = model()
    sensors = SensorSuite(SensorConfig(), np.random.default_rng(11), DEFAULT_HOME)
    world = SimWorld(
        model(),
        SensorSuite(SensorConfig(), np.random.default_rng(11), DEFAULT_HOME),
        step_us=CYCLE_US,
        spawn_alt_m=10.0,
        on_divergence=None,
    )
    tt = time.thread_time
    adv, samp, both, step = [], [], [], []
    for _ in range(CYCLE_REPEATS):
        harness._x[:] = x0
        t_adv = t_samp = 0.0
        t_us = 0
        for cmd in cmds:
            t0 = tt()
            state = harness.advance(cmd, CYCLE_US * 1e-6)
            t1 = tt()
            t_us += CYCLE_US
            sensors.sample(state, t_us)
            t_adv += t1 - t0
            t_samp += tt() - t1
        adv.append(t_adv)
        samp.append(t_samp)
        harness._x[:] = x0
        t_us = 0
        t0 = tt()
        for cmd in cmds:
            state = harness.advance(cmd, CYCLE_US * 1e-6)
            t_us += CYCLE_US
            sensors.sample(state, t_us)
        both.append(tt() - t0)
        assert abs(float(state.pos_ned_m[2]) + 10.0) < 1.0  # it really held its altitude
        world.model._x[:] = x0
        t0 = tt()
        for cmd in cmds:
            world.step(cmd)
        step.append(tt() - t0)
        assert world.divergences == 0 and abs(float(world.state.pos_ned_m[2]) + 10.0) < 1.0
    per = 1e6 / CYCLE_STEPS
    return min(adv) * per, min(samp) * per, min(both) * per, min(step) * per


@pytest.mark.bench
def test_cycle_cost_physics_and_sensors_on_both_paths():
    rows = [(name, *_cycle_us(name)) for name in ("kisilowski2020", "x500", "iris")]
    print()
    print(
        "µs per 400 Hz cycle (3 RK4 sub-steps + sensors), closed-loop altitude hold at 10 m, "
        "thread CPU, best of 7"
    )
    print(
        f"{'preset':<16} {'advance':>8} {'sample':>7} {'advance+sample':>15} "
        f"{'SimWorld.step':>14} {'sim-only vehicles/core':>22}"
    )
    for name, adv, samp, both, step in rows:
        print(
            f"{name:<16} {adv:>8.1f} {samp:>7.1f} {both:>15.1f} {step:>14.1f} "
            f"{CYCLE_US / max(both, step):>22.0f}"
        )
    print("(advance and sample are timed call by call; advance+sample is the loop timed whole)")
    assert all(r[3] > 0.0 and r[4] > 0.0 for r in rows)
