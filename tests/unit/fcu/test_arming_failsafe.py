"""Arming refusals (ArduPilot texts), force arm/disarm, land detector, failsafes announce."""

import pytest

from fcu.core import Autopilot, CommandResult, CopterMode, ParameterStore, Severity
from fcu.core.land_detector import LandDetector


def ready(frames, n=800, **kw):
    ap = Autopilot(ParameterStore())
    for i in range(n):
        ap.step(frames(i, **kw))
    return ap


def test_nothing_is_healthy_and_arming_refused_before_the_first_step():
    ap = Autopilot(ParameterStore())
    assert not ap.status.health.attitude_ok
    assert ap.arm() is CommandResult.FAILED
    texts = [t for _, t in ap.drain_statustext()]
    assert "PreArm: AHRS not healthy" in texts and "PreArm: Gyros not healthy" in texts


def test_missing_sensors_give_arducopter_prearm_texts(frames):
    ap = ready(frames, baro=False, mag=False)
    assert ap.arm() is CommandResult.FAILED
    texts = [t for sev, t in ap.drain_statustext() if sev == Severity.CRITICAL]
    assert "PreArm: Barometer not healthy" in texts
    assert "PreArm: Compass not healthy" in texts


def test_position_mode_needs_3d_fix(frames):
    ap = ready(frames, fix_type=2)
    assert ap.set_mode(CopterMode.LOITER) is CommandResult.DENIED
    assert ap.drain_statustext()[-1][1] == "Mode change failed: LOITER requires position"


def test_low_battery_blocks_arming_and_force_arm_skips_checks(frames):
    ap = ready(frames, voltage_v=13.0)
    ap.params.set("BATT_ARM_VOLT", 14.0)
    assert ap.arm() is CommandResult.FAILED
    assert ("PreArm: Battery 1 below minimum arming voltage" in
            [t for _, t in ap.drain_statustext()])  # fmt: skip
    assert ap.arm(force=True) is CommandResult.ACCEPTED and ap.armed
    assert ap.arm() is CommandResult.FAILED
    assert ap.drain_statustext()[-1][1] == "Arm: Already armed"


def test_mode_that_disallows_arming_is_reported(frames):
    ap = ready(frames)
    assert ap.set_mode(CopterMode.LAND) is CommandResult.ACCEPTED
    assert ap.arm() is CommandResult.FAILED
    assert "Arm: Mode LAND not armable" in [t for _, t in ap.drain_statustext()]


def test_arming_sets_home_and_auto_disarms_after_disarm_delay(frames):
    ap = ready(frames)
    ap.params.set("DISARM_DELAY", 2)
    assert ap.arm() is CommandResult.ACCEPTED
    assert ap.status.home is not None and ap.status.home.pos_ned_m is not None
    for i in range(800, 800 + 400 * 2 + 10):
        ap.step(frames(i))
    assert not ap.armed


def test_disarm_in_the_air_refused_unless_forced(frames):
    ap = ready(frames)
    ap.arm()
    ap.land_detector.landed = False  # as if flying
    assert ap.disarm() is CommandResult.FAILED
    assert ap.armed
    assert ap.disarm(force=True) is CommandResult.ACCEPTED and not ap.armed


def test_land_detector_needs_one_second_of_low_throttle_and_stillness():
    ld = LandDetector()
    kw = dict(armed=True, throttle_hover=0.35, spooled_up=True, limit_lower=False,
              vel_d_m_s=0.0, dt_s=0.0025)  # fmt: skip
    ld.update(throttle=0.3, accel_ned_m_s2=(0.0, 0.0, 0.0), **kw)
    assert not ld.landed  # throttle above half hover: took off
    for _ in range(396):
        ld.update(throttle=0.02, accel_ned_m_s2=(0.0, 0.0, 0.0), **kw)
    assert not ld.landed
    for _ in range(8):
        ld.update(throttle=0.02, accel_ned_m_s2=(0.0, 0.0, 0.0), **kw)
    assert ld.landed


def test_battery_low_failsafe_announces_once_after_the_timer(frames):
    ap = ready(frames, voltage_v=10.0)
    ap.params.set("BATT_LOW_TIMER", 2)
    texts = []
    for i in range(800, 800 + 400 * 3):
        ap.step(frames(i, voltage_v=10.0))
        texts += ap.drain_statustext()
    low = [t for t in texts if t[1].startswith("Battery 1 is low")]
    assert len(low) == 1 and low[0][0] == Severity.CRITICAL
    assert "10.00V" in low[0][1]


def test_gcs_failsafe_triggers_after_timeout_and_lands_when_armed_on_ground(frames):
    ap = ready(frames)
    ap.params.set("FS_GCS_ENABLE", 1)
    ap.note_gcs_heartbeat(255, 2_000_000)
    ap.note_gcs_heartbeat(7, 3_000_000)  # not SYSID_MYGCS: ignored
    ap.arm()
    t_fail = None
    for i in range(800, 800 + 400 * 6):
        ap.step(frames(i))
        texts = ap.drain_statustext()
        if any(t == (Severity.CRITICAL, "GCS Failsafe") for t in texts):
            t_fail = frames(i).time_us
            break
    assert t_fail is not None
    assert (t_fail - 2_000_000) * 1e-6 == pytest.approx(5.0, abs=0.01)
    assert not ap.armed  # landed -> disarm


def test_commands_with_nan_are_denied(frames):
    ap = ready(frames)
    assert ap.takeoff(float("nan")) is CommandResult.DENIED
    assert ap.set_home(float("nan"), 0.0, 0.0) is CommandResult.DENIED
    assert ap.set_mode(99) is CommandResult.DENIED
    assert ap.set_mode(CopterMode.AUTO) is CommandResult.DENIED  # no mission stored
    assert ap.set_guided_position((float("nan"), 0.0, 0.0)) is CommandResult.DENIED
