"""A SYNTHETIC gesture clip flies the simulated vehicle through `gcs gesture --images DIR`.

The vehicle takes off from the CLI (`gcs takeoff --arm --wait`); then the clip, played in real
time against a stack at --speed 1: open palm held at the centre (engage), the palm moved right
(roll right in attitude mode), back to neutral, a fist held (LAND). The vehicle's telemetry must
show it rolling right while the hand is right and then landing and disarming.
"""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest

from gcs.gesture.synthetic import GestureStep, write_gesture_clip
from tests.e2e.stack import REPO, Stack
from tests.e2e.test_gcs_cli import Telemetry, gcs

pytestmark = pytest.mark.e2e


def test_gesture_clip_engages_rolls_right_and_lands(tmp_path):
    clip = tmp_path / "clip"
    steps = [
        GestureStep(0.5, None),
        GestureStep(1.5, 5),  # engage (open palm held 0.5 s), neutral here
        GestureStep(3.0, 5, offset_norm=(0.4, 0.0)),  # palm right -> roll right
        GestureStep(1.0, 5),  # back to neutral
        GestureStep(2.5, 0),  # fist held 1.5 s -> LAND
        GestureStep(1.0, None),
    ]
    frames = write_gesture_clip(clip, steps, np.random.default_rng(7), fps=30.0)
    stack = Stack(tmp_path, speed="1").start()
    tele = Telemetry(stack)
    try:
        r = gcs(stack, "takeoff", "4", "--arm", "--wait", timeout_s=90)
        assert r.returncode == 0, r.stderr
        proc = subprocess.Popen(
            [sys.executable, "-m", "gcs", "gesture", "--images", str(clip), "--fps", "30",
             "--realtime", "--mode", "attitude", "--land-after-lost", "30",
             "--connect", f"tcp:127.0.0.1:{stack.tcp_port}"],
            cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        )  # fmt: skip
        rolls_deg: list[tuple[float, float]] = []  # (vehicle time s, roll deg)
        east_m: list[float] = []
        while proc.poll() is None:
            msg = tele.conn.recv_match(type=["ATTITUDE", "LOCAL_POSITION_NED"], blocking=True,
                                       timeout=1.0)  # fmt: skip
            if msg is None:
                continue
            if msg.get_type() == "ATTITUDE":
                rolls_deg.append((msg.time_boot_ms / 1000.0, math.degrees(msg.roll)))
            else:
                east_m.append(msg.y)
        out, err = proc.communicate(timeout=30)
        assert proc.returncode == 0, out + err
        assert f"processed {frames} frames" in out
        assert "LAND" in out  # the fist fired the land action
        peak = max(r for _, r in rolls_deg)
        assert peak > 5.0, f"vehicle never rolled right (peak {peak:.1f} deg)"
        assert max(east_m) - east_m[0] > 0.5, "vehicle did not move east while rolled right"
        hb = tele.fresh("HEARTBEAT")
        assert hb.custom_mode == 9  # LAND
        deadline_msgs = 0
        while tele.armed():  # landing from ~4 m at LAND_SPEED
            deadline_msgs += 1
            assert deadline_msgs < 60, "vehicle did not land and disarm"
        pos = tele.fresh("GLOBAL_POSITION_INT")
        assert abs(pos.relative_alt / 1000.0) < 0.5
    finally:
        tele.close()
        stack.stop()
