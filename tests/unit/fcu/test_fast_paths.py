"""The 400 Hz shortcuts build and compute exactly what the plain code paths do.

Positional record builders (frozen_build), direct kernel entry points (kernel_entry), the fused
xy + z controller kernel (position_stage), the battery monitor's steady fast path and the
internals snapshot read from the state arrays.
"""

import dataclasses
import math

import numpy as np
import pytest

from fcu.core import ParameterStore
from fcu.core.autopilot import Autopilot
from fcu.core.control.output_stage import O_MIX, O_TORQUE, output_stage
from fcu.core.control.pid import PidStatus, pid_status
from fcu.core.control.position_stage import run_position_altitude
from fcu.core.failsafe import BatteryMonitor
from fcu.core.frozen_build import positional_builder
from fcu.core.kernel_entry import entry_point
from fcu.core.sensors import ImuSample, SensorFrame, make_imu_sample, make_sensor_frame


def test_positional_builder_makes_an_equal_frozen_hashable_record():
    build = positional_builder(PidStatus)
    values = (0.5, 0.25, 0.25, 1.0, -0.5, 0.0, 0.125, 0.625, True)
    fast, slow = build(*values), PidStatus(*values)
    assert type(fast) is PidStatus and fast == slow and hash(fast) == hash(slow)
    assert dataclasses.astuple(fast) == values
    with pytest.raises(dataclasses.FrozenInstanceError):
        fast.p = 2.0  # type: ignore[misc]


def test_sample_builders_match_the_dataclasses_field_by_field():
    imu = make_imu_sample(2500, (0.0, 0.0, -9.8), (0.01, 0.0, 0.0))
    frame = make_sensor_frame(2500, imu, None, None, None, None, None)
    assert imu == ImuSample(2500, (0.0, 0.0, -9.8), (0.01, 0.0, 0.0))
    assert frame == SensorFrame(2500, imu)


def test_positional_builder_refuses_a_class_without_slots():
    @dataclasses.dataclass(frozen=True)
    class Loose:
        x: float

    with pytest.raises(TypeError, match="slotted dataclass"):
        positional_builder(Loose)
    with pytest.raises(TypeError):
        positional_builder(int)


def test_pid_status_from_the_array_equals_the_keyword_construction():
    s = np.arange(24, dtype=np.float64) * 0.5
    st = pid_status(s)
    assert st == PidStatus(target=7.0, actual=9.0, error=7.5, p=10.0, i=6.0, d=10.5, ff=11.0,
                           output=9.5, limited=True)  # fmt: skip
    assert isinstance(st.limited, bool)


def test_entry_point_of_a_kernel_gives_the_dispatcher_result():
    ap_a, ap_b = Autopilot(ParameterStore()), Autopilot(ParameterStore())
    fast = entry_point(output_stage)
    assert fast is not output_stage
    outs = []
    for ap, fn in ((ap_a, output_stage), (ap_b, fast)):
        for _ in range(50):
            out = fn(ap._inner, 1.0, 0.0, 0.0, 0.0, True, 0.05, -0.02, 0.1, 0.0, 0.0, 0.1, 0.0,
                     -0.1, 0.0025, 0.4, True, True, False, 0.35, 0.0, 0.0, 0.1, -0.2, 0.5, True,
                     0.99, 0.125, 0.6875)  # fmt: skip
        outs.append(out)
    assert ap_a.rate_ctl.status() == ap_b.rate_ctl.status()
    assert outs[0] == outs[1]
    assert entry_point(math.hypot) is math.hypot  # not a numba kernel: returned as it is


