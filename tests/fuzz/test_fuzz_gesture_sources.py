"""Fuzz the gesture frame sources with damaged real image and video files.

Images (PNG, JPEG) and a video (MJPG AVI) are written by OpenCV in the test, then damaged.
Opening and reading every frame either yields 8-bit 3-channel frames or raises `SourceError`;
no other exception (cv2.error, ValueError, ...) ever escapes.
"""

from __future__ import annotations

from collections import Counter

import cv2
import numpy as np
import pytest

from gcs.gesture.sources import CaptureSource, ImageFolderSource, SourceError
from tests.fuzz.mutators import damage, scaled

IMAGES = 1000  # damaged image files, x QUADSITL_FUZZ_SCALE
VIDEOS = 250  # damaged video files, x QUADSITL_FUZZ_SCALE


def _picture(rng: np.random.Generator, h: int = 48, w: int = 64) -> np.ndarray:
    img = np.zeros((h, w, 3), np.uint8)
    cv2.circle(img, (w // 2, h // 2), h // 3, (40, 120, 220), -1)  # a skin-ish blob
    img += rng.integers(0, 30, size=img.shape, dtype=np.uint8)
    return img


def _read_all(source) -> int:
    n = 0
    try:
        for frame in source.frames():
            img = frame.image_bgr
            assert img.dtype == np.uint8 and img.ndim == 3 and img.shape[2] == 3, img.shape
            n += 1
    finally:
        source.close()
    return n


def _outcome(open_and_read, what: str, tally: Counter) -> None:
    try:
        open_and_read()
    except SourceError:
        tally["SourceError"] += 1
        return
    except Exception as exc:  # the invariant under test
        pytest.fail(f"{what}: {type(exc).__name__}: {exc}")
    tally["read"] += 1


def test_damaged_images_read_or_raise_source_error(tmp_path):
    rng = np.random.default_rng(31)
    originals = {}
    for suffix in (".png", ".jpg"):
        ok, buf = cv2.imencode(suffix, _picture(rng))
        assert ok
        originals[suffix] = buf.tobytes()
    tally: Counter[str] = Counter()
    kinds: Counter[str] = Counter()
    n = scaled(IMAGES)
    for i in range(n):
        suffix = (".png", ".jpg")[i % 2]
        kind, data = damage(originals[suffix], rng)
        kinds[kind] += 1
        folder = tmp_path / f"f{i}"
        folder.mkdir()
        (folder / f"a{suffix}").write_bytes(data)
        _outcome(lambda f=folder: _read_all(ImageFolderSource(f)), f"image {i} {kind}", tally)
    print(f"\nimage fuzz: {n} damaged files {dict(kinds)} -> {dict(tally)}")
    assert tally["SourceError"] > 0


def test_damaged_videos_read_or_raise_source_error(tmp_path):
    rng = np.random.default_rng(32)
    path = tmp_path / "clip.avi"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 15.0, (64, 48))
    assert writer.isOpened()
    for _ in range(15):
        writer.write(_picture(rng))
    writer.release()
    original = path.read_bytes()
    assert _read_all(CaptureSource.video(path)) == 15
    tally: Counter[str] = Counter()
    kinds: Counter[str] = Counter()
    n = scaled(VIDEOS)
    for i in range(n):
        kind, data = damage(original, rng)
        kinds[kind] += 1
        bad = tmp_path / f"v{i}.avi"
        bad.write_bytes(data)
        _outcome(lambda b=bad: _read_all(CaptureSource.video(b)), f"video {i} {kind}", tally)
        bad.unlink()
    print(f"\nvideo fuzz: {n} damaged files {dict(kinds)} -> {dict(tally)}")
    assert tally["SourceError"] + tally["read"] == n
