"""SYNTHETIC hand frames with known finger states, for tests and benchmarks (not real photos).

A hand is drawn with OpenCV primitives: a palm ellipse, a forearm, and one capsule (thick
round-capped line) per raised finger; folded fingers are not drawn. Backgrounds (flat,
gradient, clutter of non-skin shapes, noise), skin tone, lighting gain, hand position, size and
tilt vary with an explicit seeded `numpy.random.Generator`, so every frame is reproducible.
Every image carries a small "SYNTHETIC" caption in a corner so it is never mistaken for data.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

SKIN_TONES_BGR = ((120, 160, 225), (95, 135, 200), (80, 110, 170), (140, 180, 235), (60, 90, 140))
BACKGROUNDS = ("flat", "gradient", "clutter", "noise")
# finger order: thumb, index, middle, ring, little
FINGER_BASE_DEG = (200.0, 115.0, 95.0, 75.0, 55.0)  # where the finger leaves the palm, CCW from +x
FINGER_DIR_DEG = (150.0, 100.0, 90.0, 80.0, 65.0)  # direction it points (image up = 90)
FINGER_LEN = (1.25, 1.55, 1.7, 1.55, 1.25)  # x palm radius, beyond the palm edge
FINGER_WIDTH = (0.42, 0.36, 0.38, 0.36, 0.32)  # x palm radius


@dataclass(frozen=True, slots=True)
class SyntheticHand:
    """A rendered frame, the hand's box (pixels, xyxy) and the ground truth."""

    image_bgr: np.ndarray
    box_xyxy: tuple[int, int, int, int]
    fingers: int
    raised: tuple[bool, bool, bool, bool, bool]
    palm_centre_px: tuple[float, float]
    palm_radius_px: float
    tilt_rad: float


def raised_for_count(count: int) -> tuple[bool, bool, bool, bool, bool]:
    """Conventional finger states for a count: 1 = index, 2 = V, 3 = +ring, 4 = no thumb, 5."""
    table = {
        0: (False,) * 5,
        1: (False, True, False, False, False),
        2: (False, True, True, False, False),
        3: (False, True, True, True, False),
        4: (False, True, True, True, True),
        5: (True,) * 5,
    }
    if count not in table:
        raise ValueError(f"finger count must be 0..5, got {count!r}")
    return table[count]  # type: ignore[return-value]


