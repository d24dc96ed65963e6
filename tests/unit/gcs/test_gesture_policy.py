"""Gesture classifier + policy: debounce, dead-man, lost hand, actions, clamps, rate limits."""

import math

import pytest

from gcs.gesture.classifier import NO_GESTURE, ClassifierConfig, GestureClassifier, GestureState
from gcs.gesture.detector import HandObservation
from gcs.gesture.policy import Action, ControlMode, GesturePolicy, PolicyConfig

DT_US = 33_333  # 30 fps


def hand(fingers, x=0.0, y=0.0, size=0.1, tilt=0.0, conf=0.9):
    return HandObservation(True, fingers, conf, (x, y), size, tilt)


def state(t_s, gesture=5, held_s=10.0, visible=True, lost_s=0.0, x=0.0, y=0.0, size=0.1, tilt=0.0):
    return GestureState(round(t_s * 1e6), gesture, held_s, visible, lost_s, (x, y), size, tilt, 0.9)


def run(classifier, policy, observations, t0_us=0):
    outs = []
    for i, obs in enumerate(observations):
        st = classifier.update(obs, t0_us + i * DT_US)
        outs.append((st, policy.update(st)))
    return outs


def test_debounce_needs_n_of_m_frames():
    c = GestureClassifier(ClassifierConfig(window_m=5, votes_n=3))
    seq = [2, 2, 5, 2, 5, 5, 5]
    gestures = [c.update(hand(f), i * DT_US).gesture for i, f in enumerate(seq)]
    assert gestures == [NO_GESTURE, NO_GESTURE, NO_GESTURE, 2, 2, 5, 5]


def test_single_frame_flicker_does_not_change_gesture():
    c = GestureClassifier()
    seq = [5] * 10 + [3] + [5] * 5
    gestures = [c.update(hand(f), i * DT_US).gesture for i, f in enumerate(seq)]
    assert set(gestures[5:]) == {5}


def test_low_confidence_counts_as_no_hand():
    c = GestureClassifier(ClassifierConfig(min_confidence=0.5))
    st = c.update(hand(5, conf=0.3), 0)
    assert not st.hand_visible and st.lost_s == math.inf


def test_classifier_rejects_time_going_backwards():
    c = GestureClassifier()
    c.update(hand(5), 1000)
    with pytest.raises(ValueError, match="backwards"):
        c.update(hand(5), 10)


def test_nothing_moves_unless_open_palm_held():
    p = GesturePolicy()
    # hand far right but showing 3 fingers: not engaged, hover
    out = p.update(state(0.0, gesture=3, x=0.8))
    out = p.update(state(0.5, gesture=3, x=0.8))
    assert not out.engaged and out.setpoint.is_hover()
    # open palm just shown (held 0.2 s < 0.5 s): still not engaged
    out = p.update(state(0.6, gesture=5, held_s=0.2, x=0.8))
    assert not out.engaged and out.status == "engaging" and out.setpoint.is_hover()


def test_engaged_offset_commands_roll_and_dropping_palm_returns_to_hover():
    p = GesturePolicy(PolicyConfig(mode=ControlMode.ATTITUDE))
    p.update(state(0.0, held_s=1.0))  # engage at neutral (0, 0)
    t = 0.0
    for _ in range(60):  # 2 s hand far right and up
        t += 1 / 30
        out = p.update(state(t, x=0.9, y=-0.9))
    assert out.engaged
    assert out.setpoint.roll_rad == pytest.approx(math.radians(15.0))
    assert out.setpoint.pitch_rad == pytest.approx(-math.radians(15.0))  # forward
    for _ in range(30):  # fist shown: dead-man released
        t += 1 / 30
        out = p.update(state(t, gesture=0, held_s=0.1, x=0.9, y=-0.9))
    assert not out.engaged and out.setpoint.is_hover()


def test_velocity_mode_commands_body_velocity_climb_and_yaw():
    cfg = PolicyConfig(mode=ControlMode.VELOCITY)
    p = GesturePolicy(cfg)
    p.update(state(0.0, held_s=1.0, size=0.10))
    t = 0.0
    for _ in range(90):
        t += 1 / 30
        out = p.update(state(t, x=-0.9, y=0.0, size=0.16, tilt=math.radians(80)))
    sp = out.setpoint
    assert sp.vel_right_m_s == pytest.approx(-cfg.max_speed_m_s)
    assert sp.vel_fwd_m_s == 0.0
    assert sp.climb_m_s == pytest.approx(cfg.max_climb_m_s)  # 60 % bigger = full climb
    assert sp.yaw_rate_rad_s == pytest.approx(cfg.max_yaw_rate_rad_s)
    assert sp.roll_rad == 0.0 and sp.pitch_rad == 0.0


