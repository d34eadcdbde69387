from __future__ import annotations

from dataclasses import asdict

import numpy as np
import pytest
from sklearn.metrics import roc_auc_score

from recontrain.evaluation.classifiers import classifier_scores
from recontrain.evaluation.object_bootstrap import object_bootstrap, rank_roc_auc
from recontrain.evaluation.report import grasp_table


def test_rank_roc_auc_is_scikit_learns_with_ties() -> None:
    rng = np.random.default_rng(0)
    labels = rng.random(300) < 0.4
    scores = np.round(rng.random(300) + 0.3 * labels, 1)  # coarse scores: many ties
    assert rank_roc_auc(labels, scores) == pytest.approx(roc_auc_score(labels, scores))
    assert np.isnan(rank_roc_auc(np.ones(5, bool), np.arange(5.0)))


def _clustered(objects: int, per_object: int, rng: np.random.Generator) -> tuple[np.ndarray, ...]:
    """Attempts whose success rate and scores shift with their object, plus a per-attempt signal."""
    ids = np.repeat(np.arange(objects), per_object)
    rate = rng.uniform(0.1, 0.9, objects)[ids]
    labels = rng.random(len(ids)) < rate
    scores = rng.normal(0, 1, objects)[ids] + labels + rng.normal(0, 1, len(ids))
    return labels, scores, ids


def test_the_interval_reflects_the_objects_not_the_attempts() -> None:
    rng = np.random.default_rng(1)
    widths = []
    for objects, per_object in ((200, 4), (8, 100)):  # 800 attempts either way
        labels, scores, ids = _clustered(objects, per_object, rng)
        s = object_bootstrap(labels, {"net": scores, "blind": rng.random(len(ids))}, ids, "blind", draws=400)
        assert s["net"]["roc_auc_low"] < rank_roc_auc(labels, scores) < s["net"]["roc_auc_high"]
        widths.append(s["net"]["roc_auc_high"] - s["net"]["roc_auc_low"])
    assert widths[1] > 2 * widths[0]  # 8 objects pin the ROC-AUC down far less than 200


def test_differences_keep_the_pairing_of_the_draws() -> None:
    rng = np.random.default_rng(2)
    labels, scores, ids = _clustered(12, 50, rng)
    same = object_bootstrap(labels, {"net": scores, "blind": scores}, ids, "blind", draws=200)["net"]
    assert (same["vs_reference_low"], same["vs_reference_high"], same["above_reference"]) == (0.0, 0.0, 0.0)
    better = object_bootstrap(labels, {"net": scores + 3 * labels, "blind": scores}, ids, "blind", draws=200)
    assert better["net"]["vs_reference_low"] > 0 and better["net"]["above_reference"] == 1.0
    whole = rank_roc_auc(labels, scores + 3 * labels) - rank_roc_auc(labels, scores)
    assert better["net"]["vs_reference"] == pytest.approx(whole)
    assert set(better["blind"]) == {"roc_auc_low", "roc_auc_high"}


def test_the_grasp_table_gives_the_interval_and_the_lead_over_the_blind_net() -> None:
    rng = np.random.default_rng(3)
    labels = rng.random(100) < 0.4
    net = asdict(classifier_scores(labels, 0.3 + 0.4 * labels * rng.random(100)))
    blind = asdict(classifier_scores(labels, rng.random(100)))
    lead = net["roc_auc"] - blind["roc_auc"]
    net |= {"roc_auc_low": 0.7, "roc_auc_high": 0.81, "vs_reference": lead, "vs_reference_low": 0.01,
            "vs_reference_high": 0.3, "above_reference": 0.97}  # fmt: skip
    blind |= {"roc_auc_low": 0.4, "roc_auc_high": 0.6}
    rows = grasp_table({"grasp-pointsdf-fixed": net, "grasp-blind": blind}).splitlines()
    assert f"| {net['roc_auc']:.3f} (0.70-0.81) | {lead:+.3f} (+0.01 to +0.30; 97%) |" in rows[2]
    assert f"| {blind['roc_auc']:.3f} (0.40-0.60) |  |" in rows[3]