def background(kind: str, size_wh: tuple[int, int], rng: np.random.Generator) -> np.ndarray:
    """A non-skin background of `kind` (one of BACKGROUNDS)."""
    w, h = size_wh
    if kind not in BACKGROUNDS:
        raise ValueError(f"background must be one of {BACKGROUNDS}, got {kind!r}")
    base = np.array(_non_skin_colour(rng), np.float32)
    if kind == "flat":
        img = np.broadcast_to(base, (h, w, 3)).copy()
    elif kind == "gradient":
        other = np.array(_non_skin_colour(rng), np.float32)
        t = np.linspace(0.0, 1.0, w, dtype=np.float32)[None, :, None]
        img = np.broadcast_to(base * (1 - t) + other * t, (h, w, 3)).copy()
    elif kind == "clutter":
        img = np.broadcast_to(base, (h, w, 3)).copy()
        for _ in range(12):
            x0, y0 = int(rng.integers(0, w)), int(rng.integers(0, h))
            x1, y1 = x0 + int(rng.integers(20, w // 3)), y0 + int(rng.integers(20, h // 3))
            cv2.rectangle(img, (x0, y0), (x1, y1), _non_skin_colour(rng), cv2.FILLED)
    else:
        img = np.broadcast_to(base, (h, w, 3)).copy()
        img += rng.normal(0.0, 12.0, img.shape).astype(np.float32)
    return np.clip(img, 0, 255).astype(np.uint8)


def _non_skin_colour(rng: np.random.Generator) -> tuple[int, int, int]:
    """Blues, greens, greys: colours whose chroma is far from skin."""
    kind = int(rng.integers(0, 3))
    if kind == 0:  # blue-ish
        return (int(rng.integers(150, 255)), int(rng.integers(60, 160)), int(rng.integers(20, 90)))
    if kind == 1:  # green-ish
        return (int(rng.integers(40, 120)), int(rng.integers(130, 230)), int(rng.integers(30, 110)))
    g = int(rng.integers(30, 230))  # grey
    return (g, g, g)


def render_hand(
    rng: np.random.Generator,
    *,
    fingers: int | None = None,
    raised: tuple[bool, bool, bool, bool, bool] | None = None,
    size_wh: tuple[int, int] = (640, 480),
    centre_px: tuple[float, float] | None = None,
    palm_radius_px: float | None = None,
    tilt_rad: float | None = None,
    background_kind: str | None = None,
    lighting_gain: float | None = None,
    tone_bgr: tuple[int, int, int] | None = None,
) -> SyntheticHand:
    """Draw one SYNTHETIC hand; anything not given is drawn from `rng`."""
    if raised is None:
        raised = raised_for_count(int(rng.integers(0, 6)) if fingers is None else fingers)
    w, h = size_wh
    r = float(palm_radius_px if palm_radius_px is not None else rng.uniform(0.07, 0.11) * h)
    if centre_px is None:
        centre_px = (rng.uniform(0.3, 0.7) * w, rng.uniform(0.45, 0.65) * h)
    tilt = float(tilt_rad if tilt_rad is not None else rng.uniform(-0.25, 0.25))
    kind = background_kind or BACKGROUNDS[int(rng.integers(0, len(BACKGROUNDS)))]
    gain = float(lighting_gain if lighting_gain is not None else rng.uniform(0.75, 1.2))
    img = background(kind, size_wh, rng)
    tone = tone_bgr or SKIN_TONES_BGR[int(rng.integers(0, len(SKIN_TONES_BGR)))]
    layer = np.zeros((h, w), np.uint8)
    cx, cy = centre_px

    def at(angle_deg: float, dist: float) -> tuple[float, float]:
        a = math.radians(angle_deg) - tilt  # tilt > 0 leans the hand's top to image right
        return (cx + dist * math.cos(a), cy - dist * math.sin(a))

    def ipt(p: tuple[float, float]) -> tuple[int, int]:
        return (round(p[0]), round(p[1]))

    # forearm, then palm, then fingers (all into one mask, shaded afterwards)
    wrist_a, wrist_b = at(270.0, 0.8 * r), at(270.0, 4.0 * r)
    cv2.line(layer, ipt(wrist_a), ipt(wrist_b), 255, round(1.5 * r), cv2.LINE_AA)
    cv2.ellipse(layer, ipt((cx, cy)), (round(0.95 * r), round(1.15 * r)),
                -math.degrees(tilt), 0, 360, 255, cv2.FILLED, cv2.LINE_AA)  # fmt: skip
    for up, base_deg, dir_deg, length, width in zip(
        raised, FINGER_BASE_DEG, FINGER_DIR_DEG, FINGER_LEN, FINGER_WIDTH, strict=True
    ):
        if not up:
            continue
        base = at(base_deg, 0.8 * r)
        a = math.radians(dir_deg) - tilt
        tip = (base[0] + length * r * math.cos(a), base[1] - length * r * math.sin(a))
        cv2.line(layer, ipt(base), ipt(tip), 255, max(2, round(width * r)), cv2.LINE_AA)
    alpha = (layer.astype(np.float32) / 255.0)[..., None]
    shade = np.array(tone, np.float32) * gain
    # soft light from above-left so the hand is not one flat colour
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    light = 1.0 + 0.12 * (((w - xx) / w) + ((h - yy) / h) - 1.0)
    hand_rgb = np.clip(shade[None, None, :] * light[..., None], 0, 255)
    out = img.astype(np.float32) * (1 - alpha) + hand_rgb * alpha
    out = np.clip(out * 1.0, 0, 255).astype(np.uint8)
    cv2.putText(out, "SYNTHETIC", (4, h - 6), cv2.FONT_HERSHEY_PLAIN, 0.8, (0, 0, 0), 1)
    ys, xs = np.nonzero(layer[: int(min(h, cy + 1.6 * r)), :] > 127)
    box = (
        (int(xs.min()), int(ys.min()), int(xs.max()) + 1, int(ys.max()) + 1)
        if len(xs)
        else (0, 0, 1, 1)
    )
    return SyntheticHand(out, box, int(sum(raised)), tuple(raised), (cx, cy), r, tilt)  # type: ignore[arg-type]


def render_empty(
    rng: np.random.Generator,
    *,
    size_wh: tuple[int, int] = (640, 480),
    background_kind: str = "flat",
) -> np.ndarray:
    """A SYNTHETIC frame with no hand (for background models and lost-hand tests)."""
    img = background(background_kind, size_wh, rng)
    cv2.putText(img, "SYNTHETIC", (4, size_wh[1] - 6), cv2.FONT_HERSHEY_PLAIN, 0.8, (0, 0, 0), 1)
    return img


def write_labelled_folder(
    folder: str | Path, rng: np.random.Generator, n_per_class: int = 4
) -> Path:
    """Write `n_per_class` SYNTHETIC hands per count 0..5 plus labels.csv with boxes."""
    root = Path(folder)
    root.mkdir(parents=True, exist_ok=True)
    with (root / "labels.csv").open("w", newline="") as fh:
        out = csv.writer(fh)
        out.writerow(["file", "fingers", "xmin", "ymin", "xmax", "ymax"])
        for count in range(6):
            for i in range(n_per_class):
                hand = render_hand(rng, fingers=count)
                name = f"synthetic_{count}_{i:02d}.png"
                cv2.imwrite(str(root / name), hand.image_bgr)
                out.writerow([name, count, *hand.box_xyxy])
    return root


@dataclass(frozen=True, slots=True)
class GestureStep:
    """One segment of a scripted SYNTHETIC gesture clip.

    `fingers` None = no hand in view; `offset_norm` (x right, y down) moves the palm from the
    frame centre in the detector's -1..1 units; `tilt_rad` tilts the hand.
    """

    duration_s: float
    fingers: int | None
    offset_norm: tuple[float, float] = (0.0, 0.0)
    tilt_rad: float = 0.0


def write_gesture_clip(
    folder: str | Path,
    steps: list[GestureStep],
    rng: np.random.Generator,
    *,
    fps: float = 30.0,
    size_wh: tuple[int, int] = (320, 240),
    background_kind: str = "gradient",
    palm_radius_norm: float = 0.1,
) -> int:
    """Render a scripted clip as numbered JPEGs (for `gcs gesture --images DIR`); frame count.

    One background and skin tone for the whole clip (a steady camera), so the same frozen
    background and colour model hold throughout. `palm_radius_norm` is the palm radius as a
    fraction of the frame height.
    """
    if not 0.02 <= palm_radius_norm <= 0.3:
        raise ValueError(f"palm_radius_norm must be in 0.02..0.3, got {palm_radius_norm!r}")
    out = Path(folder)
    out.mkdir(parents=True, exist_ok=True)
    w, h = size_wh
    tone = SKIN_TONES_BGR[0]
    seed = int(rng.integers(0, 2**32))  # same seed each frame: the same background
    index = 0
    for step in steps:
        for _ in range(max(1, round(step.duration_s * fps))):
            frame_rng = np.random.default_rng(seed)
            if step.fingers is None:
                image = render_empty(frame_rng, background_kind=background_kind, size_wh=size_wh)
            else:
                cx = (1.0 + step.offset_norm[0]) * w / 2.0
                cy = (1.0 + step.offset_norm[1]) * h / 2.0
                image = render_hand(
                    frame_rng, fingers=step.fingers, size_wh=size_wh, centre_px=(cx, cy),
                    palm_radius_px=palm_radius_norm * h, tilt_rad=step.tilt_rad,
                    background_kind=background_kind, lighting_gain=1.0, tone_bgr=tone,
                ).image_bgr  # fmt: skip
            cv2.imwrite(str(out / f"frame_{index:05d}.jpg"), image, [cv2.IMWRITE_JPEG_QUALITY, 92])
            index += 1
    return index
