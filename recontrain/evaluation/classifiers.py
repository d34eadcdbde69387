"""The grasp classifiers' scores on labelled attempts, by scikit-learn: F1, precision and recall at a
threshold (the paper's 0.5), accuracy, ROC-AUC, and a calibration curve."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from sklearn import calibration, metrics


@dataclass(frozen=True)
class ClassifierScores:
    f1: float
    precision: float
    recall: float
    accuracy: float
    roc_auc: float
    positives: int
    samples: int


def roc_auc(labels: np.ndarray, scores: np.ndarray) -> float:
    """Area under the ROC curve; NaN when the labels hold one class only."""
    labels = np.asarray(labels).astype(bool)
    if labels.all() or not labels.any():
        return float("nan")
    return float(metrics.roc_auc_score(labels, scores))


def within_object_roc_auc(labels: np.ndarray, scores: np.ndarray, objects: np.ndarray) -> tuple[float, int]:
    """The mean over objects of the ROC-AUC of each object's attempts alone, and how many objects it is over
    (those with both outcomes); NaN and 0 when none has. A planner ranks the grasps of one object, which the
    pooled ROC-AUC mixes with telling easy objects from hard ones (docs/reference.md)."""
    labels, scores, objects = np.asarray(labels).astype(bool), np.asarray(scores), np.asarray(objects)
    per_object = [roc_auc(labels[objects == o], scores[objects == o]) for o in np.unique(objects)]
    kept = [a for a in per_object if not np.isnan(a)]
    return (float(np.mean(kept)) if kept else float("nan")), len(kept)


def classifier_scores(labels: np.ndarray, probs: np.ndarray, threshold: float = 0.5) -> ClassifierScores:
    """F1, precision and recall of `probs >= threshold` (0 where undefined), accuracy and ROC-AUC."""
    y, pred = np.asarray(labels).astype(bool), np.asarray(probs) >= threshold
    kw = {"zero_division": 0}
    return ClassifierScores(
        float(metrics.f1_score(y, pred, **kw)), float(metrics.precision_score(y, pred, **kw)),
        float(metrics.recall_score(y, pred, **kw)), float(metrics.accuracy_score(y, pred)) if len(y) else 0.0,
        roc_auc(y, probs), int(y.sum()), len(y),
    )  # fmt: skip


def calibration_curve(labels: np.ndarray, probs: np.ndarray, bins: int = 10) -> dict[str, list[float]]:
    """Per equal-width probability bin with attempts in it: the mean predicted probability, the fraction of
    successes and the count."""
    probs, y = np.asarray(probs, dtype=np.float64), np.asarray(labels).astype(int)
    observed, predicted = calibration.calibration_curve(y, probs, n_bins=bins, strategy="uniform")
    edges = np.linspace(0.0, 1.0, bins + 1)
    count = np.bincount(np.searchsorted(edges[1:-1], probs), minlength=bins)  # scikit-learn's binning
    return {
        "predicted": predicted.tolist(),
        "observed": observed.tolist(),
        "count": count[count > 0].tolist(),
    }


def success_rate(scores: dict[str, Any]) -> float:
    """The share of the test attempts that succeeded."""
    return scores["positives"] / max(scores["samples"], 1)


def all_positive_f1(scores: dict[str, Any]) -> float:
    """F1 of calling every test attempt a success, 2p / (1 + p) at success rate p: the F1 that takes no
    classifier at all, to read the classifiers' F1 at threshold 0.5 against."""
    p = success_rate(scores)
    return 2 * p / (1 + p)
