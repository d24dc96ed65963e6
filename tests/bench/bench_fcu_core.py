"""Cost of Autopilot.step in CPython (GUIDED hover and an AUTO leg on the sim, sensors included),
of Autopilot.internals() / internals_plain() (the recorder's 50 Hz snapshot, and its JSON),
of the in-process harness's frame building, and the in-process Loop's real-time factor (sim s
per CPU s of this process).

Issue 3 target: Autopilot.step <= 11 µs in GUIDED hover and on an AUTO leg, internals() <= 6 µs.
The breakdown test times each stage of a step (estimator kernel + NavState, failsafes (the
battery at 10 Hz, GCS/RC only when they can fire), flight mode incl. the fused xy + z
controller kernel, the inner-loop kernel: attitude -> rate -> mixer -> motors -> land detector,
and the rest of `step`) in GUIDED, AUTO, LOITER, STABILIZE and LAND.
"""

import time

import pytest

from fcu.core import CopterMode, PilotInput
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


def _fly_to(kind: str):
    """A Loop flying steadily in `kind` (guided / auto / loiter / stabilize / land)."""
    from tests.integration.harness import Loop

    loop = Loop()
    loop.wait_ready()
    if kind == "auto":
        lat, lon = ne_m_to_lla(200.0, 0.0, loop.home.lat_deg, loop.home.lon_deg)
        items = [MissionItem(Cmd.NAV_TAKEOFF, REL, z=10.0),
                 MissionItem(Cmd.NAV_WAYPOINT, REL, x=lat, y=lon, z=10.0),
                 MissionItem(Cmd.NAV_LAND, REL)]  # fmt: skip
        assert loop.ap.replace_plan(MissionType.MISSION, items) == 0
        loop.ap.set_mode(CopterMode.GUIDED)
        loop.ap.arm()
        loop.ap.start_mission()
        loop.run(12.0)
        return loop
    loop.ap.set_mode(CopterMode.GUIDED)
    loop.ap.arm()
    loop.ap.takeoff(5.0)
    loop.run(6.0)
    if kind in ("loiter", "stabilize"):
        # sticks centred at mid throttle; when the (single) input times out the RC failsafe
        # only re-centres them (FS_THR_ENABLE 0), so the vehicle keeps flying the mode
        loop.params.set("FS_THR_ENABLE", 0, save=False)
        loop.ap.set_pilot_input(PilotInput(throttle=0.5))
        loop.ap.set_mode(CopterMode.LOITER if kind == "loiter" else CopterMode.STABILIZE)
    if kind == "land":
        loop.ap.set_mode(CopterMode.LAND)  # descending at LAND_SPEED from 5 m
    loop.run(1.0)
    return loop


def _stage_breakdown(loop, frames: list) -> tuple[float, dict[str, float]]:
    """µs per step: total CPU time without timers (best of REPEATS), and per stage the median
    per call with perf_counter timers on (medians shrug off preemption by the other processes
    sharing the machine) times its calls per step (a stage that runs only some cycles, such as
    the 10 Hz battery check, counts that share); "rest" is the median step minus the stages."""
    import statistics

    import fcu.core.autopilot as autopilot_module
    from fcu.core.modes.base import ModeContext

    ap = loop.ap
    total = _replay_us(ap, frames)
    calls: dict[str, list[float]] = {}
    patched = []

    def timed(fn, key):
        samples = calls.setdefault(key, [])

        def wrapper(*a, **k):
            s = time.perf_counter()
            try:
                return fn(*a, **k)
            finally:
                samples.append(time.perf_counter() - s)

        return wrapper

    # instances get an attribute hiding the method (deleted afterwards); the slotted
    # ModeContext class and the module are patched and put back
    for obj, name, key in (
        (ap, "step", "step"),
        (ap.estimator, "update", "estimator (kernel + NavState)"),
        (ap, "_run_failsafes", "failsafes"),
        (ap.mode, "run", "flight mode (run)"),
        (ModeContext, "run_position_altitude", "  of which xy + z controller kernel"),
        (autopilot_module, "_output_stage", "att/rate/mixer/motors/land kernel"),
    ):
        fn = getattr(obj, name)
        patched.append((obj, name, fn))
        setattr(obj, name, timed(fn, key))
    try:
        for _ in range(REPEATS):
            base = ap._time_us
            for k, f in enumerate(frames):
                ap.step(type(f)(base + (k + 1) * 2500, f.imu, f.baro, f.mag, None, f.battery,
                                f.truth))  # fmt: skip
    finally:
        for obj, name, fn in reversed(patched):
            if isinstance(obj, type) or obj is autopilot_module:
                setattr(obj, name, fn)
            else:
                delattr(obj, name)
    steps = len(calls["step"])
    med = {k: statistics.median(v) * 1e6 * len(v) / steps for k, v in calls.items() if v}
    step_us = med.pop("step")
    top = [k for k in med if not k.startswith("  ")]
    med["rest of step (bookkeeping)"] = step_us - sum(med[k] for k in top)
    med["step with timers (median)"] = step_us
    return total, med


