"""Reconstruction metrics against analytic answers, and the classifier scores against scikit-learn."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from sklearn import metrics as skm

from recontrain.evaluation.metrics import calibration_curve, classifier_scores, mesh_metrics, roc_auc


def test_identical_meshes_score_perfectly() -> None:
    mesh = trimesh.creation.box((0.3, 0.5, 0.8))
    m = mesh_metrics(mesh, mesh.copy())
    assert m.iou == 1.0 and m.chamfer_l1 == 0.0 and m.normal_consistency == pytest.approx(1.0)


def test_concentric_spheres_match_the_analytic_iou_and_chamfer() -> None:
    r1, r2 = 0.3, 0.4
    inner, outer = (trimesh.creation.icosphere(5, radius=r) for r in (r1, r2))
    m = mesh_metrics(inner, outer, normalise=False)
    assert m.iou == pytest.approx((r1 / r2) ** 3, rel=0.02)
    assert m.chamfer_l1 == pytest.approx(r2 - r1, rel=0.05)  # every point is r2 - r1 from the other sphere
    assert m.normal_consistency == pytest.approx(1.0, abs=1e-3)


def test_open_meshes_get_a_volume_and_an_empty_prediction_scores_zero() -> None:
    ball = trimesh.creation.icosphere(4, radius=0.3)
    holed = trimesh.Trimesh(ball.vertices, ball.faces[5:])
    assert not holed.is_watertight  # five triangles missing, like a scan's hole
    assert mesh_metrics(holed, ball).iou > 0.99
    empty = mesh_metrics(None, ball)
    assert empty.iou == 0.0 and empty.normal_consistency == 0.0 and empty.chamfer_l1 > 0.5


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
