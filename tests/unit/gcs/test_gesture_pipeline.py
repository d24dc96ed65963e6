"""SYNTHETIC frames (drawn hands, known finger states) through source -> detector -> policy."""

import math

import cv2
import numpy as np
import pytest

from gcs.gesture.classifier import GestureClassifier
from gcs.gesture.cli import eval_command
from gcs.gesture.detector import ContourHandDetector, DetectorError, HandObservation
from gcs.gesture.evaluate import LabelsError, evaluate, read_labels
from gcs.gesture.fingers import FingerCountModel, FingerModelError, feature_length
from gcs.gesture.policy import Action, GesturePolicy
from gcs.gesture.session import GestureSession, PreviewWriter, calibration_box
from gcs.gesture.skin import BackgroundModel, SkinModel, SkinModelError
from gcs.gesture.sources import CaptureSource, ImageFolderSource, SourceError, open_source
from gcs.gesture.synthetic import SKIN_TONES_BGR, write_labelled_folder
from gcs.gesture.synthetic import render_empty as _render_empty
from gcs.gesture.synthetic import render_hand as _render_hand

USER_TONE = SKIN_TONES_BGR[0]  # one user: calibration and flight show the same hand


def render_hand(rng, **kw):
    return _render_hand(rng, tone_bgr=kw.pop("tone_bgr", USER_TONE), **kw)


def render_empty(rng, **kw):
    return _render_empty(rng, **kw)


def calibrated_detector(rng, **kw):
    """Calibrate the skin model the way a user does: palm held in the centre box."""
    palm = render_hand(rng, fingers=0, centre_px=(320, 250), palm_radius_px=60,
                       background_kind="flat", tilt_rad=0.0)  # fmt: skip
    skin, _ = SkinModel.calibrate(palm.image_bgr, calibration_box(640, 480))
    return ContourHandDetector(skin, **kw)


def test_geometric_count_on_synthetic_images_from_a_folder(tmp_path):
    rng = np.random.default_rng(11)
    folder = write_labelled_folder(tmp_path / "synth", rng, n_per_class=5)
    result = evaluate(folder, finger_model=None)
    assert result.n == 30
    assert result.accuracy >= 0.85, result.report()
    assert result.confusion[:, 6].sum() == 0  # every hand found


def test_detector_measures_centre_size_and_tilt(tmp_path):
    rng = np.random.default_rng(3)
    hand = render_hand(rng, fingers=5, centre_px=(400, 260), palm_radius_px=40, tilt_rad=0.3,
                       background_kind="gradient")  # fmt: skip
    obs = calibrated_detector(np.random.default_rng(1)).detect(hand.image_bgr)
    assert obs.found
    assert obs.centre_norm[0] == pytest.approx(2 * 400 / 640 - 1, abs=0.05)
    assert obs.centre_norm[1] == pytest.approx(2 * 260 / 480 - 1, abs=0.08)
    assert obs.size_norm == pytest.approx(0.95 * 40 / 480, rel=0.25)  # palm ellipse minor axis
    assert obs.tilt_rad == pytest.approx(0.3, abs=0.15)
    assert obs.geometry is not None and len(obs.geometry.fingertips_px) == 5


def test_no_hand_in_an_empty_frame():
    det = calibrated_detector(np.random.default_rng(2))
    for kind in ("flat", "noise"):
        obs = det.detect(render_empty(np.random.default_rng(5), background_kind=kind))
        assert not obs.found, kind


def test_frozen_background_removes_skin_coloured_furniture():
    rng = np.random.default_rng(4)
    det_plain = calibrated_detector(rng)
    backdrop = render_empty(np.random.default_rng(8), background_kind="flat")
    cv2.rectangle(backdrop, (20, 20), (260, 200), (120, 160, 225), cv2.FILLED)  # a "skin" cupboard
    hand = render_hand(np.random.default_rng(9), fingers=2, centre_px=(480, 300),
                       palm_radius_px=40, tilt_rad=0.0, background_kind="flat")  # fmt: skip
    frame = backdrop.copy()
    layer = np.any(hand.image_bgr != render_empty(np.random.default_rng(9)), axis=2)
    frame[layer] = hand.image_bgr[layer]
    det_bg = ContourHandDetector(det_plain.skin, background=BackgroundModel.freeze([backdrop] * 3))
    with_bg = det_bg.detect(frame)
    assert with_bg.found and with_bg.centre_norm[0] > 0.3  # the hand, not the cupboard


def test_video_of_a_hand_engages_and_steers_right(tmp_path):
    path = tmp_path / "hand.avi"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 30, (640, 480))
    for i in range(90):  # 1 s still, then 2 s moving right
        x = 240 + max(0, i - 30) * 4
        hand = render_hand(np.random.default_rng(7), fingers=5, centre_px=(x, 260),
                           palm_radius_px=45, tilt_rad=0.0, background_kind="flat",
                           lighting_gain=1.0)  # fmt: skip
        writer.write(hand.image_bgr)
    writer.release()
    source = CaptureSource.video(path)
    preview = PreviewWriter(tmp_path / "p.avi")
    detector = calibrated_detector(np.random.default_rng(0))
    session = GestureSession(detector, GestureClassifier(), GesturePolicy(), preview=preview)
    results = session.run(source.frames())
    session.preview.close()
    source.close()
    assert len(results) == 90
    assert [r.frame.time_us for r in results[:3]] == [0, 33333, 66667]
    assert sum(r.observation.found for r in results) >= 85
    assert not results[5].output.engaged  # palm not yet held 0.5 s
    assert results[29].output.engaged and results[29].output.setpoint.is_hover()
    assert results[-1].output.engaged
    assert results[-1].output.setpoint.roll_rad == pytest.approx(math.radians(15), abs=1e-6)
    assert (tmp_path / "p.avi").stat().st_size > 10_000


