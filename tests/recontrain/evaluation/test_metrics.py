"""Reconstruction metrics against analytic answers: concentric spheres, open meshes, an empty prediction."""

from __future__ import annotations

import pytest
import trimesh

from recontrain.evaluation.metrics import mesh_metrics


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
