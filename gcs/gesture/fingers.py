"""Finger counting from a hand mask: contour geometry features and the fitted count model.

The detector hands over a clean binary hand mask with the palm centre and radius (from the
distance transform). `shape_features` turns it into a scale-free vector: how many times circles
of 1.2..3 palm radii cross the hand (fingers cut the circle), convexity-defect counts at several
depths, solidity/extent ratios, a coarse angular coverage profile and a 10x10 mask thumbnail
aligned on the palm. `FingerCountModel` is a one-hidden-layer network (numpy only) fitted on
those features plus a HOG of the hand box (see `gcs/gesture/models/README.md` for the data and
how to refit); without a model file, `geometric_count` (fingertips on the hull far from the
palm) is used.
Pure: arrays in, arrays out.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

MODEL_PATH = Path(__file__).with_name("models") / "finger_mlp.npz"
RING_RADII = (1.2, 1.4, 1.6, 1.8, 2.0, 2.2, 2.4, 2.7, 3.0)  # x palm radius
DEFECT_DEPTHS = (0.3, 0.5, 0.7, 0.9, 1.1)  # x palm radius
ANGLE_BINS = 12
THUMB_SIDE = 10  # thumbnail is THUMB_SIDE x THUMB_SIDE
WRIST_CUT = 1.6  # mask below palm centre + WRIST_CUT x radius is forearm, not hand
N_CLASSES = 6
RING_SAMPLES = 144
HOG_SIDE = 64
HOG_CELL = 8
HOG_BINS = 9


class FingerModelError(ValueError):
    """The finger-count model file is missing, corrupt or does not match the features."""


@dataclass(frozen=True, slots=True)
class HandShape:
    """Geometry the detector measured, in region pixels (after any resize)."""

    mask: np.ndarray  # uint8 0/255, hand only (wrist cut), region-sized
    contour: np.ndarray  # (N, 1, 2) int32
    hull_idx: np.ndarray  # indices into contour
    defects: np.ndarray  # (K, 4) int32 rows: start, end, far, depth*256 (OpenCV convention)
    palm_centre_px: tuple[float, float]
    palm_radius_px: float
    fingertips_px: tuple[tuple[int, int], ...]


def cut_wrist(mask: np.ndarray, centre: tuple[float, float], radius: float) -> np.ndarray:
    """Remove everything more than WRIST_CUT palm radii below the palm centre (the forearm)."""
    out = mask.copy()
    y_cut = int(round(centre[1] + WRIST_CUT * radius))
    if 0 <= y_cut < out.shape[0]:
        out[y_cut:, :] = 0
    return out


def fingertips(
    contour: np.ndarray, hull_idx: np.ndarray, centre: tuple[float, float], radius: float
) -> tuple[tuple[int, int], ...]:
    """Hull points farther than 1.7 palm radii from the palm centre, above the wrist, merged
    when closer than 0.6 radii (one fingertip gives several hull points)."""
    pts = contour[hull_idx.ravel(), 0, :].astype(np.float64)
    cx, cy = centre
    d = np.hypot(pts[:, 0] - cx, pts[:, 1] - cy)
    keep = (d > 1.7 * radius) & (pts[:, 1] < cy + 0.9 * radius)
    tips: list[tuple[float, float, float]] = []
    for (x, y), dist in zip(pts[keep], d[keep], strict=True):
        for i, (tx, ty, td) in enumerate(tips):
            if np.hypot(x - tx, y - ty) < 0.6 * radius:
                if dist > td:
                    tips[i] = (x, y, dist)
                break
        else:
            tips.append((x, y, dist))
    return tuple((int(x), int(y)) for x, y, _ in tips)


def geometric_count(shape: HandShape) -> int:
    """Finger count 0..5 from fingertips alone (used when no fitted model is available)."""
    return min(5, len(shape.fingertips_px))


def shape_features(shape: HandShape) -> np.ndarray:
    """Scale-free feature vector (float32) of a hand shape; length `feature_length()`."""
    mask = shape.mask > 0
    h, w = mask.shape
    cx, cy = shape.palm_centre_px
    r = max(shape.palm_radius_px, 1.0)
    feats: list[float] = []
    # ring crossings and coverage: each raised finger cuts the circle once
    ang = np.linspace(0.0, 2.0 * np.pi, RING_SAMPLES, endpoint=False)
    for k in RING_RADII:
        xs = np.clip(np.round(cx + k * r * np.cos(ang)).astype(int), 0, w - 1)
        ys = np.clip(np.round(cy - k * r * np.sin(ang)).astype(int), 0, h - 1)
        inside = (
            (cx + k * r * np.cos(ang) >= 0)
            & (cx + k * r * np.cos(ang) < w)
            & (cy - k * r * np.sin(ang) >= 0)
            & (cy - k * r * np.sin(ang) < h)
        )
        on = mask[ys, xs] & inside
        feats.append(float(np.count_nonzero(on & ~np.roll(on, 1))))
        feats.append(float(on.mean()))
    # convexity defects deeper than d palm radii
    depths = shape.defects[:, 3] / 256.0 / r if len(shape.defects) else np.zeros(0)
    feats.extend(float(np.count_nonzero(depths > d)) for d in DEFECT_DEPTHS)
    feats.append(float(len(shape.fingertips_px)))
    # global ratios
    area = float(cv2.contourArea(shape.contour))
    hull_area = float(cv2.contourArea(shape.contour[shape.hull_idx.ravel()])) or 1.0
    _, y, bw, bh = cv2.boundingRect(shape.contour)
    pts = shape.contour[:, 0, :].astype(np.float64)
    max_d = float(np.max(np.hypot(pts[:, 0] - cx, pts[:, 1] - cy))) if len(pts) else 0.0
    feats += [
        area / hull_area,
        area / (r * r),
        hull_area / (r * r),
        float(cv2.arcLength(shape.contour, True)) / r,
        max_d / r,
        bw / r,
        bh / r,
        (cy - y) / r,
    ]
    # angular coverage of the hand beyond 1.5 palm radii (where fingers are)
    yy, xx = np.nonzero(mask)
    dx, dy = xx - cx, cy - yy
    far = np.hypot(dx, dy) > 1.5 * r
    theta = np.arctan2(dy[far], dx[far])
    hist, _ = np.histogram(theta, bins=ANGLE_BINS, range=(-np.pi, np.pi))
    feats.extend((hist / (r * r)).astype(float).tolist())
    # thumbnail of the mask aligned on the palm: x in [-3r, 3r], y in [-3.6r, 1.6r]
    src = np.float32(
        [[cx - 3 * r, cy - 3.6 * r], [cx + 3 * r, cy - 3.6 * r], [cx - 3 * r, cy + 1.6 * r]]
    )
    dst = np.float32([[0, 0], [THUMB_SIDE, 0], [0, THUMB_SIDE]])
    warp = cv2.getAffineTransform(src, dst)
    thumb = cv2.warpAffine(
        shape.mask.astype(np.float32) / 255.0, warp, (THUMB_SIDE, THUMB_SIDE), flags=cv2.INTER_AREA
    )
    feats.extend(thumb.ravel().astype(float).tolist())
    return np.asarray(feats, dtype=np.float32)


def shape_feature_length() -> int:
    """Length of the vector `shape_features` returns."""
    return 2 * len(RING_RADII) + len(DEFECT_DEPTHS) + 1 + 8 + ANGLE_BINS + THUMB_SIDE * THUMB_SIDE


def appearance_features(frame_bgr: np.ndarray, box_xyxy: tuple[int, int, int, int]) -> np.ndarray:
    """Histogram of oriented gradients of the hand box (square, 64x64, 8 px cells, 2x2 blocks).

    Why: a mask loses fingers that touch or cross the palm (the "OK" sign, a thumb folded in);
    grey-level edges keep them. Dalal-Triggs layout: 8x8 cells of 9 unsigned orientation bins,
    each 2x2 block L2-normalised -> 7 x 7 x 36 = 1764 values.
    """
    x0, y0, x1, y1 = box_xyxy
    side = float(max(x1 - x0, y1 - y0, 2))
    cx, cy = (x0 + x1) / 2.0, (y0 + y1) / 2.0
    src = np.float32(
        [
            [cx - side / 2, cy - side / 2],
            [cx + side / 2, cy - side / 2],
            [cx - side / 2, cy + side / 2],
        ]
    )
    dst = np.float32([[0, 0], [HOG_SIDE, 0], [0, HOG_SIDE]])
    patch_bgr = cv2.warpAffine(
        frame_bgr,
        cv2.getAffineTransform(src, dst),
        (HOG_SIDE, HOG_SIDE),
        flags=cv2.INTER_AREA,
        borderMode=cv2.BORDER_REPLICATE,
    )
    patch = cv2.cvtColor(patch_bgr, cv2.COLOR_BGR2GRAY).astype(np.float32)
    gx = cv2.Sobel(patch, cv2.CV_32F, 1, 0, ksize=1)
    gy = cv2.Sobel(patch, cv2.CV_32F, 0, 1, ksize=1)
    mag = np.hypot(gx, gy)
    orient = np.minimum(
        ((np.arctan2(gy, gx) % np.pi) / np.pi * HOG_BINS).astype(np.intp), HOG_BINS - 1
    )
    n_cells = HOG_SIDE // HOG_CELL
    cell_of = np.arange(HOG_SIDE) // HOG_CELL
    idx = (cell_of[:, None] * n_cells + cell_of[None, :]) * HOG_BINS + orient
    cells = np.bincount(idx.ravel(), mag.ravel(), minlength=n_cells * n_cells * HOG_BINS)
    cells = cells.reshape(n_cells, n_cells, HOG_BINS)
    blocks = np.concatenate(
        [cells[:-1, :-1], cells[:-1, 1:], cells[1:, :-1], cells[1:, 1:]], axis=2
    )
    norm = np.sqrt((blocks * blocks).sum(axis=2, keepdims=True) + 1e-3)
    return (blocks / norm).ravel().astype(np.float32)


def appearance_feature_length() -> int:
    """Length of the vector `appearance_features` returns."""
    n = HOG_SIDE // HOG_CELL - 1
    return n * n * 4 * HOG_BINS


def feature_length() -> int:
    """Length of the model input: shape features then appearance features."""
    return shape_feature_length() + appearance_feature_length()


@dataclass(frozen=True, slots=True)
class FingerCountModel:
    """Standardise -> tanh hidden layer -> softmax over 0..5 fingers. Weights from `fit`."""

    mean: np.ndarray
    scale: np.ndarray
    w1: np.ndarray
    b1: np.ndarray
    w2: np.ndarray
    b2: np.ndarray

    def __post_init__(self) -> None:
        n = feature_length()
        if self.mean.shape != (n,) or self.scale.shape != (n,) or self.w1.shape[0] != n:
            raise FingerModelError(f"model expects {self.w1.shape[0]} features, detector has {n}")
        if self.w2.shape[1] != N_CLASSES:
            raise FingerModelError(f"model must have {N_CLASSES} outputs, has {self.w2.shape[1]}")

    def probabilities(self, features: np.ndarray) -> np.ndarray:
        """Class probabilities (rows sum to 1) for a (n,) or (m, n) feature array."""
        x = (np.atleast_2d(features).astype(np.float64) - self.mean) / self.scale
        hid = np.tanh(x @ self.w1 + self.b1)
        logits = hid @ self.w2 + self.b2
        logits -= logits.max(axis=1, keepdims=True)
        p = np.exp(logits)
        return p / p.sum(axis=1, keepdims=True)

    @classmethod
    def load(cls, path: str | Path = MODEL_PATH) -> FingerCountModel:
        """Read weights written by `save`."""
        try:
            with np.load(path) as d:
                arrays = {
                    k: d[k].astype(np.float64) for k in ("mean", "scale", "w1", "b1", "w2", "b2")
                }
        except (OSError, KeyError, ValueError) as exc:
            raise FingerModelError(f"cannot load finger model {path}: {exc}") from exc
        return cls(**arrays)

    def save(self, path: str | Path) -> None:
        """Write weights as float32 npz."""
        np.savez_compressed(
            path,
            **{
                k: getattr(self, k).astype(np.float16 if k == "w1" else np.float32)
                for k in ("mean", "scale", "w1", "b1", "w2", "b2")
            },
        )

    @classmethod
    def fit(
        cls,
        features: np.ndarray,
        labels: np.ndarray,
        rng: np.random.Generator,
        *,
        hidden: int = 32,
        weight_decay: float = 5e-2,
        steps: int = 1500,
        learning_rate: float = 0.01,
    ) -> FingerCountModel:
        """Full-batch Adam on softmax cross-entropy with L2 decay; deterministic given `rng`."""
        x = np.asarray(features, np.float64)
        y = np.asarray(labels, np.int64)
        if x.ndim != 2 or x.shape[1] != feature_length() or len(x) != len(y) or len(x) == 0:
            raise FingerModelError("fit needs (m, feature_length()) features and m labels")
        mean = x.mean(axis=0)
        scale = x.std(axis=0) + 1e-3
        xs = (x - mean) / scale
        onehot = np.eye(N_CLASSES)[y]
        params = [
            rng.normal(0, 1 / np.sqrt(x.shape[1]), (x.shape[1], hidden)),
            np.zeros(hidden),
            rng.normal(0, 1 / np.sqrt(hidden), (hidden, N_CLASSES)),
            np.zeros(N_CLASSES),
        ]
        m_t = [np.zeros_like(p) for p in params]
        v_t = [np.zeros_like(p) for p in params]
        for t in range(1, steps + 1):
            w1, b1, w2, b2 = params
            hid = np.tanh(xs @ w1 + b1)
            logits = hid @ w2 + b2
            logits -= logits.max(axis=1, keepdims=True)
            p = np.exp(logits)
            p /= p.sum(axis=1, keepdims=True)
            g_logits = (p - onehot) / len(xs)
            g_w2 = hid.T @ g_logits + weight_decay * w2
            g_b2 = g_logits.sum(axis=0)
            g_hid = (g_logits @ w2.T) * (1 - hid * hid)
            g_w1 = xs.T @ g_hid + weight_decay * w1
            g_b1 = g_hid.sum(axis=0)
            for i, g in enumerate((g_w1, g_b1, g_w2, g_b2)):
                m_t[i] = 0.9 * m_t[i] + 0.1 * g
                v_t[i] = 0.999 * v_t[i] + 0.001 * g * g
                m_hat = m_t[i] / (1 - 0.9**t)
                v_hat = v_t[i] / (1 - 0.999**t)
                params[i] = params[i] - learning_rate * m_hat / (np.sqrt(v_hat) + 1e-8)
        return cls(mean, scale, *params)
