"""A SYNTHETIC gesture clip arms, takes off, flies and lands the simulated vehicle by hand.

One stack at --speed 1 and `gcs gesture --images DIR --realtime --arm-by-gesture --geometric`:
V held 1.5 s (ARM + TAKEOFF to 2.5 m), no hand while it climbs, open palm held at the centre
(engage), the palm moved right (roll right in attitude mode), back to neutral, a fist held
(LAND). The vehicle's telemetry must show it climbing, rolling right and moving east while the
hand is right, then landing and disarming.

`--geometric` (fingertips on the hull) is the finger counter here: the shipped fitted model was
trained on photos and reads the drawn V (two thin capsules) as 1; the geometric count reads
the drawn 0/2/5 exactly at this palm size (0.15 x frame height; at 0.10..0.14 the hull can
swallow the ring fingertip and an open palm reads 4).
"""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest

from gcs.gesture.synthetic import GestureStep, write_gesture_clip
from tests.e2e.stack import REPO, Stack
from tests.e2e.test_gcs_cli import Telemetry

pytestmark = pytest.mark.e2e


def test_gesture_clip_takes_off_rolls_right_and_lands(tmp_path):
    clip = tmp_path / "clip"
    steps = [
        GestureStep(0.5, None),
        GestureStep(2.5, 2),  # V held 1.5 s -> ARM + TAKEOFF
        GestureStep(7.0, None),  # hands off while it climbs (no setpoints stream)
        GestureStep(1.5, 5),  # engage (open palm held 0.5 s), neutral here
        GestureStep(3.0, 5, offset_norm=(0.4, 0.0)),  # palm right -> roll right
        GestureStep(1.0, 5),  # back to neutral
        GestureStep(2.5, 0),  # fist held 1.5 s -> LAND
        GestureStep(1.0, None),
    ]
    frames = write_gesture_clip(
        clip, steps, np.random.default_rng(7), fps=30.0, palm_radius_norm=0.15
    )
    stack = Stack(tmp_path, speed="1").start()
    tele = Telemetry(stack)
    try:
        proc = subprocess.Popen(
            [sys.executable, "-m", "gcs", "gesture", "--images", str(clip), "--fps", "30",
             "--realtime", "--mode", "attitude", "--land-after-lost", "30", "--arm-by-gesture",
             "--geometric", "--connect", f"tcp:127.0.0.1:{stack.tcp_port}"],
            cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        )  # fmt: skip
        rolls_deg: list[float] = []
        east_m: list[float] = []
        alt_m: list[float] = []
        while proc.poll() is None:
            msg = tele.conn.recv_match(
                type=["ATTITUDE", "LOCAL_POSITION_NED", "GLOBAL_POSITION_INT"],
                blocking=True,
                timeout=1.0,
            )
            if msg is None:
                continue
            if msg.get_type() == "ATTITUDE":
                rolls_deg.append(math.degrees(msg.roll))
            elif msg.get_type() == "LOCAL_POSITION_NED":
                east_m.append(msg.y)
            else:
                alt_m.append(msg.relative_alt / 1000.0)
        out, err = proc.communicate(timeout=30)
        assert proc.returncode == 0, out + err
        assert f"processed {frames} frames" in out
        for action in ("ARM", "TAKEOFF", "LAND"):
            assert action in out, f"no {action} action fired:\n{out}"
        print(f"peak altitude {max(alt_m):.2f} m, peak roll {max(rolls_deg):.1f} deg, "
              f"east {max(east_m) - east_m[0]:.2f} m")  # fmt: skip
        assert max(alt_m) > 2.0, f"vehicle never took off (peak {max(alt_m):.2f} m)"
        peak = max(rolls_deg)
        assert peak > 5.0, f"vehicle never rolled right (peak {peak:.1f} deg)"
        assert max(east_m) - east_m[0] > 0.5, "vehicle did not move east while rolled right"
        hb = tele.fresh("HEARTBEAT")
        assert hb.custom_mode == 9  # LAND
        deadline_msgs = 0
        while tele.armed():  # landing from ~2.5 m at LAND_SPEED
            deadline_msgs += 1
            assert deadline_msgs < 60, "vehicle did not land and disarm"
        pos = tele.fresh("GLOBAL_POSITION_INT")
        assert abs(pos.relative_alt / 1000.0) < 0.5
    finally:
        tele.close()
        stack.stop()
