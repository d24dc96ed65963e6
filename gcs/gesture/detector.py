"""Hand detector: one BGR frame -> one `HandObservation`. Pure (no I/O, no clock).

Pipeline (OpenCV only, no model download): skin probability from a `SkinModel` (calibrated per
user, or the shipped prior), optionally AND a frozen `BackgroundModel`; open/close morphology;
largest contour; distance transform -> palm centre (its maximum) and palm radius (its value);
forearm cut below the palm; convex hull and convexity defects; fingertips; finger count 0..5
from the fitted `FingerCountModel` (or the fingertip count if none). Outputs are normalised so
the policy does not care about camera resolution:

- `centre_norm` (x, y): palm centre, -1..1 from the frame centre, x right, y down (image axes);
- `size_norm`: palm radius / frame height (moves with distance to camera, not with fingers);
- `tilt_rad`: hand axis from image vertical, positive = top of the hand leans to image right;
- `confidence`: 0..1, the count model's probability of the chosen class.

Other backends (e.g. a landmark model) implement `HandDetectorBackend` and plug in unchanged.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Protocol

import cv2
import numpy as np

from gcs.gesture.fingers import (
    FingerCountModel,
    HandShape,
    appearance_features,
    cut_wrist,
    fingertips,
    geometric_count,
    shape_features,
)
from gcs.gesture.skin import BackgroundModel, SkinModel

BoxXYXY = tuple[int, int, int, int]


class DetectorError(ValueError):
    """The detector was given something that is not a usable frame."""


@dataclass(frozen=True, slots=True)
class HandGeometry:
    """What the detector saw, in full-frame pixels, for previews and logs."""

    region_xyxy: BoxXYXY
    region_scale: float  # region pixels per processed pixel
    mask: np.ndarray  # uint8 0/255 in processed-region pixels (before contour selection)
    contour_px: np.ndarray  # (N, 2) int32
    hull_px: np.ndarray  # (H, 2) int32
    defects_px: np.ndarray  # (K, 2) int32 far points of deep defects
    fingertips_px: np.ndarray  # (F, 2) int32
    palm_centre_px: tuple[float, float]
    palm_radius_px: float
    box_xyxy: BoxXYXY  # bounding box of the hand contour


@dataclass(frozen=True, slots=True)
class HandObservation:
    """One frame's hand, or `found=False`. Units: normalised image coordinates (see module)."""

    found: bool
    fingers: int = -1
    confidence: float = 0.0
    centre_norm: tuple[float, float] = (0.0, 0.0)
    size_norm: float = 0.0
    tilt_rad: float = 0.0
    probabilities: tuple[float, ...] = ()
    features: np.ndarray | None = field(default=None, compare=False, repr=False)
    geometry: HandGeometry | None = field(default=None, compare=False, repr=False)

    @classmethod
    def missing(cls, geometry: HandGeometry | None = None) -> HandObservation:
        """No hand in this frame."""
        return cls(found=False, geometry=geometry)


class HandDetectorBackend(Protocol):
    """Anything that turns a frame into a hand observation (contour detector, landmark model)."""

    def detect(
        self,
        frame_bgr: np.ndarray,
        roi_xyxy: BoxXYXY | None = None,
        *,
        roi_is_hand_box: bool = True,
    ) -> HandObservation:
        """Find the hand in `frame_bgr` (optionally only inside `roi_xyxy`, full-frame px).

        `roi_is_hand_box`: the ROI is the hand's box (a labelled photo) rather than a search
        window around it (tracking), so appearance is measured in it.
        """
        ...


@dataclass(frozen=True, slots=True)
class DetectorConfig:
    """Tuning of the contour detector. Sizes relative to the processed region unless noted."""

    max_side_px: int = 320  # the region is downscaled so its longer side is at most this
    skin_threshold: float = 0.5  # P(skin) above which a pixel is hand
    min_area_frac: float = 0.01  # smallest hand contour, fraction of the region area
    min_palm_radius_px: float = 4.0  # in processed pixels
    roi_margin: float = 0.1  # an ROI is grown by this fraction of its size on each side
    open_px: int = 3
    close_px: int = 5


