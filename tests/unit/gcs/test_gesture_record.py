"""`gcs gesture --record` writes the gesture stream, action events and preview JPEGs to MCAP."""

from __future__ import annotations

import base64

import cv2
import numpy as np
import orjson

from gcs.cli import main
from gcs.gesture.synthetic import GestureStep, write_gesture_clip
from logs.reader import open_recording


def test_record_holds_gesture_stream_action_events_and_decodable_preview_at_2_hz(tmp_path, capsys):
    clip = tmp_path / "clip"
    steps = [GestureStep(0.3, None), GestureStep(1.5, 5), GestureStep(2.2, 0)]  # engage, LAND
    frames = write_gesture_clip(clip, steps, np.random.default_rng(3), fps=30.0)
    out = tmp_path / "out.mcap"
    rc = main(["gesture", "--images", str(clip), "--fps", "30", "--no-send", "--record", str(out)])
    assert rc == 0, capsys.readouterr().err
    rec = open_recording(out)
    counts = rec.message_counts()
    assert counts["/gcs/gesture"] == frames
    duration_s = frames / 30.0
    assert 1 <= counts["/camera/gesture"] <= int(duration_s * 2) + 1  # <= 2 Hz
    gestures = [v for _, _, v in rec.json_messages(["/gcs/gesture"])]
    assert any(v["engaged"] for v in gestures)
    assert {"fingers", "gesture", "roll_sp_rad", "actions"} <= gestures[0].keys()
    assert [a for v in gestures for a in v["actions"]] == ["land"]
    events = [v for _, _, v in rec.json_messages(["/events"])]
    assert any("gesture_land" in orjson.dumps(e).decode() for e in events)
    ch, _, data = next(rec.messages(["/camera/gesture"]))
    assert ch.schema_name == "foxglove.CompressedImage"
    msg = orjson.loads(data)
    assert msg["format"] == "jpeg"
    image = cv2.imdecode(np.frombuffer(base64.b64decode(msg["data"]), np.uint8), cv2.IMREAD_COLOR)
    assert image is not None and image.shape == (240, 320, 3)
