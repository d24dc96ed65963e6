"""Skin colour and frozen-background models: pixels -> "is this hand?" probability.

The skin model is a lookup table P(skin | colour) over a quantised YCrCb cube (8 luma x 32 Cr x
32 Cb bins; luma is coarse so the model tolerates lighting changes). It is built either from a
calibration frame (the user's palm in a box: colours inside the box vs. outside, refined twice so
background inside the box is pushed out) or from the shipped prior (`models/skin_prior.npz`).
The background model is a per-pixel median of frames with no hand in view, frozen once taken.
Pure: numpy/OpenCV in, arrays out; no I/O except the explicit `load`/`save`.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

Y_BINS = 8
C_BINS = 32
N_BINS = Y_BINS * C_BINS * C_BINS
MODEL_DIR = Path(__file__).with_name("models")
PRIOR_PATH = MODEL_DIR / "skin_prior.npz"
OTHER_FLOOR = 0.1 / N_BINS


class SkinModelError(ValueError):
    """A skin model could not be built or loaded (bad box, empty frame, corrupt file)."""


def quantise_ycrcb(frame_bgr: np.ndarray) -> np.ndarray:
    """Map each BGR pixel to its YCrCb histogram bin index (int32, same height/width)."""
    ycc = cv2.cvtColor(frame_bgr, cv2.COLOR_BGR2YCrCb)
    y = ycc[..., 0].astype(np.int32) >> 5
    cr = ycc[..., 1].astype(np.int32) >> 3
    cb = ycc[..., 2].astype(np.int32) >> 3
    return (y << 10) | (cr << 5) | cb


def colour_histogram(bins: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """Normalised, lightly smoothed histogram of the bin indices where `mask` is true."""
    counts = np.bincount(bins[mask], minlength=N_BINS).astype(np.float32)
    # smooth across chroma so unseen neighbours of seen colours are not zero
    cube = counts.reshape(Y_BINS, C_BINS, C_BINS)
    for y in range(Y_BINS):
        cube[y] = cv2.GaussianBlur(cube[y], (5, 5), 1.0)
    # and across luma: lighting changes move colours between neighbouring luma bins
    padded = np.concatenate([cube[:1], cube, cube[-1:]])
    cube = 0.25 * padded[:-2] + 0.5 * padded[1:-1] + 0.25 * padded[2:]
    total = float(cube.sum())
    return (cube / total).ravel() if total > 0 else cube.ravel()


@dataclass(frozen=True, slots=True)
class SkinModel:
    """P(skin | quantised YCrCb colour) as a flat lookup table of N_BINS float32 in [0, 1]."""

    lut: np.ndarray

    def __post_init__(self) -> None:
        lut = np.asarray(self.lut, dtype=np.float32)
        if lut.shape != (N_BINS,) or not np.all(np.isfinite(lut)):
            raise SkinModelError(f"skin lookup table must hold {N_BINS} finite values")
        object.__setattr__(self, "lut", np.clip(lut, 0.0, 1.0))

    def probability(self, frame_bgr: np.ndarray) -> np.ndarray:
        """Per-pixel skin probability (float32, 0..1) of a BGR frame."""
        return self.lut[quantise_ycrcb(frame_bgr)]

    @classmethod
    def from_histograms(cls, skin_hist: np.ndarray, other_hist: np.ndarray) -> SkinModel:
        """Bayes ratio with equal priors: P(skin|c) = h_skin / (h_skin + h_other + floor).

        The floor (a tenth of a uniform bin's share) makes colours neither histogram has seen
        count as "not skin" instead of 0/0.
        """
        return cls(skin_hist / (skin_hist + other_hist + OTHER_FLOOR))

    @classmethod
    def calibrate(
        cls,
        frame_bgr: np.ndarray,
        box_xyxy: tuple[int, int, int, int],
        *,
        iterations: int = 2,
        context: float = 0.25,
    ) -> tuple[SkinModel, np.ndarray]:
        """Fit a per-user model from a frame with the hand (palm) filling `box_xyxy` (pixels).

        Colours inside the box are "skin", colours in a ring `context` box-sizes around it are
        "other"; `iterations` refinements re-fit both from the resulting mask so that background
        inside the box stops counting as skin. Returns the model and the hand mask (uint8 0/255)
        of the whole frame, so callers can show what the calibration saw.
        """
        frame = _check_frame(frame_bgr)
        h_px, w_px = frame.shape[:2]
        x0, y0, x1, y1 = (int(v) for v in box_xyxy)
        x0, x1 = max(0, min(x0, x1)), min(w_px, max(x0, x1))
        y0, y1 = max(0, min(y0, y1)), min(h_px, max(y0, y1))
        if x1 - x0 < 8 or y1 - y0 < 8:
            raise SkinModelError(f"calibration box {box_xyxy} is smaller than 8x8 px in the frame")
        bw, bh = x1 - x0, y1 - y0
        cx0, cy0 = max(0, int(x0 - context * bw)), max(0, int(y0 - context * bh))
        cx1, cy1 = min(w_px, int(x1 + context * bw)), min(h_px, int(y1 + context * bh))
        bins = quantise_ycrcb(frame[cy0:cy1, cx0:cx1])
        in_box = np.zeros(bins.shape, dtype=bool)
        in_box[y0 - cy0 : y1 - cy0, x0 - cx0 : x1 - cx0] = True
        skin = in_box
        if not (~in_box).any():  # box covers the frame: no "other" colours to learn from
            raise SkinModelError("calibration box must leave some background around the hand")
        model = cls(np.full(N_BINS, 0.5, np.float32))
        for _ in range(iterations + 1):
            if not skin.any():
                raise SkinModelError("calibration found no hand colours inside the box")
            model = cls.from_histograms(colour_histogram(bins, skin), colour_histogram(bins, ~skin))
            prob = cv2.GaussianBlur(model.lut[bins], (5, 5), 0)
            skin = (prob > 0.5) & in_box
        mask = np.zeros((h_px, w_px), np.uint8)
        mask[cy0:cy1, cx0:cx1] = skin.astype(np.uint8) * 255
        return model, mask

    @classmethod
    def prior(cls) -> SkinModel:
        """The shipped generic model (fitted on HandsDataset, see models/README.md)."""
        return cls.load(PRIOR_PATH)

    @classmethod
    def load(cls, path: str | Path) -> SkinModel:
        """Read a model written by `save`; raises SkinModelError with the reason if unusable."""
        try:
            with np.load(path) as data:
                return cls(data["lut"].astype(np.float32))
        except (OSError, KeyError, ValueError) as exc:
            raise SkinModelError(f"cannot load skin model {path}: {exc}") from exc

    def save(self, path: str | Path) -> None:
        """Write the lookup table as float16 (npz, compressed)."""
        np.savez_compressed(path, lut=self.lut.astype(np.float16))


class BackgroundModel:
    """Frozen background: per-pixel median of hand-free frames; foreground = colour change.

    Why: skin-coloured walls and furniture pass the colour test, but they do not move. Freeze
    the background once (the user steps aside for a second) and only changed pixels count.
    """

    def __init__(self, background_bgr: np.ndarray, *, threshold: float = 28.0) -> None:
        self.background_bgr = _check_frame(background_bgr).copy()
        self.threshold = float(threshold)

    @classmethod
    def freeze(cls, frames_bgr: list[np.ndarray], *, threshold: float = 28.0) -> BackgroundModel:
        """Median of `frames_bgr` (all the same shape); at least one frame."""
        if not frames_bgr:
            raise SkinModelError("background model needs at least one frame")
        shapes = {np.asarray(f).shape for f in frames_bgr}
        if len(shapes) != 1:
            raise SkinModelError(f"background frames differ in shape: {sorted(shapes)}")
        stack = np.stack([_check_frame(f) for f in frames_bgr])
        return cls(np.median(stack, axis=0).astype(np.uint8), threshold=threshold)

    def foreground(
        self, frame_bgr: np.ndarray, region_xyxy: tuple[int, int, int, int]
    ) -> np.ndarray:
        """Boolean mask of pixels in `region_xyxy` of the full frame that differ from background.

        `frame_bgr` is the region already cut (and possibly resized); the background is cut and
        resized the same way.
        """
        x0, y0, x1, y1 = region_xyxy
        bg = self.background_bgr[y0:y1, x0:x1]
        if bg.shape[:2] != frame_bgr.shape[:2]:
            bg = cv2.resize(
                bg, (frame_bgr.shape[1], frame_bgr.shape[0]), interpolation=cv2.INTER_AREA
            )
        diff = cv2.absdiff(frame_bgr, bg).astype(np.float32)
        dist = np.sqrt((diff * diff).sum(axis=2))
        return dist > self.threshold


def _check_frame(frame_bgr: np.ndarray) -> np.ndarray:
    frame = np.asarray(frame_bgr)
    if frame.ndim != 3 or frame.shape[2] != 3 or frame.shape[0] < 8 or frame.shape[1] < 8:
        raise SkinModelError(f"expected a BGR frame of at least 8x8 px, got shape {frame.shape}")
    if frame.dtype != np.uint8:
        raise SkinModelError(f"expected a uint8 frame, got {frame.dtype}")
    return frame
