"""The grasp classifiers' scores: scikit-learn's, with undefined values 0 and one-class AUCs NaN."""

from __future__ import annotations

import numpy as np
import pytest
import sklearn.metrics as skm

from recontrain.evaluation.classifiers import (
    calibration_curve,
    classifier_scores,
    roc_auc,
    within_object_roc_auc,
)


def test_classifier_scores_agree_with_scikit_learn() -> None:
    rng = np.random.default_rng(0)
    labels = rng.random(500) < 0.3
    probs = np.clip(labels * 0.3 + rng.random(500) * 0.7, 0, 1).round(2)  # rounded: ties in the ranking
    s = classifier_scores(labels, probs)
    pred = probs >= 0.5
    assert s.f1 == pytest.approx(skm.f1_score(labels, pred))
    assert s.precision == pytest.approx(skm.precision_score(labels, pred))
    assert s.recall == pytest.approx(skm.recall_score(labels, pred))
    assert s.roc_auc == pytest.approx(skm.roc_auc_score(labels, probs))
    none = classifier_scores(labels, np.zeros(500))
    assert none.f1 == skm.f1_score(labels, np.zeros(500, bool), zero_division=0) == 0.0
    assert np.isnan(roc_auc(np.ones(4), np.ones(4)))


def test_calibration_curve_bins() -> None:
    probs = np.array([0.05, 0.05, 0.95, 0.95, 0.55])
    curve = calibration_curve(np.array([0, 1, 1, 1, 0]), probs)
    assert curve["count"] == [2, 1, 2] and curve["observed"] == [0.5, 0.0, 1.0]
    assert curve["predicted"] == pytest.approx([0.05, 0.55, 0.95])


def test_within_object_roc_auc_ranks_each_object_alone() -> None:
    # a scorer that only knows which object is easy: perfect pooled, chance within each object
    objects = np.repeat(["easy", "hard", "none"], 40)
    rng = np.random.default_rng(1)
    labels = np.concatenate([rng.random(40) < 0.9, rng.random(40) < 0.1, np.zeros(40, bool)])
    by_object = np.select([objects == "easy", objects == "hard"], [0.8, 0.2], 0.1)
    assert roc_auc(labels, by_object) > 0.85
    within, n = within_object_roc_auc(labels, by_object, objects)
    assert (within, n) == (0.5, 2)  # "none" has no success: left out
    # a scorer that ranks inside each object: the mean of scikit-learn's per-object AUCs
    scores = labels * 0.3 + rng.random(120)
    within, _ = within_object_roc_auc(labels, scores, objects)
    each = [skm.roc_auc_score(labels[objects == o], scores[objects == o]) for o in ("easy", "hard")]
    assert within == pytest.approx(np.mean(each))
    assert np.isnan(within_object_roc_auc(labels[80:], scores[80:], objects[80:])[0])