def test_image_folder_of_v_sign_requests_takeoff(tmp_path):
    for i in range(60):
        hand = render_hand(np.random.default_rng(100), fingers=2, centre_px=(320 + i % 3, 270),
                           palm_radius_px=45, tilt_rad=0.0, background_kind="noise")  # fmt: skip
        cv2.imwrite(str(tmp_path / f"f{i:03d}.png"), hand.image_bgr)
    session = GestureSession(calibrated_detector(np.random.default_rng(0)), GestureClassifier(),
                             GesturePolicy())  # fmt: skip
    results = session.run(open_source(images=tmp_path).frames())
    fired = [r for r in results if r.output.actions]
    assert [r.output.actions for r in fired] == [(Action.TAKEOFF,)]
    assert 1.5 <= fired[0].frame.time_us / 1e6 <= 1.9


def test_bad_frames_raise_clear_errors():
    det = calibrated_detector(np.random.default_rng(0))
    with pytest.raises(DetectorError, match="None"):
        det.detect(None)
    with pytest.raises(DetectorError, match="empty"):
        det.detect(np.zeros((0, 0, 3), np.uint8))
    with pytest.raises(DetectorError, match="uint8"):
        det.detect(np.zeros((48, 64, 3), np.float32))
    with pytest.raises(DetectorError, match="HxWx3"):
        det.detect(np.zeros((48, 64), np.uint8))
    with pytest.raises(DetectorError, match="ROI"):
        det.detect(np.zeros((48, 64, 3), np.uint8), (50, 10, 10, 40))


def test_bad_sources_raise_clear_errors(tmp_path):
    with pytest.raises(SourceError, match="non-negative"):
        CaptureSource.camera(-1)
    with pytest.raises(SourceError, match="cannot open camera 57"):
        CaptureSource.camera(57)
    with pytest.raises(SourceError, match="does not exist"):
        CaptureSource.video(tmp_path / "missing.mp4")
    junk = tmp_path / "junk.mp4"
    junk.write_bytes(b"not a video at all" * 10)
    with pytest.raises(SourceError, match=r"junk\.mp4"):
        list(CaptureSource.video(junk).frames())
    with pytest.raises(SourceError, match="no images"):
        ImageFolderSource(tmp_path)
    (tmp_path / "broken.png").write_bytes(b"\x89PNG garbage")
    with pytest.raises(SourceError, match=r"broken\.png"):
        list(ImageFolderSource(tmp_path).frames())
    with pytest.raises(SourceError, match="exactly one"):
        open_source(camera=0, images=tmp_path)


def test_calibration_and_models_reject_bad_input(tmp_path):
    frame = render_empty(np.random.default_rng(0))
    with pytest.raises(SkinModelError, match="smaller than 8x8"):
        SkinModel.calibrate(frame, (10, 10, 12, 12))
    with pytest.raises(SkinModelError, match="background"):
        SkinModel.calibrate(frame, (0, 0, 640, 480))
    with pytest.raises(SkinModelError, match="cannot load"):
        SkinModel.load(tmp_path / "nope.npz")
    with pytest.raises(FingerModelError, match="cannot load"):
        FingerCountModel.load(tmp_path / "nope.npz")


def test_shipped_models_load_and_match_the_features():
    model = FingerCountModel.load()
    assert model.mean.shape == (feature_length(),)
    p = model.probabilities(np.zeros(feature_length(), np.float32))
    assert p.shape == (1, 6) and p.sum() == pytest.approx(1.0)
    prior = SkinModel.prior()
    skin_bgr = np.full((20, 20, 3), (120, 150, 210), np.uint8)
    sky_bgr = np.full((20, 20, 3), (200, 120, 40), np.uint8)
    assert prior.probability(skin_bgr).mean() > 0.5 > prior.probability(sky_bgr).mean()


def test_fitted_model_beats_chance_on_synthetic_hands():
    """The shipped model was fitted on real photos; drawn hands are a domain shift."""
    rng = np.random.default_rng(21)
    det = calibrated_detector(np.random.default_rng(0), finger_model=FingerCountModel.load())
    hands = [render_hand(rng, fingers=k % 6) for k in range(36)]
    correct = sum(det.detect(h.image_bgr, h.box_xyxy).fingers == h.fingers for h in hands)
    assert correct / len(hands) > 0.4  # chance is 1/6


def test_eval_command_prints_accuracy_and_confusion(tmp_path, capsys):
    folder = write_labelled_folder(tmp_path / "s", np.random.default_rng(2), n_per_class=2)
    args = type("A", (), {"folder": str(folder), "no_boxes": False, "geometric": True,
                          "errors": True})()  # fmt: skip
    assert eval_command(args) == 0
    out = capsys.readouterr().out
    assert "finger-count accuracy" in out and "true\\pred" in out and "per frame" in out


def test_bad_labels_are_reported_with_the_line(tmp_path):
    (tmp_path / "labels.csv").write_text("file,fingers\na.png,7\n")
    with pytest.raises(LabelsError, match=r"labels\.csv:2"):
        read_labels(tmp_path)
    with pytest.raises(LabelsError, match="not a folder"):
        read_labels(tmp_path / "x")


def test_missing_observation_is_not_found():
    assert not HandObservation.missing().found
