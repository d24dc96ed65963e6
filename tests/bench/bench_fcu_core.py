"""Cost of Autopilot.step in CPython (hovering in GUIDED on the sim, sensors included)."""

import time

import pytest

from fcu.core import CopterMode

pytestmark = [pytest.mark.bench, pytest.mark.filterwarnings("ignore:airframe")]


def test_autopilot_step_cost_in_hover():
    from tests.integration.harness import Loop

    loop = Loop()
    loop.wait_ready()
    loop.ap.set_mode(CopterMode.GUIDED)
    loop.ap.arm()
    loop.ap.takeoff(5.0)
    loop.run(4.0)
    frames = []
    orig = loop.ap.step

    def capture(frame):
        frames.append(frame)
        return orig(frame)

    loop.ap.step = capture  # type: ignore[method-assign]
    loop.run(5.0)
    loop.ap.step = orig  # type: ignore[method-assign]
    # replay the captured frames through a fresh timing loop on the same autopilot
    ap = loop.ap
    base = frames[-1].time_us
    n = len(frames)
    t0 = time.perf_counter()
    for k, f in enumerate(frames):
        ap.step(type(f)(base + (k + 1) * 2500, f.imu, f.baro, f.mag, None, f.battery, f.truth))
    per_step_us = (time.perf_counter() - t0) / n * 1e6
    print(f"\nAutopilot.step: {per_step_us:.1f} µs per call over {n} calls (GUIDED hover)")
    assert per_step_us > 0
