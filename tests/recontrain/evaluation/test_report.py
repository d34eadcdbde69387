"""The report's grasp table: the chance reference a classifier's F1 is read against."""

from __future__ import annotations

import json
from dataclasses import asdict

import numpy as np
import pytest
import sklearn.metrics as skm

from recontrain.evaluation.classifiers import all_positive_f1, classifier_scores
from recontrain.evaluation.report import _finite, grasp_table


def test_grasp_table_has_the_every_attempt_a_success_reference() -> None:
    rng = np.random.default_rng(0)
    labels = rng.random(200) < 0.17
    probs = rng.random(200) * 0.4  # a classifier that never says success
    s = asdict(classifier_scores(labels, probs))
    assert all_positive_f1(s) == pytest.approx(skm.f1_score(labels, np.ones(200, bool)))
    rows = grasp_table({"grasp-voxelcnn-fixed": s}).splitlines()
    assert rows[2].startswith("| grasp-voxelcnn-fixed | 0.000 |")
    assert rows[3].startswith(f"| reference: every attempt called a success | {all_positive_f1(s):.3f} |")
    assert rows[3].endswith(f"| 200 ({int(labels.sum())}) |")


def test_grasp_table_reads_an_auc_of_one_class_back_from_json() -> None:
    labels = np.zeros(20, bool)  # a test split with no success: no ROC-AUC
    s = json.loads(json.dumps(_finite(asdict(classifier_scores(labels, np.full(20, 0.3))))))
    assert s["roc_auc"] is None
    assert "| n/a |" in grasp_table({"grasp-blind": s}).splitlines()[2]
