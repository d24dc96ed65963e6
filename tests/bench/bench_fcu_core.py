"""Cost of Autopilot.step in CPython (GUIDED hover and an AUTO leg on the sim, sensors included)
and the in-process Loop's real-time factor (sim s per CPU s of this process)."""

import time

import pytest

from fcu.core import CopterMode
from fcu.core.estimator.geodesy import ne_m_to_lla
from fcu.core.mission import Cmd, Frame, MissionItem, MissionType

pytestmark = [pytest.mark.bench, pytest.mark.filterwarnings("ignore:airframe")]
REL = Frame.GLOBAL_RELATIVE_ALT_INT
REPEATS = 5  # best of: the machine is shared, the minimum is the least disturbed figure


def _capture(loop, seconds: float) -> list:
    frames = []
    orig = loop.ap.step

    def capture(frame):
        frames.append(frame)
        return orig(frame)

    loop.ap.step = capture  # type: ignore[method-assign]
    loop.run(seconds)
    loop.ap.step = orig  # type: ignore[method-assign]
    return frames


def _replay_us(ap, frames: list) -> float:
    """CPU µs per step replaying `frames` (GPS dropped) on `ap`, best of REPEATS passes."""
    best = float("inf")
    for _ in range(REPEATS):
        base = ap._time_us
        t0 = time.process_time()
        for k, f in enumerate(frames):
            ap.step(type(f)(base + (k + 1) * 2500, f.imu, f.baro, f.mag, None, f.battery, f.truth))
        best = min(best, (time.process_time() - t0) / len(frames) * 1e6)
    return best


def test_autopilot_step_cost_in_hover():
    from tests.integration.harness import Loop

    loop = Loop()
    loop.wait_ready()
    loop.ap.set_mode(CopterMode.GUIDED)
    loop.ap.arm()
    loop.ap.takeoff(5.0)
    loop.run(4.0)
    frames = _capture(loop, 5.0)
    per_step_us = _replay_us(loop.ap, frames)
    n = len(frames)
    print(f"\nAutopilot.step: {per_step_us:.1f} µs per call over {n} calls (GUIDED hover)")
    assert loop.ap.mode.number is CopterMode.GUIDED and loop.ap.armed
    assert per_step_us > 0


def test_autopilot_step_cost_on_an_auto_leg():
    from tests.integration.harness import Loop

    loop = Loop()

    def at(n: float, e: float, alt: float) -> MissionItem:
        lat, lon = ne_m_to_lla(n, e, loop.home.lat_deg, loop.home.lon_deg)
        return MissionItem(Cmd.NAV_WAYPOINT, REL, x=lat, y=lon, z=alt)

    items = [MissionItem(Cmd.NAV_TAKEOFF, REL, z=10.0), at(200.0, 0.0, 10.0),
             MissionItem(Cmd.NAV_LAND, REL)]  # fmt: skip
    loop.wait_ready()
    assert loop.ap.replace_plan(MissionType.MISSION, items) == 0
    loop.ap.set_mode(CopterMode.GUIDED)
    loop.ap.arm()
    loop.ap.start_mission()
    loop.run(12.0)  # climbed, flying the 200 m leg
    frames = _capture(loop, 5.0)
    assert loop.ap.mode.number is CopterMode.AUTO and loop.ap.mission_progress[0] == 2
    per_step_us = _replay_us(loop.ap, frames)
    print(f"\nAutopilot.step: {per_step_us:.1f} µs per call over {len(frames)} calls (AUTO leg)")
    assert per_step_us > 0


def test_in_process_loop_real_time_factor_in_hover():
    from tests.integration.harness import Loop

    loop = Loop()
    loop.wait_ready()
    loop.ap.set_mode(CopterMode.GUIDED)
    loop.ap.arm()
    loop.ap.takeoff(5.0)
    loop.run(2.0)
    best = 0.0
    for _ in range(3):
        t0 = time.process_time()
        loop.run(5.0)
        best = max(best, 5.0 / (time.process_time() - t0))
    print(f"\nin-process Loop (physics + sensors + fcu): {best:.1f} sim-s per CPU-s (hover)")
    assert best > 0
