"""Finger-count accuracy of the detector on a labelled folder of images (`gcs gesture eval`).

The folder holds `labels.csv` with a header `file,fingers[,xmin,ymin,xmax,ymax]`: `file`
relative to the folder, `fingers` 0..5, and optionally the hand box in pixels. With a box, each
image goes through what a live session does after its calibration step: the skin model is
calibrated on that box (`SkinModel.calibrate`) and the detector searches a margin around it (the
tracking window). Without a box, the shipped prior skin model runs on the whole frame. Each
image is read by `ImageFolderSource`-style decoding (cv2.imread), so the detector sees exactly
what it sees live. Timing covers calibration + detection, per frame, with `time.perf_counter`.
"""

from __future__ import annotations

import csv
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from gcs.gesture.detector import BoxXYXY, ContourHandDetector, DetectorConfig, HandObservation
from gcs.gesture.fingers import FingerCountModel, FingerModelError
from gcs.gesture.skin import SkinModel, SkinModelError

N_CLASSES = 6
MISSED = N_CLASSES  # confusion-matrix column for "no hand found"


class LabelsError(ValueError):
    """labels.csv is missing or malformed."""


@dataclass(frozen=True, slots=True)
class LabelledImage:
    """One row of labels.csv, with the path resolved."""

    path: Path
    fingers: int
    box_xyxy: BoxXYXY | None


def read_labels(folder: str | Path) -> list[LabelledImage]:
    """Parse `folder/labels.csv`; raises LabelsError naming the row that is wrong."""
    root = Path(folder)
    labels = root / "labels.csv"
    if not root.is_dir():
        raise LabelsError(f"{root} is not a folder")
    if not labels.is_file():
        raise LabelsError(f"{labels} not found (need file,fingers[,xmin,ymin,xmax,ymax])")
    rows: list[LabelledImage] = []
    with labels.open(newline="") as fh:
        reader = csv.DictReader(fh)
        if reader.fieldnames is None or not {"file", "fingers"} <= set(reader.fieldnames):
            raise LabelsError(f"{labels}: header must start with file,fingers")
        has_box = {"xmin", "ymin", "xmax", "ymax"} <= set(reader.fieldnames)
        for line, row in enumerate(reader, start=2):
            try:
                fingers = int(row["fingers"])
                box = None
                if has_box and all(
                    row.get(k) not in (None, "") for k in ("xmin", "ymin", "xmax", "ymax")
                ):
                    box = tuple(int(float(row[k])) for k in ("xmin", "ymin", "xmax", "ymax"))
            except (TypeError, ValueError) as exc:
                raise LabelsError(f"{labels}:{line}: {exc}") from exc
            if not 0 <= fingers <= 5:
                raise LabelsError(f"{labels}:{line}: fingers must be 0..5, got {fingers}")
            rows.append(LabelledImage(root / row["file"], fingers, box))  # type: ignore[arg-type]
    if not rows:
        raise LabelsError(f"{labels} has no rows")
    return rows


def load_image(path: Path) -> np.ndarray:
    """cv2.imread that raises LabelsError instead of returning None."""
    image = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if image is None:
        raise LabelsError(f"cannot read image {path}")
    return image


def observe_labelled(
    image: np.ndarray,
    box: BoxXYXY | None,
    *,
    prior: SkinModel,
    finger_model: FingerCountModel | None,
    config: DetectorConfig | None = None,
) -> HandObservation:
    """Calibrate on the box (if any) and detect: the per-image path eval and fitting share."""
    if box is None:
        return ContourHandDetector(prior, finger_model=finger_model, config=config).detect(image)
    try:
        skin, _ = SkinModel.calibrate(image, box)
    except SkinModelError:
        skin = prior
    detector = ContourHandDetector(skin, finger_model=finger_model, config=config)
    return detector.detect(image, box)


@dataclass(frozen=True, slots=True)
class EvalResult:
    """Accuracy, confusion matrix (rows = truth 0..5, columns = predicted 0..5 then missed)."""

    accuracy: float
    confusion: np.ndarray
    frame_ms: np.ndarray
    errors: tuple[tuple[str, int, int], ...]  # (file, truth, predicted or -1)

    @property
    def n(self) -> int:
        """Number of images evaluated."""
        return int(self.confusion.sum())

    def report(self) -> str:
        """Human-readable summary: accuracy, confusion matrix, timing."""
        lines = [
            f"images: {self.n}   finger-count accuracy: {100 * self.accuracy:.1f} %",
            "confusion (rows = true fingers, columns = predicted; '-' = no hand found):",
            "true\\pred " + " ".join(f"{c:>4}" for c in [*map(str, range(N_CLASSES)), "-"]),
        ]
        for t in range(N_CLASSES):
            lines.append(f"{t:>9} " + " ".join(f"{v:>4d}" for v in self.confusion[t]))
        ms = self.frame_ms
        lines.append(
            f"per frame: mean {ms.mean():.2f} ms, p50 {np.percentile(ms, 50):.2f} ms, "
            f"p95 {np.percentile(ms, 95):.2f} ms (calibration + detection)"
        )
        return "\n".join(lines)


def evaluate(
    folder: str | Path,
    *,
    finger_model: FingerCountModel | None = None,
    prior: SkinModel | None = None,
    use_boxes: bool = True,
    clock_s: Callable[[], float] = time.perf_counter,
) -> EvalResult:
    """Run the detector over every labelled image in `folder` and score the finger count."""
    items = read_labels(folder)
    prior = prior or SkinModel.prior()
    confusion = np.zeros((N_CLASSES, N_CLASSES + 1), np.int64)
    frame_ms: list[float] = []
    errors: list[tuple[str, int, int]] = []
    for item in items:
        image = load_image(item.path)
        t0 = clock_s()
        obs = observe_labelled(
            image, item.box_xyxy if use_boxes else None, prior=prior, finger_model=finger_model
        )
        frame_ms.append(1e3 * (clock_s() - t0))
        predicted = obs.fingers if obs.found else MISSED
        confusion[item.fingers, predicted] += 1
        if predicted != item.fingers:
            errors.append((str(item.path), item.fingers, obs.fingers if obs.found else -1))
    accuracy = float(np.trace(confusion[:, :N_CLASSES]) / confusion.sum())
    return EvalResult(accuracy, confusion, np.asarray(frame_ms), tuple(errors))


def default_finger_model() -> FingerCountModel | None:
    """The shipped fitted model, or None (geometric count) if it cannot be loaded."""
    try:
        return FingerCountModel.load()
    except FingerModelError:
        return None