def test_autopilot_step_breakdown_per_mode():
    rows = []
    for kind in ("guided", "auto", "loiter", "stabilize", "land"):
        loop = _fly_to(kind)
        frames = _capture(loop, 3.0)
        assert loop.ap.armed and loop.alt_m > 2.0  # really flying in that mode
        rows.append((kind, loop.ap.mode.name, *_stage_breakdown(loop, frames)))
    print(f"\nAutopilot.step per mode: µs per call, CPU time, best of {REPEATS} (target <= 11 µs);"
          " stages: median µs per call x calls per step, timers on")  # fmt: skip
    for kind, name, total, parts in rows:
        print(f"{kind:<10} ({name}) {total:6.1f} µs per step")
        for key, us in parts.items():
            print(f"    {key:<38}{us:6.1f}")
    assert all(total > 0 for _, _, total, _ in rows)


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


def test_internals_snapshot_cost_in_hover():
    """Autopilot.internals() and internals_plain(): what the recorder takes at 50 Hz
    (INTERNALS_PERIOD_US), and the snapshot plus orjson of each topic as the recorder makes
    them (fcu.app's topic split, one dumps per topic)."""
    import orjson

    from fcu.app import _internals_topics

    loop = _fly_to("guided")
    ap = loop.ap

    def dumps(snapshot):
        return [orjson.dumps(v) for v in _internals_topics(snapshot).values()]

    cases = {
        "internals()": ap.internals,
        "internals_plain()": ap.internals_plain,
        "internals() + orjson": lambda: dumps(ap.internals()),
        "internals_plain() + orjson": lambda: dumps(ap.internals_plain()),
    }
    best = dict.fromkeys(cases, float("inf"))
    for _ in range(REPEATS):
        for name, fn in cases.items():  # interleaved
            t0 = time.process_time()
            for _ in range(500):
                fn()
            best[name] = min(best[name], (time.process_time() - t0) / 500 * 1e6)
    print(f"\nAutopilot snapshot, µs per call, CPU time, best of {REPEATS} "
          "(target internals() <= 6 µs):")  # fmt: skip
    for name, us in best.items():
        print(f"  {name:<28}{us:6.1f}")
    assert ap.internals()["rate"].roll.output == ap.rate_ctl.status().roll.output
    assert dumps(ap.internals()) == dumps(ap.internals_plain())


def test_harness_frame_building_cost_in_hover():
    """The in-process Loop's own share of a cycle: one Loop.step minus the physics, sensor and
    autopilot calls it makes (frame building, statustext drain), CPU time per 400 Hz cycle."""
    loop = _fly_to("guided")
    spent = {"physics": 0.0, "sensors": 0.0, "autopilot": 0.0}
    clock = time.thread_time

    def timed(fn, key):
        def wrapper(*a):
            s = clock()
            try:
                return fn(*a)
            finally:
                spent[key] += clock() - s

        return wrapper

    parts = ((loop.model, "advance", "physics"), (loop.sensors, "sample", "sensors"),
             (loop.ap, "step", "autopilot"))  # fmt: skip
    for obj, name, key in parts:
        setattr(obj, name, timed(getattr(obj, name), key))
    n = 400
    best = None
    for _ in range(REPEATS):
        for key in spent:
            spent[key] = 0.0
        t0 = clock()
        loop.run(n / 400)
        total = clock() - t0
        harness = total - sum(spent.values())
        if best is None or harness < best[0]:
            best = (harness, total, dict(spent))
    for obj, name, _ in parts:
        delattr(obj, name)
    harness, total, parts_s = best
    print(f"\nin-process Loop cycle, best of {REPEATS} s of hover (CPU µs per cycle, timers on): "
          f"{total / n * 1e6:.1f} total")  # fmt: skip
    for key, s in parts_s.items():
        print(f"  {key:<10}{s / n * 1e6:7.1f}")
    print(f"  {'harness':<10}{harness / n * 1e6:7.1f}  (frame building, timers)")
    assert harness > 0
