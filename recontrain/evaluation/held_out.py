"""The paper's evaluations on the test split: reconstruction of held-out objects by PointSDF and VoxelCNN
(Table I: IoU, Chamfer-L1, normal consistency per view, per object and per source) and the four grasp
classifiers (Fig. 4: F1 at 0.5, with precision, recall, ROC-AUC and a calibration curve)."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import h5py
import numpy as np
import torch
import trimesh
from torch import nn

from recongen.meshes.catalog import CatalogMesh
from recongen.store.records import done_shard_paths
from recongen.volume import DEFAULT_VOLUME, Volume
from recontrain.data.datasets import GraspClouds
from recontrain.evaluation.classifiers import calibration_curve, classifier_scores, within_object_roc_auc
from recontrain.evaluation.metrics import Truth, mesh_metrics
from recontrain.evaluation.object_bootstrap import object_bootstrap
from recontrain.evaluation.reconstruct import load_trained, pointsdf_mesh, true_mesh, voxelcnn_mesh
from recontrain.training.calibration import expected_calibration_error, logits_of

RECON_MODELS = ("pointsdf", "voxelcnn")
GRASP_MODELS = (
    "grasp-pointsdf-scratch",
    "grasp-pointsdf-fixed",
    "grasp-voxelcnn-scratch",
    "grasp-voxelcnn-fixed",
    "grasp-blind",
)
"""The grasp classifiers the report scores; the last, the geometry-blind baseline, sees no cloud."""
METRICS = ("iou", "chamfer_l1", "normal_consistency")


def group_of(mesh_id: str) -> str:
    """The collection a mesh belongs to, for per-source tables: its id without the object's own name
    ('builtin/random_urdfs', 'builtin/named', a user folder's name)."""
    return mesh_id.rsplit("/", 1)[0] if "/" in mesh_id else mesh_id


@dataclass
class TestView:
    mesh: CatalogMesh
    view_index: int
    points: np.ndarray
    mesh_to_object: np.ndarray


def views_of_split(
    views_dir: Path, catalog: dict[str, CatalogMesh], per_object: int, split: str = "test"
) -> list[TestView]:
    """The first `per_object` valid views of every object of `split` (the test split), in shard order."""
    out: list[TestView] = []
    taken: dict[str, int] = {}
    for path in done_shard_paths(views_dir):
        with h5py.File(path, "r") as f:
            ids = f["mesh_id"].asstr()[:]
            valid = f["valid"][:].astype(bool)
            for row, mesh_id in enumerate(ids):
                mesh = catalog.get(mesh_id)
                if (
                    mesh is None
                    or mesh.split != split
                    or not valid[row]
                    or taken.get(mesh_id, 0) >= per_object
                ):
                    continue
                taken[mesh_id] = taken.get(mesh_id, 0) + 1
                out.append(
                    TestView(mesh, int(f["view_index"][row]), f["points"][row], f["mesh_to_object"][row])
                )
    return out


@dataclass
class Reconstruction:
    view: TestView
    model: str
    mesh: trimesh.Trimesh | None
    truth: trimesh.Trimesh
    """The true mesh in the view's object frame."""
    metrics: dict[str, float]
    queries: int
    seconds: float


@dataclass
class ReconResults:
    rows: list[dict[str, Any]] = field(default_factory=list)
    """One per (view, model): ids, the metrics, queries and seconds."""
    examples: list[Reconstruction] = field(default_factory=list)
    """The reconstructions of each object's first view, for the gallery."""


def evaluate_reconstruction(
    views: list[TestView],
    nets: dict[str, nn.Module],
    resolution: int,
    device: torch.device,
    seed: int = 0,
    on_view: Callable[[int, int], None] | None = None,
    volume: Volume = DEFAULT_VOLUME,
    start: int = 32,
) -> ReconResults:
    """Both reconstruction models (RECON_MODELS, trained) on every test view, with all three metrics against
    the true mesh; PointSDF meshed in the reconstruction volume by MISE from a `start`^3 grid."""
    results, seen = ReconResults(), set()
    for i, view in enumerate(views):
        gt = true_mesh(view.mesh, view.mesh_to_object)
        truth = Truth.of(gt, seed=seed)  # the models' meshes of a view are scored against the same truth
        for name, net in nets.items():
            t0 = time.perf_counter()
            if name == "pointsdf":
                ex = pointsdf_mesh(net, view.points, resolution, device, volume, start)
                mesh, queries = ex.mesh, ex.queries
            else:
                mesh, queries = voxelcnn_mesh(net, view.points, device), 32**3
            seconds = time.perf_counter() - t0
            m = asdict(mesh_metrics(mesh, truth))
            results.rows.append({"mesh_id": view.mesh.mesh_id, "group": group_of(view.mesh.mesh_id),
                                 "view_index": view.view_index, "model": name, **m, "queries": queries,
                                 "seconds": seconds})  # fmt: skip
            if view.mesh.mesh_id not in seen:
                results.examples.append(Reconstruction(view, name, mesh, gt, m, queries, seconds))
        seen.add(view.mesh.mesh_id)
        if on_view:
            on_view(i + 1, len(views))
    return results


def summarise(rows: list[dict[str, Any]]) -> dict[str, dict[str, dict[str, dict[str, float]]]]:
    """model -> group ('all' too) -> metric -> {mean, std, objects, views}. Views are averaged per object
    first, so an object with more views does not weigh more. Metrics the rows lack are left out."""
    out: dict[str, dict[str, dict[str, dict[str, float]]]] = {}
    for model in sorted({r["model"] for r in rows}):
        mine = [r for r in rows if r["model"] == model]
        for group in ["all", *sorted({r["group"] for r in mine})]:
            sel = [r for r in mine if group in ("all", r["group"])]
            objects = sorted({r["mesh_id"] for r in sel})
            stats = {}
            for metric in (m for m in METRICS if m in sel[0]):
                per_object = [np.mean([r[metric] for r in sel if r["mesh_id"] == o]) for o in objects]
                stats[metric] = {"mean": float(np.mean(per_object)), "std": float(np.std(per_object)),
                                 "objects": len(objects), "views": len(sel)}  # fmt: skip
            out.setdefault(model, {})[group] = stats
    return out


def evaluate_grasps(data: GraspClouds, models_dir: Path, device: torch.device) -> dict[str, dict[str, Any]]:
    """model -> its scores on the test attempts, from its calibrated probabilities: F1, precision and recall
    at 0.5 (the paper's threshold) and at the threshold chosen on the validation split, ROC-AUC, the
    expected calibration error, the Brier score and the calibration curve; `roc_auc_within`: the mean of each
    test object's ROC-AUC, over `objects_within` objects; `groups`: F1 at 0.5 and both ROC-AUCs on each
    collection's attempts alone; `roc_auc_low` / `roc_auc_high` and, beside the blind baseline's,
    `vs_reference` (its lead) / `vs_reference_low` / `vs_reference_high` / `above_reference`: the test
    objects resampled (`object_bootstrap`)."""
    out = {}
    mesh_ids = np.array(data.mesh_ids())
    groups = np.array([group_of(m) for m in mesh_ids])
    kinds = sorted(set(groups.tolist()))
    scored: dict[str, np.ndarray] = {}
    for name in GRASP_MODELS:
        net = load_trained(name, models_dir, device)
        logits, labels = logits_of(name, net, data, device)
        probs = torch.sigmoid(net.calibrated(torch.from_numpy(logits).to(net.platt))).cpu().numpy()
        scored[name] = probs
        threshold = float(net.threshold)
        at_threshold = classifier_scores(labels, probs, threshold)
        out[name] = {
            **_scores_of(labels, probs, mesh_ids),
            "threshold": threshold,
            "f1_at_threshold": at_threshold.f1,
            "precision_at_threshold": at_threshold.precision,
            "recall_at_threshold": at_threshold.recall,
            "ece": expected_calibration_error(probs, labels),
            "brier": float(np.mean((probs - labels) ** 2)),
            "calibration": calibration_curve(labels, probs),
            "groups": {g: _scores_of(labels[(m := groups == g)], probs[m], mesh_ids[m]) for g in kinds},
        }
    for name, spread in object_bootstrap(labels, scored, mesh_ids, reference=GRASP_MODELS[-1]).items():
        out[name] |= spread
    return out


def _scores_of(labels: np.ndarray, probs: np.ndarray, mesh_ids: np.ndarray) -> dict[str, Any]:
    """`classifier_scores` at 0.5, with the ROC-AUC within an object and how many objects it is over."""
    within, objects = within_object_roc_auc(labels, probs, mesh_ids)
    return {**asdict(classifier_scores(labels, probs)), "roc_auc_within": within, "objects_within": objects}
