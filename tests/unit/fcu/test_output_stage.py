"""The fused inner-loop kernel equals the controller classes called one after the other."""

import math

import numpy as np
import pytest

from fcu.core import ParameterStore
from fcu.core.autopilot import Autopilot
from fcu.core.control.mixer import throttle_avg_max
from fcu.core.control.output_stage import output_stage
from fcu.core.geometry import quat_from_euler


def _controllers():
    ap = Autopilot(ParameterStore())
    return ap.att_ctl, ap.rate_ctl, ap.mixer, ap.motors, ap.land_detector, ap.alt_ctl


@pytest.mark.parametrize("seed", [1, 2])
def test_output_stage_matches_the_classes_step_by_step(seed):
    rng = np.random.default_rng(seed)
    a_att, a_rate, a_mix, a_mot, a_land, alt = _controllers()
    b_att, b_rate, b_mix, b_mot, b_land, _ = _controllers()
    hover = alt.throttle_hover
    dt = 0.0025
    worst = 0.0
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
        # the fused kernel
        r_pid, p_pid, y_pid = a_rate.pid_arrays
        out = output_stage(
            a_att.a, r_pid, p_pid, y_pid, a_rate.torque, a_mix.m, a_mot.o, *q, True,
            *euler_sp, 0.0, yaw_ff, *omega, dt, throttle, armed, flying, relax, a_land.d, hover,
            *accel, vel_d, mix_ratio,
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
        expected = (*cmds, float(mix.limit_throttle_lower), float(mix.limit_throttle_upper),
                    float(b_mot.spool_state), float(landed))  # fmt: skip
        worst = max(worst, max(abs(x - y) for x, y in zip(out, expected, strict=True)))
    assert worst <= 1e-12
    assert a_rate.status() == b_rate.status() and a_land.landed == b_land.landed


def test_output_stage_with_a_quaternion_setpoint_holds_a_level_hover():
    att, rate, mix, mot, land, alt = _controllers()
    r_pid, p_pid, y_pid = rate.pid_arrays
    for _ in range(800):  # spooled up, level, at the setpoint: equal motors at hover thrust
        out = output_stage(
            att.a, r_pid, p_pid, y_pid, rate.torque, mix.m, mot.o, 1.0, 0.0, 0.0, 0.0, False,
            1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0025, alt.throttle_hover, True, True, False,
            land.d, alt.throttle_hover, 0.0, 0.0, 0.0, 0.0, 0.5,
        )  # fmt: skip
    cmds = out[:4]
    assert max(cmds) - min(cmds) < 1e-12 and 0.2 < cmds[0] < 0.8
    assert out[6] == 3.0 and out[7] == 0.0  # THROTTLE_UNLIMITED, not landed
    assert math.isclose(mix.last.thrust_norm[0], alt.throttle_hover, rel_tol=1e-12)
