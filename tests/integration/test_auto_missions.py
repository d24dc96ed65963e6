"""AUTO missions, pause/continue, rally RTL, polygon fence and COMPASS_AUTODEC, closed loop
(sim.physics + sim.sensors + fcu.core, no sockets). Positions are checked against sim truth."""

import math

import pytest

from fcu.core import CommandResult, CopterMode
from fcu.core.declination import declination_rad
from fcu.core.estimator.geodesy import ne_m_to_lla
from fcu.core.mission import Cmd, Frame, MissionItem, MissionType
from fcu.core.modes.auto import MissionState

from .harness import Loop

pytestmark = pytest.mark.filterwarnings("ignore:airframe")
REL = Frame.GLOBAL_RELATIVE_ALT_INT


def at(loop: Loop, n: float, e: float, alt: float, cmd=Cmd.NAV_WAYPOINT, **kw) -> MissionItem:
    lat, lon = ne_m_to_lla(n, e, loop.home.lat_deg, loop.home.lon_deg)
    return MissionItem(cmd, REL, x=lat, y=lon, z=alt, **kw)


def truth_ne_alt(loop: Loop) -> tuple[float, float, float]:
    p = loop.state.pos_ned_m
    return float(p[0]), float(p[1]), -float(p[2])


def start(loop: Loop, items) -> None:
    loop.wait_ready()
    assert loop.ap.replace_plan(MissionType.MISSION, items) == 0
    assert loop.ap.set_mode(CopterMode.GUIDED) is CommandResult.ACCEPTED
    assert loop.ap.arm() is CommandResult.ACCEPTED, loop.texts
    assert loop.ap.start_mission() is CommandResult.ACCEPTED
    assert loop.ap.mode.number is CopterMode.AUTO


