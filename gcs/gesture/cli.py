"""`gcs gesture`: fly by hand from a camera, video or image folder; `gcs gesture eval DIR`.

Errors a user can cause (no camera, unreadable file, no vehicle, bad labels) print one line on
stderr and exit 1 (failure) or 2 (usage), never a traceback.
"""

from __future__ import annotations

import argparse
import itertools
import os
import sys
import time
from typing import Any

from gcs.gesture.classifier import GestureClassifier
from gcs.gesture.detector import ContourHandDetector, DetectorError
from gcs.gesture.evaluate import LabelsError, default_finger_model, evaluate
from gcs.gesture.fingers import FingerModelError
from gcs.gesture.policy import ControlMode, GesturePolicy, PolicyConfig
from gcs.gesture.sender import MavlinkSender, SenderError
from gcs.gesture.session import GestureSession, PreviewWriter, calibrate_from_frames
from gcs.gesture.skin import SkinModel, SkinModelError
from gcs.gesture.sources import SourceError, open_source

DEFAULT_CONNECT = "tcp:127.0.0.1:5760"


def register(subparsers: Any) -> None:
    """Add `gesture` (and `gesture eval`) to the `gcs` command line."""
    p = subparsers.add_parser(
        "gesture",
        help="fly with hand gestures from a webcam, a video or an image folder",
        description="Open palm held = engaged (dead-man); move/size/tilt the hand to steer; "
        "V held 1.5 s = takeoff; fist held 1.5 s = land. See gcs/gesture/README_SECTION.md.",
    )
    src = p.add_mutually_exclusive_group()
    src.add_argument("--camera", type=int, metavar="N", help="camera index (0 = first webcam)")
    src.add_argument("--video", metavar="FILE", help="video file (runs the live code path)")
    src.add_argument("--images", metavar="DIR", help="folder of images, played at --fps")
    p.add_argument("--fps", type=float, default=30.0, help="frame rate for --images (Hz)")
    p.add_argument("--mode", choices=[m.value for m in ControlMode], default="attitude")
    p.add_argument("--connect", default=DEFAULT_CONNECT, help="pymavlink URL (default %(default)s)")
    p.add_argument("--no-send", action="store_true", help="run the pipeline without MAVLink")
    p.add_argument("--preview", metavar="OUT.mp4", help="write annotated frames to a video")
    p.add_argument("--record", metavar="OUT.mcap", help="record gesture events to MCAP")
    p.add_argument("--force", action="store_true", help="overwrite --preview/--record files")
    p.add_argument(
        "--geometric",
        action="store_true",
        help="count fingers from hull fingertips instead of the fitted model (e.g. drawn hands)",
    )
    p.add_argument("--arm-by-gesture", action="store_true", help="takeoff gesture also arms")
    p.add_argument(
        "--calibrate",
        action="store_true",
        help="first 1 s: keep the hand out (background); next 2 s: palm in the centre box",
    )
    p.add_argument("--land-after-lost", type=float, default=5.0, metavar="S")
    p.add_argument("--max-frames", type=int, default=None)
    p.add_argument(
        "--realtime",
        action="store_true",
        help="play --video/--images at their frame rate in wall time (flying from a recording)",
    )
    p.set_defaults(func=run_command)
    sub = p.add_subparsers(dest="gesture_command", metavar="SUBCOMMAND")
    e = sub.add_parser("eval", help="finger-count accuracy on a labelled image folder")
    e.add_argument("folder", metavar="DIR", help="folder with labels.csv (file,fingers[,box])")
    e.add_argument("--no-boxes", action="store_true", help="ignore boxes: whole frame, prior")
    e.add_argument("--geometric", action="store_true", help="fingertip count, no fitted model")
    e.add_argument("--errors", action="store_true", help="list misclassified files")
    e.set_defaults(func=eval_command)


