"""Refit the shipped models from a labelled photo folder: `python -m gcs.gesture.fitting DIR`.

Produces `models/skin_prior.npz` (P(skin | colour) pooled over every calibrated training image)
and `models/finger_mlp.npz` (the finger-count network on `shape_features`). The features are
computed by exactly the per-image path `evaluate` uses (calibrate on the box, detect in it), so
the model is fitted on what it will see. Deterministic for a given folder and seed.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from gcs.gesture.detector import ContourHandDetector
from gcs.gesture.evaluate import LabelsError, load_image, read_labels
from gcs.gesture.fingers import FingerCountModel
from gcs.gesture.skin import (
    MODEL_DIR,
    N_BINS,
    SkinModel,
    SkinModelError,
    colour_histogram,
    quantise_ycrcb,
)


@dataclass(frozen=True, slots=True)
class TrainingSet:
    """Features and labels of every image the detector found a hand in, plus the skin prior."""

    features: np.ndarray
    labels: np.ndarray
    prior: SkinModel
    skipped: int


def collect(folder: str | Path) -> TrainingSet:
    """Calibrate + detect on every boxed image; pool calibrated masks into a skin prior."""
    skin_hist = np.zeros(N_BINS, np.float64)
    other_hist = np.zeros(N_BINS, np.float64)
    feats: list[np.ndarray] = []
    labels: list[int] = []
    skipped = 0
    for item in read_labels(folder):
        if item.box_xyxy is None:
            skipped += 1
            continue
        image = load_image(item.path)
        try:
            skin, mask = SkinModel.calibrate(image, item.box_xyxy)
        except SkinModelError:
            skipped += 1
            continue
        bins = quantise_ycrcb(image)
        skin_hist += colour_histogram(bins, mask > 0)
        other_hist += colour_histogram(bins, mask == 0)
        obs = ContourHandDetector(skin).detect(image, item.box_xyxy)
        if not obs.found or obs.features is None:
            skipped += 1
            continue
        feats.append(obs.features)
        labels.append(item.fingers)
    prior = SkinModel.from_histograms(
        (skin_hist / max(skin_hist.sum(), 1e-9)).astype(np.float32),
        (other_hist / max(other_hist.sum(), 1e-9)).astype(np.float32),
    )
    return TrainingSet(np.asarray(feats), np.asarray(labels), prior, skipped)


def cross_validate(data: TrainingSet, *, folds: int = 5, seed: int = 7, **fit_kw: float) -> float:
    """Mean k-fold accuracy of `FingerCountModel.fit` on the collected features."""
    rng = np.random.default_rng(seed)
    order = rng.permutation(len(data.labels))
    scores = []
    for k in range(folds):
        test = order[k::folds]
        train = np.setdiff1d(order, test)
        model = FingerCountModel.fit(data.features[train], data.labels[train], rng, **fit_kw)
        pred = model.probabilities(data.features[test]).argmax(axis=1)
        scores.append(float(np.mean(pred == data.labels[test])))
    return float(np.mean(scores))


def main(argv: list[str] | None = None) -> int:
    """Fit and write both model files; prints cross-validated accuracy."""
    parser = argparse.ArgumentParser(prog="python -m gcs.gesture.fitting")
    parser.add_argument("folder", help="labelled training folder (labels.csv with boxes)")
    parser.add_argument("--out", default=str(MODEL_DIR), help="where to write the .npz files")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--cv", action="store_true", help="also report 5-fold accuracy")
    args = parser.parse_args(argv)
    try:
        data = collect(args.folder)
    except LabelsError as exc:
        print(f"fitting: {exc}", file=sys.stderr)
        return 2
    print(f"collected {len(data.labels)} hands, skipped {data.skipped}")
    if args.cv:
        print(f"5-fold accuracy: {100 * cross_validate(data):.1f} %")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    data.prior.save(out / "skin_prior.npz")
    model = FingerCountModel.fit(data.features, data.labels, np.random.default_rng(args.seed))
    model.save(out / "finger_mlp.npz")
    train_acc = float(np.mean(model.probabilities(data.features).argmax(axis=1) == data.labels))
    print(f"training accuracy {100 * train_acc:.1f} %; wrote {out}/skin_prior.npz, finger_mlp.npz")
    return 0


if __name__ == "__main__":
    sys.exit(main())
