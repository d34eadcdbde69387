"""The labels of a view: SDF query points on and around the true surface with their signed distances, and the
true mesh's 32^3 occupancy in the view's object frame (docs/reference.md#sdf-labels)."""

from __future__ import annotations

import numpy as np
import trimesh
from scipy.ndimage import map_coordinates

from recongen.meshes.scene import MeshScene
from recongen.views.clouds import apply_transforms
from recongen.views.settings import OCCUPANCY_RES, VIEW_CHUNK, ViewSettings


def sample_sdf_queries(
    tm: trimesh.Trimesh, to_object: np.ndarray, s: ViewSettings, rng: np.random.Generator
) -> np.ndarray:
    """[V, Q, 3] object-frame queries: surface samples + N(0, var_k) noise, then uniform in the volume."""
    v = len(to_object)
    bounds = np.rint(np.cumsum(s.sdf_near_fractions) * s.sdf_points).astype(int)  # never more than Q
    counts = np.diff(bounds, prepend=0).tolist()
    n_near = int(bounds[-1]) if len(bounds) else 0
    surface, _ = trimesh.sample.sample_surface(tm, v * n_near, seed=int(rng.integers(2**31)))
    surface = apply_transforms(to_object, surface.reshape(v, n_near, 3))
    sigma = np.concatenate(
        [np.full(c, np.sqrt(var)) for c, var in zip(counts, s.sdf_near_variances, strict=True)]
    )
    near = surface + rng.normal(0.0, 1.0, surface.shape) * sigma[None, :, None]
    uniform = s.volume.uniform(rng, (v, s.sdf_points - n_near))
    return np.concatenate([near, uniform], axis=1)


def label_sdf(scene: MeshScene, queries: np.ndarray, to_object: np.ndarray) -> np.ndarray:
    """Signed distances in object-frame units: queried in the canonical frame, times each view's scale."""
    canonical = apply_transforms(np.linalg.inv(to_object), queries)
    factor = np.cbrt(np.linalg.det(to_object[:, :3, :3]))  # the similarity's scale
    return scene.signed_distance(canonical) * factor[:, None]


def _winding_grid(scene: MeshScene, res: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Winding numbers on a res^3 lattice over the mesh's padded bounding box: (grid, origin, spacing)."""
    lo, hi = scene.vertices.min(0), scene.vertices.max(0)
    spacing = (hi - lo) / (res - 5)
    origin = lo - 2 * spacing
    axes = [origin[k] + spacing[k] * np.arange(res) for k in range(3)]
    lattice = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1)
    return scene.inside(lattice).astype(np.float32), origin, spacing


def occupancy_grids(
    scene: MeshScene, tm: trimesh.Trimesh, to_object: np.ndarray, winding_res: int, rng: np.random.Generator
) -> np.ndarray:
    """[V, 4096] bit-packed 32^3 occupancy of the true mesh in each view's object frame.

    A voxel is occupied when its centre is inside (winding number, trilinear from a per-mesh lattice) or the
    surface passes through it, like a filled voxelisation of the mesh.
    """
    grid, origin, spacing = _winding_grid(scene, winding_res)
    lo, hi = scene.vertices.min(0), scene.vertices.max(0)
    n = OCCUPANCY_RES
    centres = (np.stack(np.meshgrid(*[np.arange(n)] * 3, indexing="ij"), -1).reshape(-1, 3) + 0.5) / n - 0.5
    factor = np.cbrt(np.linalg.det(to_object[:, :3, :3]))
    voxel = 1.0 / (n * float(factor.max()))  # the finest voxel, in canonical units
    count = int(min(40_000, max(1_000, 2 * tm.area / voxel**2)))  # about two surface samples per voxel face
    surface, _ = trimesh.sample.sample_surface(tm, count, seed=int(rng.integers(2**31)))
    from_object = np.linalg.inv(to_object)
    packed = np.zeros((len(to_object), n**3 // 8), np.uint8)
    for a in range(0, len(to_object), VIEW_CHUNK):
        sl = slice(a, a + VIEW_CHUNK)
        canonical = apply_transforms(from_object[sl], centres)
        in_box = ((canonical >= lo) & (canonical <= hi)).all(-1)  # outside the box is outside the mesh
        inside = np.zeros(in_box.shape, dtype=bool)
        coords = ((canonical[in_box] - origin) / spacing).T
        inside[in_box] = map_coordinates(grid, coords, order=1, cval=0.0) > 0.5
        idx = np.floor((apply_transforms(to_object[sl], surface) + 0.5) * n).astype(np.int64)
        ok = ((idx >= 0) & (idx < n)).all(-1)
        inside[np.nonzero(ok)[0], idx[ok] @ np.array([n * n, n, 1])] = True
        packed[sl] = np.packbits(inside, axis=1)
    return packed