def check_frame(frame_bgr: object) -> np.ndarray:
    """Return `frame_bgr` as a uint8 HxWx3 array or raise DetectorError saying what is wrong."""
    if frame_bgr is None:
        raise DetectorError("frame is None (the source returned no image)")
    frame = np.asarray(frame_bgr)
    if frame.size == 0:
        raise DetectorError("frame is empty (0 pixels)")
    if frame.ndim != 3 or frame.shape[2] != 3:
        raise DetectorError(f"frame must be HxWx3 BGR, got shape {frame.shape}")
    if frame.dtype != np.uint8:
        raise DetectorError(f"frame must be uint8, got {frame.dtype}")
    if frame.shape[0] < 16 or frame.shape[1] < 16:
        raise DetectorError(f"frame {frame.shape[1]}x{frame.shape[0]} is smaller than 16x16 px")
    return frame


class ContourHandDetector:
    """Skin + background segmentation -> contour geometry -> finger count (see module doc)."""

    def __init__(
        self,
        skin: SkinModel,
        *,
        background: BackgroundModel | None = None,
        finger_model: FingerCountModel | None = None,
        config: DetectorConfig | None = None,
    ) -> None:
        self.skin = skin
        self.background = background
        self.finger_model = finger_model
        self.config = config or DetectorConfig()
        c = self.config
        self._open_kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (c.open_px, c.open_px))
        self._close_kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (c.close_px, c.close_px))

    def detect(
        self,
        frame_bgr: np.ndarray,
        roi_xyxy: BoxXYXY | None = None,
        *,
        roi_is_hand_box: bool = True,
    ) -> HandObservation:
        """Find the hand; with `roi_xyxy` (full-frame px) only a margin around it is searched.

        Appearance features are measured in the ROI when it is the hand's box (labelled
        photos, `roi_is_hand_box`), else in the found contour's box (a tracking window).
        """
        frame = check_frame(frame_bgr)
        h_px, w_px = frame.shape[:2]
        region = self._region(w_px, h_px, roi_xyxy)
        x0, y0, x1, y1 = region
        crop = frame[y0:y1, x0:x1]
        scale = max(1.0, max(crop.shape[:2]) / self.config.max_side_px)
        if scale > 1.0:
            size = (max(1, round(crop.shape[1] / scale)), max(1, round(crop.shape[0] / scale)))
            crop = cv2.resize(crop, size, interpolation=cv2.INTER_AREA)
        mask = self._segment(crop, region)
        shape = self._shape(mask)
        if shape is None:
            geometry = HandGeometry(
                region, scale, mask, *(np.zeros((0, 2), np.int32),) * 4, (0.0, 0.0), 0.0, region
            )
            return HandObservation.missing(geometry)
        geometry = self._geometry(shape, region, scale, mask)
        use_roi = roi_xyxy is not None and roi_is_hand_box
        box = tuple(int(v) for v in roi_xyxy) if use_roi else geometry.box_xyxy  # type: ignore[union-attr]
        features = np.concatenate([shape_features(shape), appearance_features(frame, box)])
        if self.finger_model is not None:
            probs = self.finger_model.probabilities(features)[0]
            fingers = int(np.argmax(probs))
            confidence = float(probs[fingers])
        else:
            fingers = geometric_count(shape)
            probs = np.eye(6)[fingers]
            confidence = 0.5
        cx, cy = geometry.palm_centre_px
        return HandObservation(
            found=True,
            fingers=fingers,
            confidence=confidence,
            centre_norm=(2.0 * cx / w_px - 1.0, 2.0 * cy / h_px - 1.0),
            size_norm=geometry.palm_radius_px / h_px,
            tilt_rad=_tilt_rad(shape.mask),
            probabilities=tuple(float(p) for p in probs),
            features=features,
            geometry=geometry,
        )

    def _region(self, w_px: int, h_px: int, roi: BoxXYXY | None) -> BoxXYXY:
        if roi is None:
            return (0, 0, w_px, h_px)
        rx0, ry0, rx1, ry1 = (int(v) for v in roi)
        if rx1 <= rx0 or ry1 <= ry0:
            raise DetectorError(f"ROI {roi} must have xmax > xmin and ymax > ymin")
        mx, my = self.config.roi_margin * (rx1 - rx0), self.config.roi_margin * (ry1 - ry0)
        x0, y0 = max(0, int(rx0 - mx)), max(0, int(ry0 - my))
        x1, y1 = min(w_px, int(rx1 + mx)), min(h_px, int(ry1 + my))
        if x1 - x0 < 16 or y1 - y0 < 16:
            raise DetectorError(f"ROI {roi} lies (mostly) outside the {w_px}x{h_px} frame")
        return (x0, y0, x1, y1)

    def _segment(self, crop: np.ndarray, region: BoxXYXY) -> np.ndarray:
        prob = cv2.GaussianBlur(self.skin.probability(crop), (5, 5), 0)
        hand = prob > self.config.skin_threshold
        if self.background is not None:
            hand &= self.background.foreground(crop, region)
        mask = hand.astype(np.uint8) * 255
        mask = cv2.morphologyEx(mask, cv2.MORPH_OPEN, self._open_kernel)
        return cv2.morphologyEx(mask, cv2.MORPH_CLOSE, self._close_kernel)

    def _shape(self, mask: np.ndarray) -> HandShape | None:
        contour = _largest_contour(mask)
        min_area = self.config.min_area_frac * mask.shape[0] * mask.shape[1]
        if contour is None or cv2.contourArea(contour) < min_area:
            return None
        solid = np.zeros_like(mask)
        cv2.drawContours(solid, [contour], -1, 255, cv2.FILLED)
        dist = cv2.distanceTransform(solid, cv2.DIST_L2, 5)
        _, radius, _, (px, py) = cv2.minMaxLoc(dist)
        if radius < self.config.min_palm_radius_px:
            return None
        centre = (float(px), float(py))
        hand = cut_wrist(solid, centre, radius)
        contour = _largest_contour(hand)
        if contour is None or len(contour) < 5:
            return None
        hull_idx = cv2.convexHull(contour, returnPoints=False)
        try:
            defects = cv2.convexityDefects(contour, hull_idx)
        except cv2.error:  # self-intersecting contour after the cut: no defects to trust
            defects = None
        defects = np.zeros((0, 4), np.int32) if defects is None else defects.reshape(-1, 4)
        return HandShape(
            mask=hand,
            contour=contour,
            hull_idx=hull_idx,
            defects=defects,
            palm_centre_px=centre,
            palm_radius_px=float(radius),
            fingertips_px=fingertips(contour, hull_idx, centre, radius),
        )

    @staticmethod
    def _geometry(
        shape: HandShape, region: BoxXYXY, scale: float, mask: np.ndarray
    ) -> HandGeometry:
        ox, oy = region[0], region[1]

        def to_frame(points: np.ndarray) -> np.ndarray:
            pts = np.asarray(points, np.float64).reshape(-1, 2) * scale + (ox, oy)
            return np.round(pts).astype(np.int32)

        r = shape.palm_radius_px
        deep = shape.defects[shape.defects[:, 3] / 256.0 > 0.5 * r] if len(shape.defects) else []
        far = shape.contour[deep[:, 2], 0, :] if len(deep) else np.zeros((0, 2))
        contour = to_frame(shape.contour[:, 0, :])
        bx, by, bw, bh = cv2.boundingRect(contour)
        cx, cy = shape.palm_centre_px
        return HandGeometry(
            region_xyxy=region,
            region_scale=scale,
            mask=mask,
            contour_px=contour,
            hull_px=to_frame(shape.contour[shape.hull_idx.ravel(), 0, :]),
            defects_px=to_frame(far),
            fingertips_px=to_frame(np.array(shape.fingertips_px, np.float64).reshape(-1, 2)),
            palm_centre_px=(cx * scale + ox, cy * scale + oy),
            palm_radius_px=r * scale,
            box_xyxy=(bx, by, bx + bw, by + bh),
        )


def _largest_contour(mask: np.ndarray) -> np.ndarray | None:
    contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    if not contours:
        return None
    return max(contours, key=cv2.contourArea)


def _tilt_rad(hand_mask: np.ndarray) -> float:
    """Principal axis of the hand (wrist cut) from image vertical, + = top leans right, rad."""
    m = cv2.moments(hand_mask, binaryImage=True)
    if m["m00"] <= 0:
        return 0.0
    axis_from_x = 0.5 * math.atan2(2.0 * m["mu11"], m["mu20"] - m["mu02"])  # y down
    # axis direction pointing up the image (negative y) measured from vertical, clockwise
    tilt = axis_from_x + math.pi / 2.0
    if tilt > math.pi / 2.0:
        tilt -= math.pi
    return float(tilt)
