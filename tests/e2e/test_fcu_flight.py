"""The whole stack as a user runs it: launcher, sim and fcu processes, a pymavlink GCS."""

from __future__ import annotations

import math

import pytest
from pymavlink import mavutil

from tests.e2e.stack import Stack

ACCEPTED = mavutil.mavlink.MAV_RESULT_ACCEPTED
pytestmark = pytest.mark.e2e


@pytest.fixture
def stack(tmp_path):
    s = Stack(tmp_path, record=True).start()
    yield s
    s.stop()


def test_guided_takeoff_holds_then_rtl_lands_home_and_disarms(stack):
    v = stack.connect()
    v.wait_armable()
    assert v.set_mode("GUIDED") == ACCEPTED
    assert v.arm() == ACCEPTED
    assert v.takeoff(10.0) == ACCEPTED
    v.wait_rel_alt_m(9.7, 10.3, timeout_sim_s=30.0)
    v.wait_rel_alt_m(9.7, 10.3, minimum_duration_s=10.0, timeout_sim_s=12.0)
    assert v.set_mode("RTL") == ACCEPTED
    v.wait_disarmed(timeout_sim_s=120.0)
    pos = v.wait_message("GLOBAL_POSITION_INT", 5.0)
    assert abs(pos.relative_alt / 1000.0) < 0.5
    local = v.wait_message("LOCAL_POSITION_NED", 5.0)
    assert math.hypot(local.x, local.y) < 2.0, "landed away from home"
    assert any("Disarming" in t for t in v.texts)
    v.close()


def test_refuses_takeoff_when_disarmed_and_nan_commands(stack):
    v = stack.connect()
    v.wait_armable()
    assert v.set_mode("GUIDED") == ACCEPTED
    assert v.takeoff(10.0) == mavutil.mavlink.MAV_RESULT_DENIED  # not armed
    assert v.takeoff(float("nan")) == mavutil.mavlink.MAV_RESULT_DENIED
    nan = float("nan")
    assert v.command(mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM, nan) != ACCEPTED
    assert (
        v.command(mavutil.mavlink.MAV_CMD_DO_SET_MODE, 1, nan) == mavutil.mavlink.MAV_RESULT_DENIED
    )
    assert (
        v.command(mavutil.mavlink.MAV_CMD_DO_SET_MODE, 1, 99) == mavutil.mavlink.MAV_RESULT_DENIED
    )
    assert v.command(42424) == mavutil.mavlink.MAV_RESULT_UNSUPPORTED  # unknown command
    # still flies afterwards
    assert v.arm() == ACCEPTED
    assert v.takeoff(3.0) == ACCEPTED
    v.wait_rel_alt_m(2.7, 3.3, timeout_sim_s=20.0)
    v.close()
