"""Gesture pipeline speed: FPS at 640x480 on one core, frame -> MAVLink send latency p50/p95.

SYNTHETIC frames (drawn hands). Prints figures; targets >= 60 FPS and p95 <= 20 ms.
"""

import time

import cv2
import numpy as np
import pytest
from pymavlink import mavutil

from gcs.gesture.classifier import GestureClassifier
from gcs.gesture.detector import ContourHandDetector
from gcs.gesture.fingers import FingerCountModel
from gcs.gesture.policy import GesturePolicy
from gcs.gesture.sender import MavlinkSender
from gcs.gesture.session import GestureSession, calibration_box
from gcs.gesture.skin import SkinModel
from gcs.gesture.sources import Frame
from gcs.gesture.synthetic import SKIN_TONES_BGR, render_hand


@pytest.mark.bench
def test_gesture_fps_and_send_latency():
    cv2.setNumThreads(1)  # one core
    tone = SKIN_TONES_BGR[0]
    palm = render_hand(np.random.default_rng(0), fingers=0, centre_px=(320, 250),
                       palm_radius_px=60, tone_bgr=tone, background_kind="flat")  # fmt: skip
    skin, _ = SkinModel.calibrate(palm.image_bgr, calibration_box(640, 480))
    detector = ContourHandDetector(skin, finger_model=FingerCountModel.load())
    frames = []
    for i in range(300):
        hand = render_hand(np.random.default_rng(i % 30), fingers=(i // 50) % 6, tone_bgr=tone,
                           centre_px=(250 + (i % 100), 260), palm_radius_px=45)  # fmt: skip
        frames.append(Frame(i, i * 33_333, hand.image_bgr, f"synthetic {i}"))
    listener = mavutil.mavlink_connection("udpin:127.0.0.1:0")
    port = listener.port.getsockname()[1]
    sender = MavlinkSender.connect(f"udpout:127.0.0.1:{port}")
    session = GestureSession(detector, GestureClassifier(), GesturePolicy(), sender=sender)
    for f in frames[:20]:  # warm-up, earlier timestamps
        session.step(Frame(f.index, f.time_us - 10_000_000, f.image_bgr, f.name))
    t0 = time.perf_counter()
    results = [session.step(f) for f in frames]
    elapsed = time.perf_counter() - t0
    lat_ms = np.array([r.latency_s for r in results]) * 1e3
    det_t0 = time.perf_counter()
    for f in frames:
        detector.detect(f.image_bgr)
    det_fps = len(frames) / (time.perf_counter() - det_t0)
    sender.close()
    listener.close()
    fps = len(frames) / elapsed
    print(
        f"\ngesture 640x480, 1 thread: pipeline {fps:.0f} FPS (detector alone, full frame "
        f"{det_fps:.0f} FPS); frame->MAVLink latency p50 {np.percentile(lat_ms, 50):.2f} ms, "
        f"p95 {np.percentile(lat_ms, 95):.2f} ms, max {lat_ms.max():.2f} ms "
        f"(targets >= 60 FPS, p95 <= 20 ms)"
    )
    assert sum(r.observation.found for r in results) > 0.8 * len(results)  # sanity, not speed
