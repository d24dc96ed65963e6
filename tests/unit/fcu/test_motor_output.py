"""Motor output shaping: spool states, thrust linearisation, battery compensation."""

import pytest

from fcu.core.control.motor_output import MotorOutput, MotorShaping, thrust_to_actuator

SHAPING = MotorShaping(0.1, 0.15, 0.95, 1.0, 0.0, 0.0, 0.5)


def test_disarmed_outputs_zero_and_armed_idle_outputs_spin_arm():
    m = MotorOutput(SHAPING)
    assert m.output((0.5,) * 4, armed=False, want_flight=True, dt_s=0.0025) == (0.0,) * 4
    assert m.output((0.5,) * 4, armed=True, want_flight=False, dt_s=0.0025) == (0.1,) * 4


def test_spool_up_takes_mot_spool_time():
    m = MotorOutput(SHAPING)
    outs = [m.output((0.25,) * 4, armed=True, want_flight=True, dt_s=0.0025)[0] for _ in range(200)]
    final = 0.15 + 0.8 * 0.5  # sqrt(0.25) = 0.5 with expo 1
    assert outs[99] < final - 0.05  # still spooling at 0.25 s
    assert outs[-1] == pytest.approx(final)


@pytest.mark.parametrize("expo", [0.0, 0.5, 0.65, 1.0])
def test_linearisation_inverts_the_thrust_curve(expo):
    for t in (0.0, 0.1, 0.35, 0.8, 1.0):
        a = thrust_to_actuator(t, expo)
        assert (1 - expo) * a + expo * a * a == pytest.approx(t, abs=1e-9)


def test_battery_sag_raises_the_command_for_the_same_thrust():
    comp = MotorShaping(0.1, 0.15, 0.95, 1.0, 16.8, 12.0, 0.05)
    m = MotorOutput(comp)
    for _ in range(2000):
        m.update_battery(16.8, 0.0025)
        full = m.output((0.3,) * 4, armed=True, want_flight=True, dt_s=0.0025)[0]
    for _ in range(4000):
        m.update_battery(14.0, 0.0025)
        sag = m.output((0.3,) * 4, armed=True, want_flight=True, dt_s=0.0025)[0]
    assert m.lift_max == pytest.approx((14.0 / 16.8) ** 2, rel=1e-3)
    # thrust ∝ (cmd·V)² -> commanded actuator fraction scales with 16.8/14
    a_full = (full - 0.15) / 0.8
    a_sag = (sag - 0.15) / 0.8
    assert a_sag / a_full == pytest.approx(16.8 / 14.0, rel=1e-3)
