"""Reconstruction metrics as Occupancy Networks define them (REFERENCE.md): volumetric IoU on uniform points
in the padded box, Chamfer-L1 and normal consistency on surface samples; and the grasp-classifier scores
(F1 at 0.5, precision, recall, ROC-AUC, a calibration curve).

Both meshes are normalised the same way, by the ground truth's box: centred, longest side 1.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
import trimesh
from scipy.spatial import cKDTree

from recongen.meshes.scene import MeshScene

IOU_POINTS = 100_000
SURFACE_POINTS = 100_000
IOU_BOX = 0.55
"""Half-side of the IoU box: the unit box padded by 0.1 in all (Occupancy Networks)."""


@dataclass(frozen=True)
class MeshMetrics:
    iou: float
    chamfer_l1: float
    accuracy: float
    """Mean distance from the prediction's surface to the truth's."""
    completeness: float
    """Mean distance from the truth's surface to the prediction's."""
    normal_consistency: float

    def as_dict(self) -> dict[str, float]:
        return asdict(self)


def normalising_transform(gt: trimesh.Trimesh) -> np.ndarray:
    """4x4 similarity that centres the truth's bounding box and scales its longest side to 1."""
    lo, hi = gt.bounds
    m = np.eye(4)
    m[:3, :3] /= float((hi - lo).max())
    m[:3, 3] = -(lo + hi) / 2 / float((hi - lo).max())
    return m


def _surface(mesh: trimesh.Trimesh, n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """n points uniform on the surface by area, with their faces' unit normals."""
    area = mesh.area_faces
    face = rng.choice(len(area), n, p=area / area.sum())
    uv = rng.random((n, 2))
    flip = uv.sum(1) > 1
    uv[flip] = 1 - uv[flip]  # fold the square onto the triangle
    tri = mesh.triangles[face]
    pts = tri[:, 0] + uv[:, :1] * (tri[:, 1] - tri[:, 0]) + uv[:, 1:] * (tri[:, 2] - tri[:, 0])
    return pts, mesh.face_normals[face]


def iou(pred: trimesh.Trimesh, gt: trimesh.Trimesh, n: int = IOU_POINTS, seed: int = 0) -> float:
    """|A and B| / |A or B| on n uniform points in [-0.55, 0.55]^3; inside by winding number, so open meshes
    (scans, broken CAD) are handled."""
    pts = np.random.default_rng(seed).uniform(-IOU_BOX, IOU_BOX, (n, 3))
    a = MeshScene(pred.vertices, pred.faces).inside(pts)
    return occupancy_iou(a, MeshScene(gt.vertices, gt.faces).inside(pts))


def occupancy_iou(a: np.ndarray, b: np.ndarray) -> float:
    """|A and B| / |A or B| of two inside masks over the same points; 1 when both are empty."""
    union = (a | b).sum()
    return float((a & b).sum() / union) if union else 1.0


def surface_metrics(
    pred: trimesh.Trimesh, gt: trimesh.Trimesh, n: int = SURFACE_POINTS, seed: int = 0
) -> tuple[float, float, float]:
    """(accuracy, completeness, normal consistency) from n surface samples of each mesh and KD-trees.
    Both meshes are sampled with the same random numbers: identical meshes give identical samples."""
    p, pn = _surface(pred, n, np.random.default_rng(seed))
    g, gn = _surface(gt, n, np.random.default_rng(seed))
    d_pg, i_pg = cKDTree(g).query(p, workers=-1)
    d_gp, i_gp = cKDTree(p).query(g, workers=-1)
    normals = (np.abs((pn * gn[i_pg]).sum(1)).mean() + np.abs((gn * pn[i_gp]).sum(1)).mean()) / 2
    return float(d_pg.mean()), float(d_gp.mean()), float(normals)


def mesh_metrics(
    pred: trimesh.Trimesh | None, gt: trimesh.Trimesh, normalise: bool = True, seed: int = 0
) -> MeshMetrics:
    """All three metrics of a predicted mesh against the truth; an empty prediction scores IoU 0 and the
    Occupancy Networks convention for its distances (the box's half diagonal, normals 0)."""
    if normalise:
        m = normalising_transform(gt)
        gt = gt.copy().apply_transform(m)
        pred = pred.copy().apply_transform(m) if pred is not None else None
    if pred is None or len(pred.faces) == 0 or pred.area <= 0:
        worst = float(np.sqrt(3) * IOU_BOX)
        return MeshMetrics(0.0, worst, worst, worst, 0.0)
    acc, comp, normals = surface_metrics(pred, gt, seed=seed)
    return MeshMetrics(iou(pred, gt, seed=seed), (acc + comp) / 2, acc, comp, normals)


@dataclass(frozen=True)
class ClassifierScores:
    f1: float
    precision: float
    recall: float
    accuracy: float
    roc_auc: float
    positives: int
    samples: int

    def as_dict(self) -> dict[str, float]:
        return asdict(self)


def roc_auc(labels: np.ndarray, scores: np.ndarray) -> float:
    """Area under the ROC curve as the Mann-Whitney statistic, ties counted half (NaN with one class)."""
    labels = np.asarray(labels).astype(bool)
    pos, neg = labels.sum(), (~labels).sum()
    if pos == 0 or neg == 0:
        return float("nan")
    ranks = _average_ranks(np.asarray(scores, dtype=np.float64))
    return float((ranks[labels].sum() - pos * (pos + 1) / 2) / (pos * neg))


def _average_ranks(x: np.ndarray) -> np.ndarray:
    order = np.argsort(x, kind="mergesort")
    ranks = np.empty(len(x))
    ranks[order] = np.arange(1, len(x) + 1)
    _, inverse, counts = np.unique(x, return_inverse=True, return_counts=True)
    sums = np.bincount(inverse, weights=ranks)
    return (sums / counts)[inverse]  # tied scores share their mean rank


def classifier_scores(labels: np.ndarray, probs: np.ndarray, threshold: float = 0.5) -> ClassifierScores:
    """F1, precision and recall of `probs >= threshold` (0 where undefined, as scikit-learn's
    zero_division=0), accuracy and ROC-AUC."""
    y = np.asarray(labels).astype(bool)
    pred = np.asarray(probs) >= threshold
    tp, fp, fn = (pred & y).sum(), (pred & ~y).sum(), (~pred & y).sum()
    precision = tp / (tp + fp) if tp + fp else 0.0
    recall = tp / (tp + fn) if tp + fn else 0.0
    f1 = 2 * tp / (2 * tp + fp + fn) if tp + fp + fn else 0.0
    return ClassifierScores(
        float(f1), float(precision), float(recall), float((pred == y).mean()) if len(y) else 0.0,
        roc_auc(y, probs), int(y.sum()), len(y),
    )  # fmt: skip


def calibration_curve(labels: np.ndarray, probs: np.ndarray, bins: int = 10) -> dict[str, list[float]]:
    """Per equal-width probability bin: the mean predicted probability, the fraction of successes and the
    count (empty bins left out)."""
    probs, y = np.asarray(probs, dtype=np.float64), np.asarray(labels).astype(np.float64)
    which = np.clip((probs * bins).astype(int), 0, bins - 1)
    count = np.bincount(which, minlength=bins)
    keep = count > 0
    mean_p = np.bincount(which, probs, bins)[keep] / count[keep]
    frac = np.bincount(which, y, bins)[keep] / count[keep]
    return {"predicted": mean_p.tolist(), "observed": frac.tolist(), "count": count[keep].tolist()}
