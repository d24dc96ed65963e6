"""The fused inner-loop kernel equals the controller classes called one after the other."""

import math

import numpy as np
import pytest

from fcu.core import ParameterStore
from fcu.core.autopilot import Autopilot
from fcu.core.control.mixer import throttle_avg_max
from fcu.core.control.output_stage import output_stage, pack_inner_state
from fcu.core.geometry import quat_from_euler


def _controllers():
    ap = Autopilot(ParameterStore())
    return ap.att_ctl, ap.rate_ctl, ap.mixer, ap.motors, ap.land_detector, ap.alt_ctl


@pytest.mark.parametrize("seed", [1, 2])
def test_output_stage_matches_the_classes_step_by_step(seed):
    rng = np.random.default_rng(seed)
    a_att, a_rate, a_mix, a_mot, a_land, alt = _controllers()
    b_att, b_rate, b_mix, b_mot, b_land, b_alt = _controllers()
    packed = pack_inner_state(a_att, a_rate, a_mix, a_mot, a_land)  # a_*'s arrays: views now
    hover = alt.throttle_hover
    g = alt.gains
    dt = 0.0025
    worst = 0.0
    learned = False
    for k in range(1500):
        q = quat_from_euler(*rng.normal(0.0, 0.3, 3))
        euler_sp = tuple(float(v) for v in rng.normal(0.0, 0.3, 3))
        omega = tuple(float(v) for v in rng.normal(0.0, 1.0, 3))
        accel = tuple(float(v) for v in rng.normal(0.0, 0.5, 3))
        vel_d = float(rng.normal(0.0, 0.5))
        yaw_ff = float(rng.normal(0.0, 0.2)) if k % 3 == 0 else 0.0
        throttle = float(rng.uniform(-0.1, 1.1))  # beyond both limits now and then
        armed = k > 20
        flying = armed and k % 200 > 10
        relax = not flying or k % 97 == 0
        mix_ratio = (0.1, 0.5, 0.9)[k % 3]
        learn = k % 5 != 0
        tilt_cos = (1.0, 0.99, 0.98)[k % 3]
        # the fused kernel
        out = output_stage(
            packed, *q, True, *euler_sp, 0.0, yaw_ff, *omega, dt, throttle, armed, flying, relax,
            hover, *accel, vel_d, mix_ratio, learn, tilt_cos, g.thr_hover_min, g.thr_hover_max,
        )  # fmt: skip
        # the classes, in the order the Autopilot used to call them
        rate_sp = b_att.update(q, quat_from_euler(*euler_sp), yaw_ff)
        last = b_mix.last
        if relax:
            b_rate.relax_integrators()
        rp_sat = last.limit_roll_pitch or last.limit_throttle_upper
        torque = b_rate.update(omega, rate_sp, dt, saturated=(rp_sat, rp_sat, last.limit_yaw))
        thr = throttle if flying else 0.0
        mix = b_mix.mix(*torque, thr, throttle_avg_max(thr, hover, mix_ratio))
        cmds = b_mot.output(mix.thrust_norm, armed=armed, want_flight=flying, dt_s=dt)
        landed = b_land.update(
            armed=armed, throttle=throttle if flying else 0.0, throttle_hover=hover,
            spooled_up=int(b_mot.spool_state) == 3, limit_lower=mix.limit_throttle_lower,
            accel_ned_m_s2=accel, vel_d_m_s=vel_d, dt_s=dt,
        )  # fmt: skip
        # the Autopilot's hover learning, as it ran after the classes
        before = b_alt.throttle_hover
        if learn and int(b_mot.spool_state) == 3 and not landed and tilt_cos > 0.985:
            b_alt.learn_hover(throttle * tilt_cos, -vel_d, dt)
        expected = (*cmds, float(mix.limit_throttle_lower), float(mix.limit_throttle_upper),
                    float(b_mot.spool_state), float(landed), b_alt.throttle_hover)  # fmt: skip
        learned = learned or b_alt.throttle_hover != before
        b_alt.throttle_hover = hover  # both sides start each cycle from the same hover
        worst = max(worst, max(abs(x - y) for x, y in zip(out, expected, strict=True)))
    assert worst <= 1e-12
    assert learned  # the hover-learning branch ran
    assert a_rate.status() == b_rate.status() and a_land.landed == b_land.landed


def test_output_stage_with_a_quaternion_setpoint_holds_a_level_hover():
    att, rate, mix, mot, land, alt = _controllers()
    packed = pack_inner_state(att, rate, mix, mot, land)
    for _ in range(800):  # spooled up, level, at the setpoint: equal motors at hover thrust
        out = output_stage(
            packed, 1.0, 0.0, 0.0, 0.0, False, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0025,
            alt.throttle_hover, True, True, False, alt.throttle_hover, 0.0, 0.0, 0.0, 0.0, 0.5,
            False, 1.0, 0.125, 0.6875,
        )  # fmt: skip
    cmds = out[:4]
    assert max(cmds) - min(cmds) < 1e-12 and 0.2 < cmds[0] < 0.8
    assert out[6] == 3.0 and out[7] == 0.0  # THROTTLE_UNLIMITED, not landed
    assert out[8] == alt.throttle_hover  # no learning asked for: hover unchanged
    assert math.isclose(mix.last.thrust_norm[0], alt.throttle_hover, rel_tol=1e-12)