def test_fused_position_altitude_kernel_equals_the_two_controllers():
    a, b = Autopilot(ParameterStore()), Autopilot(ParameterStore())
    rng = np.random.default_rng(3)
    for k in range(400):
        pos = tuple(float(v) for v in rng.normal(0.0, 3.0, 3))
        vel = tuple(float(v) for v in rng.normal(0.0, 1.0, 3))
        acc = tuple(float(v) for v in rng.normal(0.0, 0.5, 3))
        yaw, tilt = float(rng.uniform(-3.0, 3.0)), float(rng.uniform(0.9, 1.0))
        lo, hi = k % 7 == 0, k % 11 == 0
        target = (float(k % 5), -float(k % 3))
        for ap in (a, b):
            ap.pos_ctl.set_pos_target(target, (0.5, -0.25))
            ap.alt_ctl.set_pos_target(-5.0, 0.1)
        fused = run_position_altitude(a.pos_ctl, a.alt_ctl, pos, vel, acc, yaw, tilt, 0.0025,
                                      limit_lower=lo, limit_upper=hi)  # fmt: skip
        roll, pitch = b.pos_ctl.update(pos[:2], vel[:2], yaw, 0.0025, saturated=hi)
        thr = b.alt_ctl.update(pos[2], vel[2], acc[2], tilt, 0.0025, limit_lower=lo,
                               limit_upper=hi)  # fmt: skip
        assert fused == (roll, pitch, thr)
        assert a.pos_ctl.status() == b.pos_ctl.status()
        assert a.alt_ctl.status() == b.alt_ctl.status()
    # the first call packed both controllers' arrays into one buffer the classes keep using
    assert a.pos_ctl._garr.base is a.alt_ctl._vel_pid.s.base is not None
    assert b.pos_ctl._garr.base is None


@pytest.mark.parametrize("volts", [16.0, 14.1, 13.9, 13.0, 12.0, float("nan")])
def test_battery_steady_path_matches_update(volts):
    fast, full = BatteryMonitor(), BatteryMonitor()
    limits = {"low_v": 14.0, "crit_v": 13.5, "timer_s": 0.5}
    events = []
    for k in range(400):
        v = volts if k < 200 else 16.0  # low for a while, then recovered
        for mon in (fast, full):
            mon.sample(v, 12.0, 50.0)
        if not fast.steady(0.0025, limits["low_v"], limits["crit_v"], limits["timer_s"]):
            events.append(fast.update(0.0025, **limits, low_act=1, crit_act=2))
        else:
            events.append(None)
        expected = full.update(0.0025, **limits, low_act=1, crit_act=2)
        assert (events[-1] is None) == (expected is None)
        assert fast.consumed_mah == full.consumed_mah and fast.level == full.level
    assert fast._low_s == full._low_s and fast._crit_s == full._crit_s


def test_internals_reads_the_same_values_as_the_status_objects():
    ap = Autopilot(ParameterStore())
    snap = ap.internals()
    mix = ap.mixer.last
    assert snap["mixer"] == {
        "thrust_norm": mix.thrust_norm, "limit_roll_pitch": mix.limit_roll_pitch,
        "limit_yaw": mix.limit_yaw, "limit_throttle_lower": mix.limit_throttle_lower,
        "limit_throttle_upper": mix.limit_throttle_upper,
    }  # fmt: skip
    assert snap["spool_state"] == ap.motors.spool_state.name
    assert snap["landed"] is ap.land_detector.landed
    assert snap["gyro_bias_frd_rad_s"] == ap.estimator.attitude.gyro_bias_frd_rad_s
    assert snap["accel_bias_ned_m_s2"] == tuple(ax.b for ax in ap.estimator.position.axes)
    assert snap["rate"] == ap.rate_ctl.status() and snap["altitude"] == ap.alt_ctl.status()
    assert snap["position"] == ap.pos_ctl.status() and snap["attitude"] == ap.att_ctl.status()


def test_packed_inner_state_is_shared_with_the_controllers_after_a_frame_change():
    ap = Autopilot(ParameterStore())
    assert ap.att_ctl.a.base is ap._inner and ap.land_detector.d.base is ap._inner
    ap.rate_ctl.torque[:] = 0.25
    assert ap._inner[O_TORQUE : O_TORQUE + 3].tolist() == [0.25] * 3
    ap.params.set("FRAME_TYPE", 0, save=False)  # '+': a new Mixer, packed in
    assert ap.mixer.frame == "+" and ap.mixer.m.base is ap._inner
    assert ap._inner[O_MIX : O_MIX + 4].tolist() == list(ap.mixer.roll_factor)


def test_positional_builder_falls_back_when_the_layout_refuses_the_class_switch():
    @dataclasses.dataclass(frozen=True, slots=True)
    class Base:
        x: float

    @dataclasses.dataclass(frozen=True, slots=True)
    class Child(Base):  # slots split over two classes: no plain twin has this layout
        y: float

    build = positional_builder(Child)
    fast = build(1.5, -2.0)
    assert type(fast) is Child and fast == Child(1.5, -2.0) and hash(fast) == hash(Child(1.5, -2.0))
    with pytest.raises(dataclasses.FrozenInstanceError):
        fast.y = 0.0  # type: ignore[misc]


