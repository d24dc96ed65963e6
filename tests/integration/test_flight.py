"""Closed-loop flights of fcu.core.Autopilot on sim.physics (+ sim.sensors noise), no sockets.

Specs (chosen for the default airframe kisilowski2020, 2.5 kg, "+" frame, default gains):
- GUIDED takeoff to 10 m: reaches 9.7 m within 8 s, then holds 10 ± 0.3 m for 10 s.
- attitude step (ALT_HOLD, roll stick 0 -> 0.5 = 15°): 10-90 % rise < 0.35 s, overshoot < 15 %,
  steady-state error < 1° (mean of the last 0.5 s of a 2 s hold).
- yaw-rate step (yaw stick 0 -> 0.5 = 101°/s): reaches 90 % within 0.5 s, steady error < 10 %.
- altitude step (GUIDED, +2 m, shaped by WPNAV_SPEED_UP / WPNAV_ACCEL_Z): 10-90 % rise < 2.5 s,
  overshoot < 15 %, error after 6 s < 0.15 m.
- hover in 5 m/s wind with light turbulence and sensor noise: within 1.5 m horizontally and
  0.5 m vertically of the target for 20 s.
- paper's W disturbance (body torque 0.1 N m about x, 3 s, in hover): roll deviation stays
  below 10° and is back under 2° within 2.5 s of the onset while the torque is still on.
- RTL from 25 m away: lands within 1.5 m of home and disarms.
- X frame (x500, T/W only ~1.3 at MOT_SPIN_MAX, hover thrust fraction ~0.8 > the 0.6875
  MOT_THST_HOVER limit): GUIDED takeoff to 5 m, 12 s later holds 5 ± 0.75 m for 5 s.
"""

import math

import pytest

from fcu.core import CommandResult, CopterMode, PilotInput
from sim.physics import WindConfig

from .harness import Loop

pytestmark = pytest.mark.filterwarnings("ignore:airframe")


def airborne(alt_m: float = 10.0, **kw) -> Loop:
    loop = Loop(**kw)
    loop.wait_ready()
    assert loop.ap.set_mode(CopterMode.GUIDED) is CommandResult.ACCEPTED
    assert loop.ap.arm() is CommandResult.ACCEPTED, loop.texts
    assert loop.ap.takeoff(alt_m) is CommandResult.ACCEPTED
    loop.run(alt_m / 2.5 + 4.0)
    return loop


def test_guided_takeoff_reaches_and_holds_10_m():
    loop = Loop()
    loop.wait_ready()
    loop.ap.set_mode(CopterMode.GUIDED)
    assert loop.ap.arm() is CommandResult.ACCEPTED
    assert loop.ap.takeoff(10.0) is CommandResult.ACCEPTED
    t_reach = None
    for i in range(8 * 400):
        loop.step()
        if loop.alt_m >= 9.7:
            t_reach = i / 400
            break
    assert t_reach is not None and t_reach < 8.0
    loop.run(2.0)
    alts = []
    loop.run(10.0, lambda lp: alts.append(lp.alt_m))
    assert min(alts) > 9.7 and max(alts) < 10.3, (min(alts), max(alts))


def step_metrics(samples, target, t0=0.0):
    """(rise_10_90_s, overshoot_frac, ss_error) of a step from 0 to target."""
    t10 = next(t for t, v in samples if v >= 0.1 * target)
    t90 = next(t for t, v in samples if v >= 0.9 * target)
    peak = max(v for _, v in samples)
    tail = [v for t, v in samples if t >= samples[-1][0] - 0.5]
    return t90 - t10, max(0.0, peak / target - 1.0), abs(sum(tail) / len(tail) - target)


def test_attitude_step_response_meets_spec():
    loop = airborne()
    loop.ap.set_mode(CopterMode.ALT_HOLD)
    loop.ap.set_pilot_input(PilotInput(throttle=0.5))
    loop.run(1.0)
    loop.ap.set_pilot_input(PilotInput(roll=0.5, throttle=0.5))
    target = math.radians(15.0)
    samples = []
    loop.run(2.0, lambda lp: samples.append((lp.time_us * 1e-6, lp.euler_rad[0])))
    t_start = samples[0][0]
    rise, overshoot, sse = step_metrics([(t - t_start, v) for t, v in samples], target)
    print(f"attitude step: rise {rise:.3f} s overshoot {overshoot * 100:.1f} % sse "
          f"{math.degrees(sse):.2f} deg")  # fmt: skip
    assert rise < 0.35 and overshoot < 0.15 and sse < math.radians(1.0)


def test_yaw_rate_step_response_meets_spec():
    loop = airborne()
    loop.ap.set_mode(CopterMode.ALT_HOLD)
    loop.ap.set_pilot_input(PilotInput(throttle=0.5, yaw=0.5))
    target = 0.5 * math.radians(202.5)
    samples = []
    loop.run(1.5, lambda lp: samples.append((lp.time_us, float(lp.state.omega_frd_rad_s[2]))))
    t0 = samples[0][0]
    t90 = next((t - t0) * 1e-6 for t, v in samples if v >= 0.9 * target)
    tail = [v for t, v in samples[-200:]]
    err = abs(sum(tail) / len(tail) - target) / target
    print(f"yaw-rate step: t90 {t90:.3f} s, steady error {err * 100:.1f} %")
    assert t90 < 0.5 and err < 0.10


