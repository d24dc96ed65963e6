"""Pacing of the HIL server: sim time vs an injected wall clock (no sleeping in tests)."""

from __future__ import annotations

import pytest

from sim.pacing import ManualWallClock, PacedClock, parse_speed


def test_real_time_pacing_waits_until_sim_time_is_due():
    wall = ManualWallClock(100.0)
    clock = PacedClock(1.0, wall)
    assert clock.delay_s(1_000_000) == pytest.approx(1.0)
    wall.advance(0.4)
    assert clock.delay_s(1_000_000) == pytest.approx(0.6)
    assert clock.now_us() == 400_000
    wall.advance(0.7)
    assert clock.delay_s(1_000_000) == 0.0


def test_speed_n_runs_n_times_faster_and_max_never_waits():
    wall = ManualWallClock()
    assert PacedClock(4.0, wall).delay_s(1_000_000) == pytest.approx(0.25)
    assert PacedClock(None, wall).delay_s(10**12) == 0.0


def test_changing_speed_reanchors_without_a_jump():
    wall = ManualWallClock()
    clock = PacedClock(1.0, wall)
    wall.advance(2.0)
    clock.set_speed(10.0, 2_000_000)
    assert clock.delay_s(3_000_000) == pytest.approx(0.1)


def test_falling_far_behind_reanchors_instead_of_sprinting():
    wall = ManualWallClock()
    clock = PacedClock(1.0, wall)
    wall.advance(5.0)  # e.g. a debugger pause
    assert clock.delay_s(2500) == 0.0
    assert clock.delay_s(5000) == pytest.approx(0.0025)


def test_parse_speed():
    assert parse_speed("1") == 1.0
    assert parse_speed("25") == 25.0
    assert parse_speed("max") is None
    for bad in ("-1", "nan", "fast", "inf x"):
        with pytest.raises(ValueError, match="speed"):
            parse_speed(bad)
    with pytest.raises(ValueError):
        PacedClock(0.0)


def test_a_pacing_quantum_makes_its_steps_due_together_at_its_start():
    wall = ManualWallClock()
    clock = PacedClock(1.0, wall, quantum_us=10_000)
    assert clock.delay_s(10_000) == pytest.approx(0.010)  # first step of the 2nd quantum
    wall.advance(0.010)
    for t_us in (10_000, 12_500, 15_000, 17_500):  # the rest of it: due now, run back to back
        assert clock.delay_s(t_us) == 0.0
    assert clock.delay_s(20_000) == pytest.approx(0.010)  # the next one waits a quantum
    exact = PacedClock(1.0, ManualWallClock(), quantum_us=0)
    assert exact.delay_s(17_500) == pytest.approx(0.0175)
    with pytest.raises(ValueError, match="quantum"):
        PacedClock(1.0, wall, quantum_us=-1)
