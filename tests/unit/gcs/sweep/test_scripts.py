"""Scripted flights are pure data built from the flight spec."""

import math

from gcs.sweep.scripts import build_script, climb_s
from gcs.sweep.spec import FlightSpec


def test_step_script_takes_off_then_steps_at_the_settled_time():
    s = build_script(FlightSpec("step", alt_m=5.0, step_ned_m=(2.0, 0.0, 0.0)))
    assert [c.kind for c in s.commands] == ["guided", "arm", "takeoff", "goto"]
    t_step = climb_s(5.0)
    assert t_step == 6.0 and s.commands[-1].at_s == t_step
    assert s.commands[-1].args[:3] == (2.0, 0.0, -5.0) and math.isnan(s.commands[-1].args[3])
    assert s.targets == ((t_step, (2.0, 0.0, -5.0)),)
    r = s.response
    assert r is not None and (r.kind, r.axis_ned, r.start, r.target) == ("pos", (1, 0, 0), 0, 2)
    assert s.duration_s == t_step + 8.0


def test_yaw_only_step_measures_heading():
    s = build_script(FlightSpec("step", step_ned_m=(0.0, 0.0, 0.0), step_yaw_deg=90.0))
    assert s.response is not None and s.response.kind == "yaw"
    assert s.response.target == math.radians(90.0)


def test_box_visits_four_corners_one_leg_apart():
    s = build_script(FlightSpec("box", alt_m=4.0, side_m=6.0, leg_s=5.0))
    gotos = [c for c in s.commands if c.kind == "goto"]
    assert [g.args[:3] for g in gotos] == [(6, 0, -4), (6, 6, -4), (0, 6, -4), (0, 0, -4)]
    assert [g.at_s for g in gotos] == [climb_s(4.0) + 5.0 * i for i in range(4)]
    assert s.response is not None and s.response.axis_ned == (0.0, -1.0, 0.0)


def test_land_and_mission_scripts_stop_when_disarmed():
    land = build_script(FlightSpec("land", alt_m=3.0, hover_s=8.0))
    assert land.stop_when_disarmed and land.commands[-1].kind == "land"
    assert land.commands[-1].at_s == 8.0 and land.targets[-1] == (8.0, (0.0, 0.0, 0.0))
    takeoff = build_script(FlightSpec("takeoff", alt_m=3.0, duration_s=9.0))
    assert takeoff.duration_s == 9.0 and not takeoff.stop_when_disarmed
