"""The report's figures, each written as a PNG atomically: the F1 bars (cf. Fig. 4), the calibration of the
grasp classifiers, the gallery of reconstructions (cf. Fig. 3) and slices of the learned SDF."""

from __future__ import annotations

import io
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")  # files only: no display on a server
import matplotlib.pyplot as plt
import numpy as np
import trimesh
from matplotlib.figure import Figure

from recongen.meshes.scene import MeshScene
from recongen.store.records import write_bytes_atomic
from recontrain.evaluation.classifiers import all_positive_f1
from recontrain.evaluation.held_out import GRASP_MODELS, Reconstruction


def save_figure(fig: Figure, path: Path, dpi: int) -> None:
    """A figure laid out and written as PNG atomically (no torn file on a full disk), then closed."""
    fig.tight_layout()
    image = io.BytesIO()
    fig.savefig(image, format="png", dpi=dpi)
    plt.close(fig)
    write_bytes_atomic(path, image.getvalue())


def f1_figure(grasps: dict[str, dict[str, Any]], path: Path) -> None:
    names = [n for n in GRASP_MODELS if n in grasps]
    fig, ax = plt.subplots(figsize=(6, 3.2))
    ax.bar([n.replace("grasp-", "") for n in names], [grasps[n]["f1"] for n in names], color="#4c72b0")
    if names:
        ax.axhline(
            all_positive_f1(grasps[names[0]]), color="k", ls="--", lw=1, label="every attempt a success"
        )
        ax.legend(fontsize=8, loc="upper right")
    ax.set_ylabel("F1 at 0.5")
    ax.set_ylim(0, 1)
    ax.set_title("Grasp success classifiers on the test grasps (cf. Fig. 4)")
    save_figure(fig, path, 120)


def calibration_figure(grasps: dict[str, dict[str, Any]], path: Path) -> None:
    fig, ax = plt.subplots(figsize=(4.5, 4.5))
    ax.plot([0, 1], [0, 1], "k:", lw=1)
    for name, s in grasps.items():
        c = s["calibration"]
        ax.plot(c["predicted"], c["observed"], "o-", label=name.replace("grasp-", ""))
    ax.set_xlabel("predicted success probability")
    ax.set_ylabel("observed success rate")
    ax.legend(fontsize=8)
    save_figure(fig, path, 120)


PICTURE_HALF = 0.75
"""Half-side of the gallery's pictures (object frame): the cloud fills +-0.49, a completed back a bit more."""


def shade(mesh: trimesh.Trimesh | None, size: int = 160, box: float = PICTURE_HALF) -> np.ndarray:
    """A ray-cast, Lambert-shaded picture of a mesh (orthographic, from the camera side turned 40 degrees
    about y, so the completed back shows), white where the rays miss."""
    img = np.ones((size, size))
    if mesh is None:
        return img
    a = np.radians(40)
    rot = np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])
    u, v = np.meshgrid(np.linspace(-box, box, size), np.linspace(box, -box, size))
    origins = np.stack([u, -v, np.full_like(u, -2.0)], -1) @ rot.T  # image up is -y (camera convention)
    dirs = np.broadcast_to(np.array([0.0, 0.0, 1.0]) @ rot.T, origins.shape)
    t, normals = MeshScene(mesh.vertices, mesh.faces).cast(origins, np.ascontiguousarray(dirs))
    light = -np.array([0.3, 0.5, 1.0]) @ rot.T
    light /= np.linalg.norm(light)
    hit = np.isfinite(t)
    img[hit] = 0.15 + 0.8 * np.abs(normals[hit] @ light)
    return img


def gallery_figure(examples: list[Reconstruction], truths: dict[str, trimesh.Trimesh], path: Path) -> None:
    """Rows of test objects: the input cloud, PointSDF, VoxelCNN and the true mesh."""
    ids = list(dict.fromkeys(e.view.mesh.mesh_id for e in examples))
    fig, axes = plt.subplots(len(ids), 4, figsize=(8, 2.1 * len(ids)), squeeze=False)
    for row, mesh_id in enumerate(ids):
        mine = {e.model: e for e in examples if e.view.mesh.mesh_id == mesh_id}
        cloud = next(iter(mine.values())).view.points
        axes[row, 0].scatter(cloud[:, 0], -cloud[:, 1], s=0.5, c=cloud[:, 2], cmap="viridis")
        axes[row, 0].set_xlim(-PICTURE_HALF, PICTURE_HALF)
        axes[row, 0].set_ylim(-PICTURE_HALF, PICTURE_HALF)
        axes[row, 0].set_ylabel(mesh_id.rsplit("/", 1)[-1], fontsize=8)
        for col, (model, mesh) in enumerate(
            [("pointsdf", mine.get("pointsdf")), ("voxelcnn", mine.get("voxelcnn")), ("truth", None)], start=1
        ):
            picture = shade(truths[mesh_id] if model == "truth" else (mesh.mesh if mesh else None))
            axes[row, col].imshow(picture, cmap="gray", vmin=0, vmax=1)
            if mesh is not None:
                axes[row, col].set_xlabel(f"IoU {mesh.metrics['iou']:.2f}", fontsize=8)
        for col, title in enumerate(["cloud (camera view)", "PointSDF", "VoxelCNN", "true mesh"]):
            axes[0, col].set_title(title, fontsize=9)
    for ax in axes.flat:
        ax.set_xticks([])
        ax.set_yticks([])
        ax.set_aspect("equal")
    save_figure(fig, path, 110)


def slice_figure(slices: dict[str, dict[str, np.ndarray]], path: Path) -> None:
    """The learned SDF on y = 0 with its zero level (black) and the true surface (white, dashed)."""
    fig, axes = plt.subplots(1, len(slices), figsize=(3 * len(slices), 3.2), squeeze=False)
    for ax, (mesh_id, s) in zip(axes[0], slices.items(), strict=True):
        ext = [s["x"][0], s["x"][-1], s["z"][0], s["z"][-1]]
        lim = float(np.abs(s["learned"]).max()) or 1.0
        ax.imshow(s["learned"], origin="lower", extent=ext, cmap="RdBu", vmin=-lim, vmax=lim)
        ax.contour(s["x"], s["z"], s["learned"], [0.0], colors="k", linewidths=1)
        ax.contour(s["x"], s["z"], s["true"], [0.0], colors="w", linewidths=1, linestyles="--")
        ax.set_title(mesh_id.rsplit("/", 1)[-1], fontsize=9)
        ax.set_xlabel("x")
        ax.set_ylabel("z (away from the camera)")
    save_figure(fig, path, 110)
