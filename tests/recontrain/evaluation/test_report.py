"""The report's grasp table: the chance reference a classifier's F1 is read against."""

from __future__ import annotations

import json
from dataclasses import asdict

import numpy as np
import pytest
import sklearn.metrics as skm

from recontrain.evaluation.classifiers import all_positive_f1, classifier_scores
from recontrain.evaluation.report import _finite, grasp_group_table, grasp_table


def test_grasp_table_has_the_every_attempt_a_success_reference() -> None:
    rng = np.random.default_rng(0)
    labels = rng.random(200) < 0.17
    probs = rng.random(200) * 0.4  # a classifier that never says success
    s = asdict(classifier_scores(labels, probs))
    assert all_positive_f1(s) == pytest.approx(skm.f1_score(labels, np.ones(200, bool)))
    rows = grasp_table({"grasp-voxelcnn-fixed": s}).splitlines()
    assert rows[2].startswith("| grasp-voxelcnn-fixed | 0.000 |")
    assert "| n/a |" in rows[2]  # scores from before the within-object ROC-AUC
    assert rows[3].startswith(f"| reference: every attempt called a success | {all_positive_f1(s):.3f} |")
    assert "| 0.500 | | 0.500 |" in rows[3]
    assert rows[3].endswith(f"| 200 ({int(labels.sum())}) |")
    within = grasp_table({"grasp-blind": {**s, "roc_auc_within": 0.6512, "objects_within": 7}})
    assert "| 0.651 (7) |" in within.splitlines()[2]


def test_grasp_table_reads_an_auc_of_one_class_back_from_json() -> None:
    labels = np.zeros(20, bool)  # a test split with no success: no ROC-AUC
    s = json.loads(json.dumps(_finite(asdict(classifier_scores(labels, np.full(20, 0.3))))))
    assert s["roc_auc"] is None
    assert "| n/a |" in grasp_table({"grasp-blind": s}).splitlines()[2]


def test_grasp_group_table_scores_each_collection_alone() -> None:
    labels = np.array([0, 1] * 10 + [0] * 10, bool)
    probs = np.concatenate([np.where(labels[:20], 0.9, 0.1), np.full(10, 0.2)])
    groups = np.array(["builtin/random_urdfs"] * 20 + ["builtin/named"] * 10)
    s = {"groups": {g: _finite(asdict(classifier_scores(labels[groups == g], probs[groups == g])))
                    for g in ("builtin/named", "builtin/random_urdfs")}}  # fmt: skip
    head, _, row = grasp_group_table({"grasp-blind": s}).splitlines()
    assert head.startswith("| classifier | builtin/named: ROC-AUC, within an object, F1 at 0.5 |")
    # the named attempts are all failures: no ROC-AUC; the others are separated perfectly
    name = "geometry-blind baseline (config + extent)"
    assert row == f"| {name} | n/a, n/a, 0.000 (10 attempts) | 1.000, n/a, 1.000 (20 attempts) |"
    s["groups"]["builtin/random_urdfs"] |= {"roc_auc_within": 0.75, "objects_within": 2}
    assert "| 1.000, 0.750, 1.000 (20 attempts) |" in grasp_group_table({"grasp-blind": s})
    assert grasp_group_table({"grasp-blind": {}}) == ""  # scores from before the collections