def test_mission_with_speed_change_and_jump_reaches_every_waypoint_and_lands():
    loop = Loop()
    wps = [(20.0, 0.0, 10.0), (20.0, 20.0, 12.0), (0.0, 20.0, 10.0)]
    items = [MissionItem(Cmd.NAV_TAKEOFF, REL, z=10.0),
             MissionItem(Cmd.DO_CHANGE_SPEED, Frame.MISSION, p1=1.0, p2=4.0)]  # fmt: skip
    items += [at(loop, *w) for w in wps]  # seq 3, 4, 5
    items.append(MissionItem(Cmd.DO_JUMP, Frame.MISSION, p1=4.0, p2=1.0))  # seq 6: 4..5 again
    items.append(MissionItem(Cmd.NAV_LAND, REL))  # seq 7
    start(loop, items)
    closest = {i: math.inf for i in range(len(wps))}
    speeds, reached = [], []

    def each(lp):
        t = truth_ne_alt(lp)
        for i, w in enumerate(wps):
            closest[i] = min(closest[i], math.dist(w, t))
        v = lp.state.vel_ned_m_s
        speeds.append(math.hypot(float(v[0]), float(v[1])))
        for seq in lp.ap.drain_mission_reached():
            reached.append((seq, t))

    for _ in range(90):
        loop.run(1.0, each)
        if not loop.ap.armed:
            break
    print(f"closest approach per waypoint: {[round(d, 2) for d in closest.values()]} m; "
          f"max ground speed {max(speeds):.2f} m/s")  # fmt: skip
    assert [s for s, _ in reached] == [1, 3, 4, 5, 4, 5, 7]
    assert all(d <= 2.0 for d in closest.values())
    for seq, t in reached:
        if 3 <= seq <= 5:
            assert math.dist(wps[seq - 3], t) <= 2.0, (seq, t)
    cruise = sorted(v for v in speeds if v > 1.0)
    median = cruise[len(cruise) // 2]
    print(f"median ground speed while moving {median:.2f} m/s")
    assert 3.0 < median < 4.4  # DO_CHANGE_SPEED 4 m/s, not WPNAV_SPEED 10 m/s
    assert max(speeds) < 5.0  # the position loop overshoots the leg speed by ~0.6 m/s
    assert not loop.ap.armed and loop.ap.mission_progress[2] is MissionState.COMPLETE
    assert loop.alt_m < 0.2


def test_condition_yaw_turns_the_vehicle_and_loiter_time_holds_for_its_duration():
    loop = Loop()
    items = [MissionItem(Cmd.NAV_TAKEOFF, REL, z=6.0),
             MissionItem(Cmd.CONDITION_YAW, Frame.MISSION, p1=90.0, p2=45.0),
             at(loop, 0.0, 0.0, 6.0, cmd=Cmd.NAV_LOITER_TIME, p1=5.0),
             MissionItem(Cmd.NAV_LAND, REL)]  # fmt: skip
    start(loop, items)
    log = []
    loop.run(40.0, lambda lp: log.append((lp.time_us * 1e-6, lp.ap.mission_progress[0],
                                            lp.euler_rad[2], truth_ne_alt(lp))))  # fmt: skip
    t_loiter = [t for t, seq, _, _ in log if seq == 3]
    assert t_loiter and t_loiter[-1] - t_loiter[0] >= 5.0
    yaw_deg = [math.degrees(y) for t, seq, y, _ in log if seq == 3]
    assert abs(yaw_deg[-1] - 90.0) < 3.0, yaw_deg[-1]
    drift = max(math.hypot(p[0], p[1]) for _, seq, _, p in log if seq == 3)
    assert drift < 1.5


def test_pause_stops_the_vehicle_and_continue_finishes_the_leg():
    loop = Loop()
    items = [MissionItem(Cmd.NAV_TAKEOFF, REL, z=8.0), at(loop, 60.0, 0.0, 8.0, p1=30.0)]
    start(loop, items)
    loop.run(8.0)  # takeoff, then a few seconds along the 60 m leg
    assert loop.ap.pause_continue(resume=False) is CommandResult.ACCEPTED
    loop.run(6.0)
    n_paused = truth_ne_alt(loop)[0]
    v = loop.state.vel_ned_m_s
    assert math.hypot(float(v[0]), float(v[1])) < 0.3
    loop.run(4.0)
    assert abs(truth_ne_alt(loop)[0] - n_paused) < 0.5  # held while paused
    assert 5.0 < n_paused < 55.0
    assert loop.ap.pause_continue(resume=True) is CommandResult.ACCEPTED
    loop.run(20.0)
    assert abs(truth_ne_alt(loop)[0] - 60.0) < 1.5


def test_rtl_returns_to_the_closest_rally_point_when_it_is_closer_than_home():
    loop = Loop()
    loop.wait_ready()
    rally = at(loop, 40.0, 30.0, 12.0, cmd=Cmd.NAV_RALLY_POINT)
    assert loop.ap.replace_plan(MissionType.RALLY, [rally]) == 0
    loop.params.set("RTL_LOIT_TIME", 1000, save=False)
    loop.ap.set_mode(CopterMode.GUIDED)
    assert loop.ap.arm() is CommandResult.ACCEPTED
    loop.ap.takeoff(10.0)
    loop.run(8.0)
    home_ned = loop.ap.status.home.pos_ned_m
    assert loop.ap.set_guided_position((45.0, 35.0, home_ned[2] - 10.0)) is CommandResult.ACCEPTED
    loop.run(14.0)
    assert loop.ap.return_to_launch() is CommandResult.ACCEPTED
    for _ in range(60):
        loop.run(1.0)
        if not loop.ap.armed:
            break
    n, e, _alt = truth_ne_alt(loop)
    assert not loop.ap.armed
    assert math.hypot(n - 40.0, e - 30.0) < 1.5, (n, e)


def test_polygon_fence_breach_switches_to_rtl():
    loop = Loop()
    loop.wait_ready()
    half = 30.0
    poly = []
    for n, e in ((-half, -half), (half, -half), (half, half), (-half, half)):
        lat, lon = ne_m_to_lla(n, e, loop.home.lat_deg, loop.home.lon_deg)
        poly.append(MissionItem(Cmd.NAV_FENCE_POLYGON_VERTEX_INCLUSION, Frame.GLOBAL, p1=4.0,
                                x=lat, y=lon))  # fmt: skip
    assert loop.ap.replace_plan(MissionType.FENCE, poly) == 0
    loop.params.set("FENCE_ENABLE", 1, save=False)
    loop.params.set("FENCE_TYPE", 4, save=False)
    loop.ap.set_mode(CopterMode.GUIDED)
    assert loop.ap.arm() is CommandResult.ACCEPTED
    loop.ap.takeoff(8.0)
    loop.run(7.0)
    assert loop.ap.set_guided_velocity((4.0, 0.0, 0.0)) is CommandResult.ACCEPTED
    breach_n = None
    for _ in range(20 * 400):
        loop.step()
        if loop.ap.mode.number is CopterMode.RTL:
            breach_n = truth_ne_alt(loop)[0]
            break
        if loop.ap.mode.number is CopterMode.GUIDED and loop.time_us % 1_000_000 == 0:
            loop.ap.set_guided_velocity((4.0, 0.0, 0.0))
    assert breach_n is not None, loop.texts[-5:]
    assert half - 0.5 < breach_n < half + 2.0, breach_n
    assert any("Fence breached: polygon" in t for _, t in loop.texts)
    assert loop.ap.fence.breach_count == 1


def test_compass_autodec_sets_the_wmm_declination_at_the_origin_and_fixes_the_heading():
    loop = Loop()
    loop.params.set("COMPASS_DEC", 0.0, save=False)  # as a fresh vehicle: no declination yet
    loop.ap.estimator.attitude.reset()  # realign the heading with the wrong declination
    loop.wait_ready()
    loop.run(2.0)
    expected = declination_rad(loop.home.lat_deg, loop.home.lon_deg, loop.home.alt_amsl_m)
    assert math.degrees(expected) == pytest.approx(12.66, abs=0.05)  # CMAC, WMM2025
    assert loop.params.get("COMPASS_DEC") == pytest.approx(expected, abs=1e-4)
    yaw_err = math.remainder(loop.ap.estimator.state.euler_rad[2] - loop.euler_rad[2], 2 * math.pi)
    print(f"heading error after COMPASS_AUTODEC: {math.degrees(yaw_err):.2f} deg")
    assert abs(math.degrees(yaw_err)) < 2.0
