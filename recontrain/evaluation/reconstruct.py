"""Meshes from trained models: PointSDF by MISE on its SDF (the cloud encoded once, queries batched), VoxelCNN
by marching cubes of its 32^3 occupancy; and the true mesh of a view in the same object frame."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
import trimesh
from torch import nn

from recongen.meshes.catalog import CatalogMesh
from recongen.meshes.scene import MeshScene
from recongen.volume import DEFAULT_VOLUME, Volume
from recontrain.evaluation.mise import Extraction, SdfFn, mise, occupancy_mesh
from recontrain.models.factory import architecture_of, build_network
from recontrain.models.pointconv import LayerGeometry


def load_trained(name: str, models_dir: Path, device: torch.device, checkpoint: str = "best.pt") -> nn.Module:
    """A network's best-on-validation checkpoint (or `last.pt`, the latest epoch's), in eval mode."""
    path = models_dir / name / checkpoint
    if not path.is_file():
        raise FileNotFoundError(f"no trained {name} in {models_dir}: train it first")
    saved = torch.load(path, map_location="cpu", weights_only=False)
    net = build_network(name, models_dir, architecture_of(saved))
    net.load_state_dict(saved["model"])
    return net.to(device).eval()


class PointSDFField:
    """The learned SDF of one cloud: the embedding computed once, then any number of query batches."""

    def __init__(
        self,
        net: nn.Module,
        points: np.ndarray,
        device: torch.device,
        batch: int = 65_536,
        geometry: list[LayerGeometry] | None = None,
    ):
        """`geometry`: the encoder's `geometry` of these points, where a caller keeps it across networks."""
        self.net, self.device, self.batch = net, device, batch
        self.points = torch.as_tensor(points, dtype=torch.float32, device=device)[None]
        with torch.no_grad():
            self.embedding = net.encoder(self.points, geometry)

    @torch.no_grad()
    def __call__(self, queries: np.ndarray) -> np.ndarray:
        out = np.empty(len(queries), dtype=np.float32)
        for a in range(0, len(queries), self.batch):
            q = torch.as_tensor(queries[a : a + self.batch], dtype=torch.float32, device=self.device)
            sdf = self.net.decode(self.embedding, self.points, q[None])[0]
            out[a : a + len(q)] = sdf.float().cpu().numpy()
        return out


def pointsdf_mesh(
    net: nn.Module,
    points: np.ndarray,
    resolution: int,
    device: torch.device,
    volume: Volume = DEFAULT_VOLUME,
    start: int = 32,
) -> Extraction:
    field: SdfFn = PointSDFField(net, points, device)
    return mise(field, resolution, start, volume=volume)


@torch.no_grad()
def voxelcnn_mesh(net: nn.Module, points: np.ndarray, device: torch.device) -> trimesh.Trimesh | None:
    logits = net(torch.as_tensor(points, dtype=torch.float32, device=device)[None])[0]
    return occupancy_mesh(torch.sigmoid(logits).float().cpu().numpy())


def true_mesh(mesh: CatalogMesh, mesh_to_object: np.ndarray) -> trimesh.Trimesh:
    """The catalog mesh in a view's object frame (mesh_to_object maps the source file; the catalog holds
    the canonical vertices, so undo file_to_canonical first)."""
    to_object = mesh_to_object.astype(np.float64) @ np.linalg.inv(mesh.file_to_canonical)
    v = mesh.vertices.astype(np.float64) @ to_object[:3, :3].T + to_object[:3, 3]
    return trimesh.Trimesh(v, mesh.faces, process=False)


def sdf_slice(
    field: SdfFn, gt: trimesh.Trimesh, n: int = 128, volume: Volume = DEFAULT_VOLUME
) -> dict[str, np.ndarray]:
    """The learned and the true SDF on the y = 0 plane of the object frame (the plane holding the camera's
    viewing axis, so the unseen back is in it) across the volume: [n, n] grids over x (columns) and z (rows),
    with their axes `x` and `z`."""
    xs, zs = (np.linspace(volume.lo[k], volume.hi[k], n) for k in (0, 2))
    z, x = np.meshgrid(zs, xs, indexing="ij")
    pts = np.stack([x, np.zeros_like(x), z], -1).reshape(-1, 3)
    scene = MeshScene(gt.vertices, gt.faces)
    truth = scene.distance(pts) * np.where(scene.inside(pts), -1.0, 1.0)  # positive outside
    return {"x": xs, "z": zs, "learned": field(pts).reshape(n, n), "true": truth.reshape(n, n)}
