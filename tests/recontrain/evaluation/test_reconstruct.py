"""The true mesh of a view sits in the view's object frame; the SDF field of a cloud is the network's."""

from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np
import torch

from recongen.meshes.catalog import read_catalog
from recongen.meshes.scene import MeshScene
from recongen.store.records import done_shard_paths
from recontrain.evaluation.reconstruct import PointSDFField, true_mesh
from recontrain.models.pointsdf import PointSDF


def test_true_mesh_reproduces_the_stored_sdf_labels(tiny_run: Path) -> None:
    catalog = {m.mesh_id: m for m in read_catalog(tiny_run / "meshes")}
    with h5py.File(done_shard_paths(tiny_run / "views")[0]) as f:
        for row in range(len(f["mesh_id"])):
            gt = true_mesh(catalog[f["mesh_id"].asstr()[row]], f["mesh_to_object"][row])
            scene = MeshScene(gt.vertices, gt.faces)
            q = f["sdf_points"][row]
            sdf = scene.distance(q) * np.where(scene.inside(q), -1.0, 1.0)
            assert np.allclose(sdf, f["sdf"][row], atol=1e-4)


def test_field_matches_the_network_in_batches() -> None:
    torch.manual_seed(0)
    net = PointSDF().eval()
    cloud, queries = np.random.default_rng(0).uniform(-0.5, 0.5, (2, 1000, 3)).astype(np.float32)
    field = PointSDFField(net, cloud, torch.device("cpu"), batch=300)  # several batches
    with torch.no_grad():
        direct = net(torch.from_numpy(cloud)[None], torch.from_numpy(queries)[None])[0].numpy()
    assert np.allclose(field(queries), direct, atol=1e-5)
