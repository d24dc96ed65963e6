"""Same seed + same inputs at the same sim times -> the same flight, bit for bit, across processes.

Inputs from a GCS arrive at wall-clock moments, so the test pauses the world at exact sim times
(`--stop-at`, then `SIM_STOP_AT` through the fcu's parameter protocol) and sends its commands
while the sim holds; that is how a user scripts a reproducible flight too.
"""

from __future__ import annotations

import pytest
from pymavlink import mavutil

from logs.reader import open_recording
from tests.e2e.stack import Stack

pytestmark = pytest.mark.e2e
ACCEPTED = mavutil.mavlink.MAV_RESULT_ACCEPTED


def _hold_until(v, stop_s: float) -> None:
    """Wait until the vehicle reports sim time `stop_s` (the sim holds there)."""
    v.wait_message(
        "ATTITUDE", timeout_sim_s=stop_s + 5.0, condition=lambda m: m.time_boot_ms >= stop_s * 1e3
    )


def _resume_until(v, stop_s: float) -> None:
    v.conn.mav.param_set_send(
        v.target_system, v.target_component, b"SIM_STOP_AT", stop_s,
        mavutil.mavlink.MAV_PARAM_TYPE_REAL32,
    )  # fmt: skip


def fly(workdir, seed: int) -> list[bytes]:
    workdir.mkdir()
    stack = Stack(workdir, seed=seed, record=True, extra_args=["--stop-at", "15"]).start()
    try:
        v = stack.connect()
        _hold_until(v, 15.0)
        assert v.set_mode("GUIDED") == ACCEPTED
        assert v.arm() == ACCEPTED
        assert v.takeoff(8.0) == ACCEPTED
        _resume_until(v, 30.0)
        _hold_until(v, 30.0)
        assert v.set_mode("RTL") == ACCEPTED
        _resume_until(v, 60.0)
        _hold_until(v, 60.0)
        v.close()
    finally:
        stack.stop()
    rec = open_recording(stack.record_path)
    return [data for _ch, _t, data in rec.messages(topics=["/sim/truth"])]


def test_same_seed_same_commands_same_trajectory(tmp_path):
    a = fly(tmp_path / "a", seed=7)
    b = fly(tmp_path / "b", seed=7)
    assert len(a) > 5000  # 60 s of truth at 100 Hz
    assert a == b
    c = fly(tmp_path / "c", seed=8)
    assert c[: len(a)] != a[: len(c)], "a different seed should change the sensor noise and flight"
