"""MISE against dense evaluation of the same grid: queries and seconds per object at 128^3, 256^3 and 512^3.

Two SDFs: the exact SDF of a real built-in mesh (random_urdfs/000 scaled into the unit box; Embree distance,
winding-number sign) and the PointSDF network on this CPU (queries per second measured on its decoder, the
cloud encoded once; the dense figure at 256^3 and 512^3 is that rate times the dense count, as running it
would take hours here). Target (issue 6): MISE at most 5% of the dense queries at 512^3.

    python benchmarks/evaluate.py
"""

from __future__ import annotations

import recongen  # noqa: F401  (first: pins OpenBLAS's kernels before numpy loads)

# isort: split

import time

import numpy as np
import torch

from recongen.meshes.repair import load_mesh_file, repair_mesh
from recongen.meshes.scene import MeshScene
from recongen.meshes.sources import discover_builtin
from recontrain.evaluation.mise import dense_grid, mise
from recontrain.evaluation.reconstruct import PointSDFField
from recontrain.models.pointsdf import PointSDF


class MeshSDF:
    """Exact signed distance to a mesh (negative inside), counting its queries."""

    def __init__(self, vertices: np.ndarray, faces: np.ndarray):
        self.scene, self.queries = MeshScene(vertices, faces), 0

    def __call__(self, points: np.ndarray) -> np.ndarray:
        self.queries += len(points)
        return self.scene.distance(points) * np.where(self.scene.inside(points), -1.0, 1.0)


def main() -> None:
    source = discover_builtin("random_urdfs")[0]
    mesh = repair_mesh(load_mesh_file(source.mesh_file))
    v = mesh.vertices - (mesh.bounds[0] + mesh.bounds[1]) / 2
    v /= (mesh.bounds[1] - mesh.bounds[0]).max()
    print(f"mesh {source.mesh_id}: {len(mesh.faces)} faces, scaled into the unit box")
    torch.manual_seed(0)
    cloud = np.random.default_rng(0).uniform(-0.5, 0.5, (1000, 3))
    q = np.random.default_rng(1).uniform(-0.6, 0.6, (65_536, 3))
    rates = {}
    for local in (0, 16):  # the authors' decoder, and the quickstart's with 16 local neighbours
        field = PointSDFField(PointSDF(local_neighbours=local).eval(), cloud, torch.device("cpu"))
        field(q)  # warm-up
        start = time.perf_counter()
        field(q)
        rates[local] = len(q) / (time.perf_counter() - start)
    rate = rates[0]
    print(f"PointSDF decoder on this CPU: {rate:,.0f} queries/s; with 16 local neighbours {rates[16]:,.0f}")
    print(f"{'grid':>6} {'dense queries':>14} {'MISE queries':>13} {'share':>7} {'MISE s (mesh)':>14} "
          f"{'dense s (mesh)':>15} {'PointSDF MISE s':>16} {'PointSDF dense s':>17}")  # fmt: skip
    for res in (128, 256, 512):
        sdf = MeshSDF(v, mesh.faces)
        t0 = time.perf_counter()
        out = mise(sdf, res)
        t_mise = time.perf_counter() - t0
        dense = (res + 1) ** 3
        if res <= 128:
            t0 = time.perf_counter()
            dense_grid(MeshSDF(v, mesh.faces), res)
            t_dense = f"{time.perf_counter() - t0:15.1f}"
        else:
            t_dense = f"{t_mise * dense / out.queries:14.0f}*"
        share = out.queries / dense
        print(f"{res:>5}^3 {dense:>14,} {out.queries:>13,} {share:>7.2%} {t_mise:>14.1f} {t_dense} "
              f"{out.queries / rate:>16.1f} {dense / rate:>16.0f}*")  # fmt: skip
        if res == 512:
            print(f"  MISE share of the dense queries at 512^3: {share:.2%} (target <= 5%): "
                  f"{'PASS' if share <= 0.05 else 'FAIL'}")  # fmt: skip
    print("* estimated: the measured rate times the dense count")


if __name__ == "__main__":
    main()
