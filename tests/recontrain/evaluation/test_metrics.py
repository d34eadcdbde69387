"""Reconstruction metrics against analytic answers: concentric spheres, open meshes, an empty prediction."""

from __future__ import annotations

import pytest
import trimesh

from recontrain.evaluation.metrics import Truth, mesh_metrics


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


@pytest.mark.parametrize("normalise", [True, False])
def test_a_truth_prepared_once_scores_every_prediction_as_the_mesh_itself(normalise: bool) -> None:
    truth_mesh = trimesh.creation.box((0.3, 0.5, 0.8))
    truth = Truth.of(truth_mesh, normalise, seed=3)
    sizes = [(0.25, 0.5, 0.7), (0.35, 0.45, 0.9)]  # boxes: 12 faces keep the winding numbers cheap
    predictions = [trimesh.creation.box(size).apply_translation((0.02, 0, 0)) for size in sizes]
    for pred in predictions:  # the same truth twice: nothing of the first scoring leaks into the second
        assert mesh_metrics(pred, truth) == mesh_metrics(pred, truth_mesh, normalise, seed=3)
    assert mesh_metrics(predictions[0], truth) != mesh_metrics(predictions[0], truth_mesh, normalise, seed=4)
