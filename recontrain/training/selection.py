"""PointSDF's IoU from the sign of its SDF alone, for choosing the best epoch and for budget studies.

The IoU metric's uniform points in the true mesh's padded box (`metrics.iou`), mapped into each view's object
frame once; a network is then scored by `sdf <= 0` there (and inside the reconstruction volume, as a MISE mesh
would be), without MISE or marching cubes. On thin objects the validation MSE and the IoU can part ways, so
a run may keep its best epoch by this score instead (`train.select_by = "val_iou"`; Occupancy Networks
select by validation IoU; docs/experiments.md, "select_by val_iou").
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from recongen.meshes.scene import MeshScene
from recongen.volume import DEFAULT_VOLUME, Volume
from recontrain.data.geometry_store import cloud_geometry, layout_key
from recontrain.evaluation.held_out import TestView, group_of, summarise
from recontrain.evaluation.metrics import IOU_BOX, normalising_transform, occupancy_iou
from recontrain.evaluation.reconstruct import PointSDFField, true_mesh
from recontrain.models.pointconv import LayerGeometry

SCORE_POINTS = 10_000
"""Uniform points per view, a tenth of the metric's, which rank epochs about as well
(docs/experiments.md, "Sign IoU as a stand-in for the report's IoU")."""


@dataclass
class ScoredView:
    view: TestView
    queries: np.ndarray
    """The metric's points in the view's object frame [N, 3]."""
    inside: np.ndarray
    """Which of them the true mesh holds."""
    in_volume: np.ndarray
    """Which of them the reconstruction volume holds: the only ones a prediction can hold."""


class SignIoU:
    """Mean IoU of `sdf <= 0` over fixed views, each object's views averaged first (as in the report)."""

    def __init__(
        self,
        views: list[TestView],
        points: int = SCORE_POINTS,
        seed: int = 0,
        volume: Volume = DEFAULT_VOLUME,
    ):
        self.views: list[ScoredView] = []
        self._geometries: dict[str, list[LayerGeometry]] = {}  # by the encoder's `layout_key`
        box = np.random.default_rng(seed).uniform(-IOU_BOX, IOU_BOX, (points, 3))
        for v in views:
            gt = true_mesh(v.mesh, v.mesh_to_object)
            t = normalising_transform(gt)
            x = (box - t[:3, 3]) / t[0, 0]  # the metric normalises both meshes alike: undo it for the queries
            inside = MeshScene(gt.vertices, gt.faces).inside(x)
            self.views.append(ScoredView(v, x, inside, volume.contains(x)))

    def per_group(self, net: nn.Module, device: torch.device) -> dict[str, float]:
        """'all' and each collection's mean IoU."""
        rows = []
        was_training = net.training
        net.eval()
        for i, s in enumerate(self.views):
            field = PointSDFField(net, s.view.points, device, geometry=self._geometry(net, i, device))
            pred = (field(s.queries) <= 0) & s.in_volume
            mesh_id = s.view.mesh.mesh_id
            rows.append({"model": "pointsdf", "mesh_id": mesh_id, "group": group_of(mesh_id),
                         "iou": occupancy_iou(pred, s.inside)})  # fmt: skip
        net.train(was_training)
        return {g: stats["iou"]["mean"] for g, stats in summarise(rows)["pointsdf"].items()} if rows else {}

    def _geometry(self, net: nn.Module, i: int, device: torch.device) -> list[LayerGeometry]:
        """View i's PointConv geometry for this encoder's layout: the views are fixed, so the first score
        finds every view's at once (`cloud_geometry`) and later epochs reuse it."""
        key = layout_key(net.encoder)
        if key not in self._geometries:
            clouds = [torch.as_tensor(s.view.points, dtype=torch.float32) for s in self.views]
            self._geometries[key] = cloud_geometry(net.encoder, len(clouds), clouds.__getitem__, device)
        return [LayerGeometry(*(t[i : i + 1].to(device) for t in g)) for g in self._geometries[key]]

    def __call__(self, net: nn.Module, device: torch.device) -> float:
        return self.per_group(net, device).get("all", 0.0)
