"""The gesture loop: source -> detector -> classifier -> policy -> sender (+ preview, recording).

`GestureSession.step(frame)` is the whole per-frame path, used identically for a live camera,
a video file, an image folder and the benchmarks. It tracks the hand: after a detection the
next frame is searched only in a window around it (faces and arms elsewhere are ignored); when
the hand is lost the whole frame is searched again. `calibrate_from_frames` is the short
calibration step: hand-free frames freeze the background, then a frame with the palm in the
centre box gives the per-user skin model.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from gcs.gesture.classifier import GestureClassifier, GestureState
from gcs.gesture.detector import BoxXYXY, HandDetectorBackend, HandObservation
from gcs.gesture.policy import Action, PolicyOutput
from gcs.gesture.sender import MavlinkSender
from gcs.gesture.skin import BackgroundModel, SkinModel
from gcs.gesture.sources import Frame


def calibration_box(width_px: int, height_px: int) -> BoxXYXY:
    """Where the user holds the palm during calibration: a centred box, 1/4 x 1/2.5 frame."""
    bw, bh = width_px // 4, int(height_px / 2.5)
    x0, y0 = (width_px - bw) // 2, (height_px - bh) // 2
    return (x0, y0, x0 + bw, y0 + bh)


def calibrate_from_frames(
    background_frames: list[np.ndarray], palm_frame: np.ndarray
) -> tuple[SkinModel, BackgroundModel | None]:
    """Background from hand-free frames (may be empty), skin model from the palm in the box."""
    h, w = palm_frame.shape[:2]
    skin, _ = SkinModel.calibrate(palm_frame, calibration_box(w, h))
    background = BackgroundModel.freeze(background_frames) if background_frames else None
    return skin, background


@dataclass(frozen=True, slots=True)
class StepResult:
    """Everything one frame produced (for preview, logs and benchmarks)."""

    frame: Frame
    observation: HandObservation
    state: GestureState
    output: PolicyOutput
    latency_s: float  # frame handed in -> MAVLink written (or policy done without sender)


class GestureSession:
    """Holds the pipeline stages; `step` runs one frame through all of them."""

    def __init__(
        self,
        detector: HandDetectorBackend,
        classifier: GestureClassifier,
        policy: Any,
        *,
        sender: MavlinkSender | None = None,
        preview: PreviewWriter | None = None,
        recorder: Any = None,
        clock_s: Callable[[], float] = time.perf_counter,
        track_margin: float = 0.6,
        image_interval_s: float = 0.5,
    ) -> None:
        self.detector = detector
        self.classifier = classifier
        self.policy = policy
        self.sender = sender
        self.preview = preview
        self.recorder = recorder
        self.clock_s = clock_s
        self.track_margin = track_margin
        if not image_interval_s > 0:
            raise ValueError(f"image_interval_s must be > 0 s, got {image_interval_s!r}")
        self.image_interval_s = image_interval_s  # recorded preview frames: <= 1/this Hz
        self._next_image_us: int | None = None
        self._roi: BoxXYXY | None = None
        self.streaming = False

    def _update_streaming(self, output: PolicyOutput) -> None:
        """Setpoints stream from the first engagement until a TAKEOFF or LAND action.

        ArduCopter drops a GUIDED takeoff (or ignores LAND) when setpoints keep arriving, so
        after those actions the stream pauses until the operator engages again; in between,
        a disengaged or lost hand streams the hover setpoint (the dead-man's hold).
        """
        if any(a in (Action.TAKEOFF, Action.LAND) for a in output.actions):
            self.streaming = False
            assert self.sender is not None
            self.sender.stop_stream()
        elif output.engaged:
            self.streaming = True

    def step(self, frame: Frame) -> StepResult:
        """Detect, classify, decide and send for one frame."""
        t0 = self.clock_s()
        obs = self.detector.detect(frame.image_bgr, self._roi, roi_is_hand_box=False)
        if not obs.found and self._roi is not None:  # lost the track: search everywhere
            obs = self.detector.detect(frame.image_bgr, None)
        self._roi = self._next_roi(obs, frame.image_bgr.shape)
        state = self.classifier.update(obs, frame.time_us)
        output = self.policy.update(state)
        if self.sender is not None:
            now = self.clock_s()
            self.sender.poll()
            for action in output.actions:
                self.sender.act(action)
            self._update_streaming(output)
            if self.streaming:
                self.sender.send(output.setpoint, now)
            self.sender.tick(now)
        latency = self.clock_s() - t0
        result = StepResult(frame, obs, state, output, latency)
        annotated = annotate(result) if self.preview is not None else None
        if self.preview is not None:
            self.preview.write(annotated)
        if self.recorder is not None:
            self._record(result, annotated)
        return result

    def run(self, frames: Iterable[Frame], *, max_frames: int | None = None) -> list[StepResult]:
        """Step through `frames` (all of them, or `max_frames`); returns every result."""
        results = []
        for i, frame in enumerate(frames):
            if max_frames is not None and i >= max_frames:
                break
            results.append(self.step(frame))
        return results

    def _next_roi(self, obs: HandObservation, shape: tuple[int, ...]) -> BoxXYXY | None:
        if not obs.found or obs.geometry is None:
            return None
        x0, y0, x1, y1 = obs.geometry.box_xyxy
        cx, cy = obs.geometry.palm_centre_px
        r = obs.geometry.palm_radius_px
        # a window around the hand that also covers fingers that open next frame
        x0, x1 = min(x0, cx - 3.5 * r), max(x1, cx + 3.5 * r)
        y0, y1 = min(y0, cy - 4.0 * r), max(y1, cy + 2.0 * r)
        mx, my = self.track_margin * (x1 - x0) / 2, self.track_margin * (y1 - y0) / 2
        h, w = shape[:2]
        roi = (
            max(0, int(x0 - mx)),
            max(0, int(y0 - my)),
            min(w, int(x1 + mx)),
            min(h, int(y1 + my)),
        )
        return roi if roi[2] - roi[0] >= 32 and roi[3] - roi[1] >= 32 else None

    def _record(self, result: StepResult, annotated: np.ndarray | None) -> None:
        """/gcs/gesture every frame, an /events entry per action, a preview JPEG at <= 2 Hz."""
        t_us = result.frame.time_us
        for action in result.output.actions:
            self.recorder.event(t_us, f"gesture_{action.value}", {"status": result.output.status})
        if self._next_image_us is None or t_us >= self._next_image_us:
            self._next_image_us = t_us + round(self.image_interval_s * 1e6)
            image = annotate(result) if annotated is None else annotated
            ok, jpeg = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, 75])
            if ok:
                self.recorder.image(t_us, jpeg.tobytes(), "gesture")
        sp = result.output.setpoint
        obs = result.observation
        values = {
            "found": obs.found,
            "fingers": obs.fingers,
            "confidence": obs.confidence,
            "centre_x_norm": obs.centre_norm[0],
            "centre_y_norm": obs.centre_norm[1],
            "size_norm": obs.size_norm,
            "tilt_rad": obs.tilt_rad,
            "gesture": result.state.gesture,
            "held_s": result.state.held_s,
            "lost_s": min(result.state.lost_s, 1e9),
            "engaged": result.output.engaged,
            "status": result.output.status,
            "actions": [a.value for a in result.output.actions],
            "mode": sp.mode.value,
            "roll_sp_rad": sp.roll_rad,
            "pitch_sp_rad": sp.pitch_rad,
            "vel_fwd_sp_m_s": sp.vel_fwd_m_s,
            "vel_right_sp_m_s": sp.vel_right_m_s,
            "climb_sp_m_s": sp.climb_m_s,
            "yaw_rate_sp_rad_s": sp.yaw_rate_rad_s,
        }
        self.recorder.gesture(result.frame.time_us, values)


def annotate(result: StepResult) -> np.ndarray:
    """Frame with mask inset, contour, hull, fingertips, gesture and command drawn on it."""
    img = result.frame.image_bgr.copy()
    obs, out, st = result.observation, result.output, result.state
    g = obs.geometry
    if g is not None:
        x0, y0, x1, y1 = g.region_xyxy
        cv2.rectangle(img, (x0, y0), (x1 - 1, y1 - 1), (255, 200, 0), 1)
        inset_w = img.shape[1] // 4
        inset_h = max(1, int(g.mask.shape[0] * inset_w / max(1, g.mask.shape[1])))
        inset_h = min(inset_h, img.shape[0] // 3)
        img[:inset_h, -inset_w:] = cv2.cvtColor(
            cv2.resize(g.mask, (inset_w, inset_h), interpolation=cv2.INTER_NEAREST),
            cv2.COLOR_GRAY2BGR,
        )
        if obs.found:
            cv2.polylines(img, [g.contour_px.reshape(-1, 1, 2)], True, (0, 255, 0), 2)
            cv2.polylines(img, [g.hull_px.reshape(-1, 1, 2)], True, (0, 160, 255), 1)
            centre = (round(g.palm_centre_px[0]), round(g.palm_centre_px[1]))
            cv2.circle(img, centre, round(g.palm_radius_px), (255, 0, 255), 1)
            for p in g.fingertips_px:
                cv2.circle(img, (int(p[0]), int(p[1])), 6, (0, 0, 255), cv2.FILLED)
            for p in g.defects_px:
                cv2.circle(img, (int(p[0]), int(p[1])), 4, (255, 0, 0), cv2.FILLED)
    sp = out.setpoint
    lines = [
        f"fingers {obs.fingers if obs.found else '-'} ({obs.confidence:.2f})  gesture "
        f"{st.gesture if st.gesture >= 0 else '-'} held {st.held_s:.1f}s",
        f"{out.status.upper()}{'  ENGAGED' if out.engaged else ''}  "
        + " ".join(a.value.upper() for a in out.actions),
        f"roll {np.degrees(sp.roll_rad):+.1f} pitch {np.degrees(sp.pitch_rad):+.1f} deg  "
        f"vf {sp.vel_fwd_m_s:+.2f} vr {sp.vel_right_m_s:+.2f} climb {sp.climb_m_s:+.2f} m/s  "
        f"yaw {np.degrees(sp.yaw_rate_rad_s):+.0f} deg/s",
    ]
    for i, text in enumerate(lines):
        y = 18 + 18 * i
        cv2.putText(img, text, (6, y), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 3, cv2.LINE_AA)
        cv2.putText(
            img, text, (6, y), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (255, 255, 255), 1, cv2.LINE_AA
        )
    return img


class PreviewWriter:
    """Annotated frames to a video file (mp4v for .mp4, MJPG otherwise)."""

    def __init__(self, path: str | Path, fps: float = 30.0) -> None:
        self.path = Path(path)
        if not self.path.parent.is_dir():
            raise OSError(f"preview folder {self.path.parent} does not exist")
        self.fps = fps
        self._writer: cv2.VideoWriter | None = None

    def write(self, image_bgr: np.ndarray) -> None:
        """Append one frame; the file is opened at the first frame's size."""
        if self._writer is None:
            fourcc = cv2.VideoWriter_fourcc(
                *("mp4v" if self.path.suffix.lower() == ".mp4" else "MJPG")
            )
            h, w = image_bgr.shape[:2]
            self._writer = cv2.VideoWriter(str(self.path), fourcc, self.fps, (w, h))
            if not self._writer.isOpened():
                raise OSError(f"cannot write preview video {self.path}")
        self._writer.write(image_bgr)

    def close(self) -> None:
        """Finish the file."""
        if self._writer is not None:
            self._writer.release()
            self._writer = None