def _flying_autopilot(frames) -> Autopilot:
    """Standing frames, GUIDED, armed and taking off: the xy + z kernel has run."""
    from fcu.core import CopterMode

    ap = Autopilot(ParameterStore())
    for i in range(800):
        ap.step(frames(i))
    assert ap.set_mode(CopterMode.GUIDED) == 0 and ap.arm() == 0 and ap.takeoff(5.0) == 0
    for i in range(800, 1000):
        ap.step(frames(i))
    return ap


def test_internals_in_flight_equal_the_controllers_status_records(frames):
    ap = _flying_autopilot(frames)
    assert ap.pos_ctl._garr.base is ap.alt_ctl._garr.base is not None  # the packed path
    snap = ap.internals()
    assert snap["altitude"] == ap.alt_ctl.status() and snap["position"] == ap.pos_ctl.status()
    assert snap["rate"] == ap.rate_ctl.status() and snap["attitude"] == ap.att_ctl.status()
    assert snap["altitude"].throttle > 0.1 and snap["rate"].roll == ap.rate_ctl.status().roll
    assert snap["landed"] is ap.land_detector.landed
    assert snap["spool_state"] == ap.motors.spool_state.name


def test_battery_charge_counted_at_10_hz_matches_the_per_cycle_integral(frames):
    """The battery failsafe runs at 10 Hz; the charge still follows each current sample."""
    ap = Autopilot(ParameterStore())
    expected = 0.0
    current_a = 0.0
    for i in range(1200):
        f = frames(i)
        if f.battery is not None:
            current_a = 1.0 + 0.5 * (i // 40)  # a new current every sample: 1, 1.5, 2, ... A
            f = dataclasses.replace(f, battery=dataclasses.replace(f.battery, current_a=current_a))
        ap.step(f)
        expected += current_a * 0.0025 / 3.6  # what a per-cycle count adds
    # frame 1200 brings a sample (1 A; the charge before it is counted at the old current)
    # and falls on the 10 Hz check, which counts its own cycle at the new current
    ap.step(frames(1200))
    expected += frames(1200).battery.current_a * 0.0025 / 3.6
    assert ap.battery.consumed_mah == pytest.approx(expected, rel=1e-12)
    assert ap.battery.consumed_mah > 4.0


@pytest.mark.parametrize("flying", [False, True])
def test_plain_internals_serialise_to_the_same_json_as_the_records(frames, flying):
    import orjson

    ap = _flying_autopilot(frames) if flying else Autopilot(ParameterStore())
    records, plain = ap.internals(), ap.internals_plain()
    assert list(plain) == list(records)
    for key, value in records.items():
        assert orjson.dumps(plain[key]) == orjson.dumps(value), key
        if dataclasses.is_dataclass(value):
            assert type(plain[key]) is dict
    assert plain["rate"]["roll"]["output"] == records["rate"].roll.output  # type: ignore[attr-defined]


def test_autopilot_changes_counts_mode_arming_text_and_mission_progress_changes():
    from fcu.core import CopterMode
    from fcu.core.modes.auto import MissionState

    ap = Autopilot(ParameterStore())
    c0 = ap.changes
    assert ap.set_mode(CopterMode.ALT_HOLD) == 0
    c1 = ap.changes
    assert c1 > c0
    ap.arm(force=True)
    assert ap.armed and ap.changes > c1
    c2 = ap.changes
    ap._do_disarm("test")
    assert not ap.armed and ap.changes > c2
    c3 = ap.changes
    ap._text(4, "hello")
    assert ap.changes == c3 + 1 and ap.statustext_pending
    auto = ap._auto()
    c4 = ap.changes
    auto.current_seq = auto.current_seq  # the same value: no change
    auto.state = auto.state
    assert ap.changes == c4
    auto.items = tuple(auto.items)  # a stored plan bumps it (load() stores one)
    c5 = ap.changes
    assert c5 > c4
    auto.current_seq = 3  # as a mission advances
    assert ap.changes == c5 + 1 and ap.mission_progress[0] == 3
    auto.state = MissionState.ACTIVE
    assert ap.changes == c5 + 2 and ap.mission_progress[2] is MissionState.ACTIVE