def test_dead_zone_keeps_small_offsets_neutral():
    p = GesturePolicy()
    p.update(state(0.0, held_s=1.0))
    out = p.update(state(0.5, x=0.05, y=-0.05, size=0.105, tilt=0.1))
    assert out.engaged and out.setpoint.is_hover()


def test_setpoints_are_rate_limited():
    cfg = PolicyConfig()
    p = GesturePolicy(cfg)
    p.update(state(0.0, held_s=1.0))
    out = p.update(state(0.1, x=1.0))  # full right in one 0.1 s step
    assert out.setpoint.roll_rad == pytest.approx(cfg.tilt_slew_rad_s * 0.1)
    assert out.setpoint.roll_rad < cfg.max_tilt_rad


def test_lost_hand_holds_then_hovers_then_lands_once():
    cfg = PolicyConfig(land_after_lost_s=2.0)
    p = GesturePolicy(cfg)
    c = GestureClassifier()
    obs = [hand(5)] * 30 + [hand(5, x=0.9)] * 30
    outs = run(c, p, obs)
    assert outs[-1][1].engaged and outs[-1][1].setpoint.roll_rad > 0
    roll_before = outs[-1][1].setpoint.roll_rad
    lost = run(c, p, [HandObservation.missing()] * 120, t0_us=60 * DT_US)
    # first 0.3 s: last command held (brief dropouts do not jerk the vehicle)
    assert lost[5][1].status == "hold" and lost[5][1].setpoint.roll_rad == roll_before
    hover_idx = next(i for i, (_, o) in enumerate(lost) if o.status == "hover")
    assert 0.3 <= lost[hover_idx][0].lost_s <= 0.3 + 2 * DT_US * 1e-6
    # rate-limited back to level within a few frames, well before landing
    level_idx = next(i for i, (_, o) in enumerate(lost) if o.setpoint.is_hover())
    assert lost[level_idx][0].lost_s < 0.8
    lands = [(st.lost_s, o) for st, o in lost if Action.LAND in o.actions]
    assert len(lands) == 1 and 2.0 < lands[0][0] <= 2.0 + 2 * DT_US * 1e-6
    assert not any(o.engaged for _, o in lost[hover_idx:])


def test_lost_hand_does_not_land_a_vehicle_never_flown():
    p = GesturePolicy(PolicyConfig(land_after_lost_s=1.0))
    c = GestureClassifier()
    outs = run(c, p, [HandObservation.missing()] * 90)
    assert not any(o.actions for _, o in outs)


def test_takeoff_gesture_fires_once_after_hold_and_arms_only_if_enabled():
    for arm, expected in ((False, (Action.TAKEOFF,)), (True, (Action.ARM, Action.TAKEOFF))):
        p = GesturePolicy(PolicyConfig(arm_by_gesture=arm))
        c = GestureClassifier()
        outs = run(c, p, [hand(2)] * 90)  # 3 s of "V"
        fired = [(st.held_s, o.actions) for st, o in outs if o.actions]
        assert len(fired) == 1
        assert fired[0][1] == expected
        assert 1.5 <= fired[0][0] < 1.5 + 2 * DT_US * 1e-6


def test_fist_held_lands_and_short_fist_does_not():
    p = GesturePolicy()
    c = GestureClassifier()
    short = run(c, p, [hand(0)] * 30 + [hand(3)] * 30)
    assert not any(o.actions for _, o in short)
    longer = run(c, p, [hand(0)] * 60, t0_us=60 * DT_US)
    assert [o.actions for _, o in longer if o.actions] == [(Action.LAND,)]


def test_bad_policy_configuration_is_rejected_clearly():
    with pytest.raises(ValueError, match="hover_after_lost_s"):
        PolicyConfig(hover_after_lost_s=2.0, land_after_lost_s=1.0)
    with pytest.raises(ValueError, match="climb_from"):
        PolicyConfig(climb_from="banana")
    with pytest.raises(ValueError, match="votes_n"):
        ClassifierConfig(window_m=3, votes_n=5)


def test_non_finite_offsets_never_reach_the_setpoint():
    p = GesturePolicy()
    p.update(state(0.0, held_s=1.0))
    out = p.update(state(0.1, x=math.nan, size=math.inf))
    assert all(math.isfinite(v) for v in (out.setpoint.roll_rad, out.setpoint.climb_m_s))
