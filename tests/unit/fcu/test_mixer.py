"""Mixer: ArduCopter motor order and saturation priorities (yaw first, then roll/pitch)."""

import pytest

from fcu.core.control.mixer import Mixer


def test_x_frame_motor_order_matches_arducopter():
    m = Mixer("X")
    # positive roll (right wing down) -> left motors (2 rear-left, 3 front-left) speed up
    out = m.mix(0.2, 0.0, 0.0, 0.5).thrust_norm
    assert out[1] > 0.5 and out[2] > 0.5 and out[0] < 0.5 and out[3] < 0.5
    # positive pitch (nose up) -> front motors (1, 3) speed up
    out = m.mix(0.0, 0.2, 0.0, 0.5).thrust_norm
    assert out[0] > 0.5 and out[2] > 0.5 and out[1] < 0.5 and out[3] < 0.5
    # positive yaw (clockwise) -> CCW motors (1, 2) speed up
    out = m.mix(0.0, 0.0, 0.2, 0.5).thrust_norm
    assert out[0] > 0.5 and out[1] > 0.5 and out[2] < 0.5 and out[3] < 0.5


def test_plus_frame_motor_order_matches_arducopter():
    m = Mixer("+")
    out = m.mix(0.2, 0.0, 0.0, 0.5).thrust_norm  # roll: 2 (left) up, 1 (right) down
    assert out[1] == pytest.approx(0.6) and out[0] == pytest.approx(0.4)
    assert out[2] == pytest.approx(0.5) and out[3] == pytest.approx(0.5)
    out = m.mix(0.0, 0.2, 0.0, 0.5).thrust_norm  # pitch: 3 (front) up, 4 (back) down
    assert out[2] == pytest.approx(0.6) and out[3] == pytest.approx(0.4)


def test_unsaturated_mix_preserves_collective():
    res = Mixer("X").mix(0.1, -0.05, 0.05, 0.4)
    assert sum(res.thrust_norm) / 4 == pytest.approx(0.4)
    assert not res.saturated


def test_yaw_gives_way_first_when_headroom_runs_out():
    res = Mixer("X").mix(0.6, 0.0, 1.0, 0.7)
    out = res.thrust_norm
    assert res.limit_yaw and not res.limit_roll_pitch
    assert max(out) <= 1.0 and min(out) >= 0.0
    # roll fully delivered: left minus right differential is 0.6 * (0.5 + 0.5)
    left = (out[1] + out[2]) / 2
    right = (out[0] + out[3]) / 2
    assert left - right == pytest.approx(0.6, abs=1e-9)


def test_roll_pitch_scaled_only_when_their_spread_exceeds_the_range():
    res = Mixer("X").mix(3.0, 0.0, 0.0, 0.5)
    out = res.thrust_norm
    assert res.limit_roll_pitch
    assert max(out) == pytest.approx(1.0) and min(out) == pytest.approx(0.0)


def test_collective_moves_to_keep_roll_headroom_and_flags_throttle_limit():
    res = Mixer("X").mix(0.4, 0.0, 0.0, 0.95)
    out = res.thrust_norm
    assert res.limit_throttle_upper
    assert max(out) == pytest.approx(1.0)
    assert (out[1] - out[0]) == pytest.approx(0.4)  # roll kept
    res = Mixer("X").mix(0.4, 0.0, 0.0, 0.05)
    assert res.limit_throttle_lower and min(res.thrust_norm) == pytest.approx(0.0)


def test_nan_input_returns_previous_mix():
    m = Mixer("X")
    good = m.mix(0.1, 0.0, 0.0, 0.5)
    assert m.mix(float("nan"), 0.0, 0.0, 0.5) is good


def test_unknown_frame_is_a_clear_error():
    with pytest.raises(ValueError, match="unknown frame"):
        Mixer("H")


@pytest.mark.parametrize("frame", ["X", "+"])
def test_saturated_roll_at_zero_throttle_does_not_lift_the_average_thrust_above_the_cap(frame):
    """A bang-bang roll demand with the altitude loop asking for 0 thrust (seen on "+" with
    ATC_RAT_RLL_P >= 1): the collective may rise only to ArduCopter's throttle_avg_max, not to
    whatever roll needs, or the vehicle climbs away."""
    from fcu.core.control.mixer import throttle_avg_max

    hover = 0.35
    cap = throttle_avg_max(0.0, hover, 0.5)
    assert cap == pytest.approx(0.175)
    m = Mixer(frame)
    means = []
    for k in range(40):
        res = m.mix(1.0 if k % 2 else -1.0, 0.0, 0.0, 0.0, cap)
        means.append(sum(res.thrust_norm) / 4)
        assert res.limit_roll_pitch
    assert max(means) == pytest.approx(cap)  # the cap, and no more
    assert cap < hover
    # without the cap (1.0) the same demand lifts the collective to 0.5: above hover
    uncapped = Mixer(frame).mix(1.0, 0.0, 0.0, 0.0, 1.0)
    assert sum(uncapped.thrust_norm) / 4 > hover


def test_throttle_avg_max_blends_towards_hover_and_never_below_the_throttle_in():
    from fcu.core.control.mixer import throttle_avg_max

    assert throttle_avg_max(0.2, 0.4, 0.5) == pytest.approx(0.3)
    assert throttle_avg_max(0.6, 0.4, 0.5) == pytest.approx(0.6)  # above hover: the input
    assert throttle_avg_max(0.0, 0.4, 0.1) == pytest.approx(0.04)