def test_altitude_step_response_meets_spec():
    loop = airborne()
    nav = loop.ap.status.nav
    start = loop.alt_m
    target = (nav.pos_ned_m[0], nav.pos_ned_m[1], nav.pos_ned_m[2] - 2.0)
    assert loop.ap.set_guided_position(target) is CommandResult.ACCEPTED
    samples = []
    loop.run(6.0, lambda lp: samples.append((lp.time_us * 1e-6, lp.alt_m - start)))
    t_start = samples[0][0]
    rise, overshoot, _ = step_metrics([(t - t_start, v) for t, v in samples], 2.0)
    final = abs(samples[-1][1] - 2.0)
    print(f"altitude step: rise {rise:.2f} s overshoot {overshoot * 100:.1f} % error {final:.3f} m")
    assert rise < 2.5 and overshoot < 0.15 and final < 0.15


def test_hover_in_wind_with_sensor_noise_holds_position():
    wind = WindConfig(steady_ned_m_s=(5.0, 0.0, 0.0), turbulence_w20_m_s=7.7)
    loop = airborne(wind=wind, seed=3)
    loop.run(5.0)  # let the integrators take the wind
    sp = loop.ap.pos_ctl.pos_sp_ne_m
    worst_h = worst_v = 0.0

    def check(lp):
        nonlocal worst_h, worst_v
        p = lp.state.pos_ned_m
        worst_h = max(worst_h, math.hypot(p[0] - sp[0], p[1] - sp[1]))
        worst_v = max(worst_v, abs(lp.alt_m - 10.0))

    loop.run(20.0, check)
    print(f"hover in wind: worst horizontal {worst_h:.2f} m, vertical {worst_v:.2f} m")
    assert worst_h < 1.5 and worst_v < 0.5


def test_paper_disturbance_torque_is_rejected():
    loop = airborne()
    loop.model.set_disturbance((0.0, 0.0, 0.0), (0.1, 0.0, 0.0))
    rolls = []
    loop.run(3.0, lambda lp: rolls.append((lp.time_us, abs(lp.euler_rad[0]))))
    loop.model.set_disturbance((0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    t0 = rolls[0][0]
    peak = max(v for _, v in rolls)
    settled = [t for t, v in rolls if v > math.radians(2.0)]
    t_settle = (settled[-1] - t0) * 1e-6 if settled else 0.0
    print(f"W torque 0.1 N m: peak roll {math.degrees(peak):.2f} deg, back < 2 deg after "
          f"{t_settle:.2f} s")  # fmt: skip
    assert peak < math.radians(10.0) and t_settle < 2.5


def test_rtl_lands_near_home_and_disarms():
    loop = airborne()
    nav = loop.ap.status.nav
    loop.ap.set_guided_position(
        (nav.pos_ned_m[0] + 20.0, nav.pos_ned_m[1] + 15.0, nav.pos_ned_m[2])
    )
    loop.run(10.0)
    assert math.hypot(*loop.state.pos_ned_m[:2]) > 20.0
    assert loop.ap.return_to_launch() is CommandResult.ACCEPTED
    for _ in range(90 * 400):
        loop.step()
        if not loop.ap.armed:
            break
    assert not loop.ap.armed
    p = loop.state.pos_ned_m
    print(f"RTL: landed {math.hypot(p[0], p[1]):.2f} m from home at t={loop.time_us * 1e-6:.1f} s")
    assert math.hypot(p[0], p[1]) < 1.5 and loop.alt_m < 0.3


def test_x_frame_x500_takes_off_and_holds_altitude():
    # X-frame check. (sim's iris preset cannot lift off at full throttle yet: battery sag.)
    loop = Loop("x500")
    loop.wait_ready()
    loop.ap.set_mode(CopterMode.GUIDED)
    assert loop.ap.arm() is CommandResult.ACCEPTED
    assert loop.ap.takeoff(5.0) is CommandResult.ACCEPTED
    loop.run(12.0)
    alts = []
    loop.run(5.0, lambda lp: alts.append(lp.alt_m))
    print(f"x500 hold: {min(alts):.2f}..{max(alts):.2f} m")
    assert min(alts) > 4.25 and max(alts) < 5.75, (min(alts), max(alts))


def test_a_saturated_roll_loop_does_not_make_the_vehicle_climb_away():
    """ATC_RAT_RLL_P = 2 on the "+" airframe drives the roll rate loop bang-bang while the
    altitude loop asks for little thrust. The mixer may lift the collective for roll only to
    ArduCopter's throttle_avg_max (ATC_THR_MIX_MAX), so the height holds. Without that cap the
    vehicle rose to 160 m in 14 s (found by a gain sweep)."""
    from fcu.core import ParameterStore

    params = ParameterStore()
    params.set("ATC_RAT_RLL_P", 2.0, save=False)
    loop = Loop(params=params)
    loop.wait_ready()
    loop.ap.set_mode(CopterMode.GUIDED)
    assert loop.ap.arm() is CommandResult.ACCEPTED
    assert loop.ap.takeoff(5.0) is CommandResult.ACCEPTED
    alts = []
    loop.run(14.0, lambda lp: alts.append(lp.alt_m))
    assert max(alts) < 6.5, max(alts)
    assert abs(alts[-1] - 5.0) < 0.3, alts[-1]
