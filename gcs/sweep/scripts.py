"""Scripted flights: pure sequences of autopilot commands on script time, plus their references.

Why: every run of a sweep flies the same script, so a run's outcome depends only on the swept
parameters and the seed. A script is data — (time, command) pairs, the piecewise-constant
position target the metrics compare against, and the one step response that overshoot and
settling time are measured on — built from a `FlightSpec` without touching any simulator.

Script time 0 is the moment the autopilot's estimator is ready to arm (position and attitude
good, see `flight.run_flight`); all times are seconds of sim time after that. Positions are
NED metres relative to home (the sim's origin, which is where the vehicle stands at start).

Targets start when the takeoff allowance `climb_s(alt)` has passed (or with the script's first
manoeuvre, if earlier): tracking statistics measure holding and manoeuvring, not the climb
(which the takeoff step response measures).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from gcs.sweep.spec import FlightSpec, MissionPlan

Vec3 = tuple[float, float, float]


@dataclass(frozen=True, slots=True)
class Command:
    """One autopilot command at script time `at_s`.

    kinds: "guided" (set GUIDED), "arm", "takeoff" (args: alt_m), "goto" (args: n, e, d, yaw_rad
    or NaN to keep heading), "land" (LAND mode), "mission" (upload the plan), "start_mission".
    """

    at_s: float
    kind: str
    args: tuple[float, ...] = ()


@dataclass(frozen=True, slots=True)
class StepResponse:
    """The step overshoot and settling time are measured on.

    `kind` "pos": the signal is the true position projected on the unit vector `axis_ned`
    (m); "yaw": the true heading minus the heading at `t0_s`, unwrapped (rad). The step goes
    from `start` to `target` at script time `t0_s` and ends at `t1_s` (the next command).
    """

    t0_s: float
    t1_s: float
    kind: str
    axis_ned: Vec3
    start: float
    target: float


@dataclass(frozen=True, slots=True)
class Script:
    """A whole scripted flight: commands, targets, the measured step, and when it ends.

    `targets`: (from_s, target_ned_m) pairs, the target holding until the next pair; before the
    first pair there is no target. `mission_targets`: the target is instead the position of the
    mission's current navigation item (flight.py resolves it). The flight stops at
    `duration_s`, or earlier once the vehicle has disarmed if `stop_when_disarmed`.
    """

    name: str
    commands: tuple[Command, ...]
    targets: tuple[tuple[float, Vec3], ...]
    response: StepResponse | None
    duration_s: float
    stop_when_disarmed: bool = False
    mission_targets: bool = False
    mission: MissionPlan | None = None


def climb_s(alt_m: float) -> float:
    """Time the takeoff is given to reach `alt_m` and settle: alt / 2.5 m/s + 4 s."""
    return alt_m / 2.5 + 4.0


def _takeoff(alt_m: float) -> list[Command]:
    return [Command(0.0, "guided"), Command(0.0, "arm"), Command(0.0, "takeoff", (alt_m,))]


def build_script(f: FlightSpec) -> Script:
    """The `Script` for a flight spec (see `FlightSpec` for the knobs and their defaults)."""
    alt = f.alt_m
    hover: Vec3 = (0.0, 0.0, -alt)
    climb = climb_s(alt)
    takeoff_resp = StepResponse(0.0, climb, "pos", (0.0, 0.0, -1.0), 0.0, alt)
    if f.script == "takeoff":
        duration = f.duration_s if f.duration_s is not None else climb + 4.0
        resp = StepResponse(0.0, duration, "pos", (0.0, 0.0, -1.0), 0.0, alt)
        return Script("takeoff", tuple(_takeoff(alt)), ((climb, hover),), resp, duration)
    if f.script == "step":
        t_step = f.step_at_s if f.step_at_s is not None else climb
        duration = f.duration_s if f.duration_s is not None else t_step + 8.0
        step = f.step_ned_m
        goal: Vec3 = (hover[0] + step[0], hover[1] + step[1], hover[2] + step[2])
        yaw = math.radians(f.step_yaw_deg)
        size = math.sqrt(sum(s * s for s in step))
        if size > 0.0:
            axis: Vec3 = (step[0] / size, step[1] / size, step[2] / size)
            start = sum(a * h for a, h in zip(axis, hover, strict=True))
            resp = StepResponse(t_step, duration, "pos", axis, start, start + size)
        else:
            resp = StepResponse(t_step, duration, "yaw", (0.0, 0.0, 0.0), 0.0, yaw)
        cmds = [*_takeoff(alt), Command(t_step, "goto", (*goal, yaw if yaw != 0.0 else math.nan))]
        targets_s = ((climb, hover),) if climb < t_step else ()
        return Script("step", tuple(cmds), (*targets_s, (t_step, goal)), resp, duration)
    if f.script == "box":
        side = f.side_m
        corners: list[Vec3] = [(side, 0.0, -alt), (side, side, -alt), (0.0, side, -alt), hover]
        cmds = _takeoff(alt)
        targets: list[tuple[float, Vec3]] = []
        for i, c in enumerate(corners):
            t = climb + i * f.leg_s
            cmds.append(Command(t, "goto", (*c, math.nan)))
            targets.append((t, c))
        duration = f.duration_s if f.duration_s is not None else climb + 4 * f.leg_s + 2.0
        t_last = climb + 3 * f.leg_s
        resp = StepResponse(t_last, duration, "pos", (0.0, -1.0, 0.0), -side, 0.0)
        return Script("box", tuple(cmds), tuple(targets), resp, duration)
    if f.script == "land":
        t_land = f.hover_s if f.hover_s is not None else climb
        duration = f.duration_s if f.duration_s is not None else t_land + alt / 0.5 + 8.0
        cmds = [*_takeoff(alt), Command(t_land, "land")]
        targets_l = (*(((climb, hover),) if climb < t_land else ()), (t_land, (0.0, 0.0, 0.0)))
        return Script(
            "land", tuple(cmds), targets_l, takeoff_resp, duration, stop_when_disarmed=True
        )
    if f.script == "mission":
        duration = f.duration_s if f.duration_s is not None else 600.0
        cmds = [
            Command(0.0, "mission"),
            Command(0.0, "guided"),
            Command(0.0, "arm"),
            Command(0.0, "start_mission"),
        ]
        return Script(
            "mission",
            tuple(cmds),
            (),
            None,
            duration,
            stop_when_disarmed=True,
            mission_targets=True,
            mission=f.mission,
        )
    raise ValueError(f"unknown script {f.script!r}")
