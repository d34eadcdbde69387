"""Reconstruction metrics as Occupancy Networks define them (docs/reference.md#metrics): volumetric IoU on
uniform points in the padded box, Chamfer-L1 and normal consistency on surface samples.

Both meshes are normalised the same way, by the ground truth's box: centred, longest side 1.
"""

from __future__ import annotations

from dataclasses import dataclass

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


def normalising_transform(gt: trimesh.Trimesh) -> np.ndarray:
    """4x4 similarity that centres the truth's bounding box and scales its longest side to 1."""
    lo, hi = gt.bounds
    m = np.eye(4)
    m[:3, :3] /= float((hi - lo).max())
    m[:3, 3] = -(lo + hi) / 2 / float((hi - lo).max())
    return m


KD_LEAF = 64
"""Points per KD-tree leaf: a prediction's samples lie off the truth's surface, where a query visits many
leaves, and at 64 (scipy's default: 16) the queries of the test meshes take a quarter less time, with the
same neighbours (docs/experiments.md, "Evaluation: the truth once a view, larger KD-tree leaves")."""


def _tree(points: np.ndarray) -> cKDTree:
    # unbalanced trees build in half the time on surface samples; the nearest neighbours are the same
    return cKDTree(points, leafsize=KD_LEAF, balanced_tree=False, compact_nodes=False)


@dataclass
class Truth:
    """A true mesh, normalised or not, and what every prediction of it is scored against, computed once: the
    IoU points and its inside mask there, its surface samples with their normals, and their KD-tree."""

    transform: np.ndarray
    """What the truth was normalised by (`normalising_transform`; the identity when it was not): the
    predictions are moved by it too."""
    points: np.ndarray
    inside: np.ndarray
    samples: np.ndarray
    normals: np.ndarray
    tree: cKDTree
    seed: int

    @classmethod
    def of(cls, gt: trimesh.Trimesh, normalise: bool = True, seed: int = 0, iou_points: int = IOU_POINTS,
           surface_points: int = SURFACE_POINTS) -> Truth:  # fmt: skip
        m = normalising_transform(gt) if normalise else np.eye(4)
        mesh = gt.copy().apply_transform(m) if normalise else gt
        points = np.random.default_rng(seed).uniform(-IOU_BOX, IOU_BOX, (iou_points, 3))
        inside = MeshScene(mesh.vertices, mesh.faces).inside(points) if iou_points else np.zeros(0, bool)
        samples, normals = _surface(mesh, surface_points, seed)
        return cls(m, points, inside, samples, normals, _tree(samples), seed)


def iou(pred: trimesh.Trimesh, gt: trimesh.Trimesh | Truth, n: int = IOU_POINTS, seed: int = 0) -> float:
    """|A and B| / |A or B| on n uniform points in [-0.55, 0.55]^3; inside by winding number, so open meshes
    (scans, broken CAD) are handled. A `Truth` brings its own points."""
    truth = gt if isinstance(gt, Truth) else Truth.of(gt, False, seed, n, 0)
    return occupancy_iou(MeshScene(pred.vertices, pred.faces).inside(truth.points), truth.inside)


def occupancy_iou(a: np.ndarray, b: np.ndarray) -> float:
    """|A and B| / |A or B| of two inside masks over the same points; 1 when both are empty."""
    union = (a | b).sum()
    return float((a & b).sum() / union) if union else 1.0


def _surface(mesh: trimesh.Trimesh, n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """n points uniform on the surface by area (trimesh's sampler), with their faces' unit normals."""
    if n == 0:
        return np.zeros((0, 3)), np.zeros((0, 3))
    points, faces = trimesh.sample.sample_surface(mesh, n, seed=seed)
    return points, mesh.face_normals[faces]


def surface_metrics(
    pred: trimesh.Trimesh, gt: trimesh.Trimesh | Truth, n: int = SURFACE_POINTS, seed: int = 0
) -> tuple[float, float, float]:
    """(accuracy, completeness, normal consistency) from n surface samples of each mesh and KD-trees.
    Both meshes are sampled with the same random numbers: identical meshes give identical samples. A `Truth`
    brings its own samples and seed."""
    truth = gt if isinstance(gt, Truth) else Truth.of(gt, False, seed, 0, n)
    g, gn = truth.samples, truth.normals
    p, pn = _surface(pred, len(g), truth.seed)
    d_pg, i_pg = truth.tree.query(p, workers=-1)
    d_gp, i_gp = _tree(p).query(g, workers=-1)
    normals = (np.abs((pn * gn[i_pg]).sum(1)).mean() + np.abs((gn * pn[i_gp]).sum(1)).mean()) / 2
    return float(d_pg.mean()), float(d_gp.mean()), float(normals)


def mesh_metrics(
    pred: trimesh.Trimesh | None, gt: trimesh.Trimesh | Truth, normalise: bool = True, seed: int = 0
) -> MeshMetrics:
    """All three metrics of a predicted mesh against the truth; an empty prediction scores IoU 0 and the
    Occupancy Networks convention for its distances (the box's half diagonal, normals 0). `gt` may be a
    `Truth` prepared once for several predictions; it then brings its own normalisation and seed."""
    if pred is None or len(pred.faces) == 0 or pred.area <= 0:
        worst = float(np.sqrt(3) * IOU_BOX)
        return MeshMetrics(0.0, worst, worst, worst, 0.0)
    truth = gt if isinstance(gt, Truth) else Truth.of(gt, normalise, seed)
    pred = pred.copy().apply_transform(truth.transform)
    acc, comp, normals = surface_metrics(pred, truth)
    return MeshMetrics(iou(pred, truth), (acc + comp) / 2, acc, comp, normals)