def eval_command(args: argparse.Namespace) -> int:
    """`gcs gesture eval DIR`: print accuracy, confusion matrix and per-frame time."""
    try:
        model = None if args.geometric else default_finger_model()
        result = evaluate(args.folder, finger_model=model, use_boxes=not args.no_boxes)
    except (LabelsError, SkinModelError, FingerModelError, DetectorError) as exc:
        print(f"gcs gesture eval: {exc}", file=sys.stderr)
        return 2
    print(result.report())
    if model is None:
        print("(geometric fingertip count; no fitted model)")
    if args.errors:
        for path, truth, pred in result.errors:
            print(f"  {path}: true {truth}, predicted {pred if pred >= 0 else '-'}")
    return 0


def run_command(args: argparse.Namespace) -> int:
    """`gcs gesture --camera/--video/--images`: run the loop until the source ends or Ctrl-C."""
    for flag, target in (("--preview", args.preview), ("--record", args.record)):
        if target and not args.force and os.path.exists(target):
            print(f"gcs gesture: {flag} {target} exists; use --force to overwrite", file=sys.stderr)
            return 2
    camera = args.camera
    if camera is None and args.video is None and args.images is None:
        camera = 0
    session_parts: list[Any] = []
    try:
        source = open_source(camera=camera, video=args.video, images=args.images)
        if hasattr(source, "fps") and args.images:
            source.fps = args.fps
        frames = source.frames()
        skin, background = SkinModel.prior(), None
        if args.calibrate:
            n_bg, n_palm = round(1.0 * 30), round(2.0 * 30)
            bg_frames = [f.image_bgr for f in itertools.islice(frames, n_bg)]
            palm = [f.image_bgr for f in itertools.islice(frames, n_palm)]
            if not palm:
                raise SourceError("source ended during calibration (needs 3 s of frames)")
            skin, background = calibrate_from_frames(bg_frames, palm[-1])
            print(
                f"calibrated: skin model from the palm box, background from {len(bg_frames)} frames"
            )
        finger_model = None if args.geometric else default_finger_model()
        detector = ContourHandDetector(skin, background=background, finger_model=finger_model)
        policy = GesturePolicy(
            PolicyConfig(
                mode=ControlMode(args.mode),
                arm_by_gesture=args.arm_by_gesture,
                land_after_lost_s=args.land_after_lost,
            )
        )
        sender = None
        if not args.no_send:
            sender = MavlinkSender.connect(args.connect)
            session_parts.append(sender)
            sender.wait_vehicle(timeout_s=10.0)
            sender.guided()
        preview = PreviewWriter(args.preview) if args.preview else None
        if preview:
            session_parts.append(preview)
        recorder = _open_recorder(args.record) if args.record else None
        if recorder:
            session_parts.append(recorder)
        session = GestureSession(
            detector, GestureClassifier(), policy, sender=sender, preview=preview, recorder=recorder
        )
        n = 0
        last_print = time.monotonic()
        wall_start = time.monotonic()
        for frame in frames:
            if args.max_frames is not None and n >= args.max_frames:
                break
            if args.realtime and camera is None:  # a camera is paced by itself
                lag_s = wall_start + frame.time_us / 1e6 - time.monotonic()
                if lag_s > 0:
                    time.sleep(lag_s)
            result = session.step(frame)
            n += 1
            for action in result.output.actions:
                print(f"{frame.time_us / 1e6:8.2f} s  {action.value.upper()}")
            if time.monotonic() - last_print > 1.0:
                last_print = time.monotonic()
                print(f"{frame.time_us / 1e6:8.2f} s  {result.output.status}", flush=True)
        print(f"processed {n} frames from {source.description}")
        source.close()
        return 0
    except (
        SourceError,
        SenderError,
        SkinModelError,
        FingerModelError,
        DetectorError,
        OSError,
    ) as exc:
        print(f"gcs gesture: {exc}", file=sys.stderr)
        return 1
    finally:
        for part in session_parts:
            part.close()


def _open_recorder(path: str) -> Any:
    """Lazy import: the logs package is optional for gesture control."""
    try:
        from logs.recorder import FlightRecorder
    except ImportError as exc:
        raise OSError(f"--record needs the logs package: {exc}") from exc
    return FlightRecorder(path, start_epoch_us=time.time_ns() // 1000)
