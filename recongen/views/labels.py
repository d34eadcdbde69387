"""The labels of a view: SDF query points on and around the true surface with their signed distances, and the
true mesh's 32^3 occupancy in the view's object frame (docs/reference.md#sdf-labels)."""

from __future__ import annotations

import numpy as np
import trimesh

from recongen.meshes.inside_lattice import InsideLattice
from recongen.meshes.scene import MeshScene
from recongen.views.clouds import apply_transforms
from recongen.views.settings import OCCUPANCY_RES, ViewSettings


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


def label_sdf(
    scene: MeshScene, queries: np.ndarray, to_object: np.ndarray, lattice: InsideLattice
) -> np.ndarray:
    """Signed distances in object-frame units: queried in the canonical frame, times each view's scale. A
    point takes the sign of its nearest lattice point when the surface is farther than that point, else
    its own winding number's."""
    canonical = apply_transforms(np.linalg.inv(to_object), queries).reshape(-1, 3)
    factor = np.cbrt(np.linalg.det(to_object[:, :3, :3]))  # the similarity's scale
    d = scene.distance(canonical)
    inside = np.zeros(len(canonical), dtype=bool)
    box = np.nonzero(scene.in_box(canonical))[0]  # outside the mesh's box is outside the mesh
    known, near = lattice.inside_near(canonical[box], d[box])
    inside[box[known]] = near[known]
    unknown = box[~known]
    inside[unknown] = scene.inside_of_box_points(canonical[unknown])
    return np.where(inside, -d, d).reshape(queries.shape[:-1]) * factor[:, None]


def occupancy_grids(
    scene: MeshScene,
    tm: trimesh.Trimesh,
    to_object: np.ndarray,
    lattice: InsideLattice,
    rng: np.random.Generator,
) -> np.ndarray:
    """[V, 4096] bit-packed 32^3 occupancy of the true mesh in each view's object frame.

    A voxel is occupied when its centre is inside (trilinear from the mesh's inside lattice) or the surface
    passes through it, like a filled voxelisation of the mesh.
    """
    n = OCCUPANCY_RES
    grid = np.stack(np.meshgrid(*[np.arange(n)] * 3, indexing="ij"), 0)  # [3, n, n, n] voxel indices
    centres = (grid + 0.5) / n - 0.5
    factor = np.cbrt(np.linalg.det(to_object[:, :3, :3]))
    voxel = 1.0 / (n * float(factor.max()))  # the finest voxel, in canonical units
    count = int(min(40_000, max(1_000, 2 * tm.area / voxel**2)))  # about two surface samples per voxel face
    surface, _ = trimesh.sample.sample_surface(tm, count, seed=int(rng.integers(2**31)))
    surface = np.ascontiguousarray(surface.T)  # [3, S]
    from_object = np.linalg.inv(to_object)
    lo, hi = scene.vertices.min(0), scene.vertices.max(0)
    box = [((bound - lattice.origin) / lattice.spacing)[:, None] for bound in (lo, hi)]
    corners = np.stack(np.meshgrid(*zip(lo, hi, strict=True), indexing="ij"), -1).reshape(-1, 3).T  # [3, 8]
    packed = np.zeros((len(to_object), n**3 // 8), np.uint8)
    # One view at a time, with each transform folded into one 3x3 product: the arrays stay in cache. Only
    # the voxels within the box's bounds in the view are tested for inside.
    for v in range(len(to_object)):
        seen = (to_object[v, :3, :3] @ corners + to_object[v, :3, 3, None] + 0.5) * n
        first = np.floor(np.clip(seen.min(1), 0, n)).astype(int)  # clipped before the cast
        last = np.ceil(np.clip(seen.max(1), 0, n)).astype(int)
        block = tuple(slice(f, e) for f, e in zip(first, last, strict=True))
        a, b = lattice.to_lattice(from_object[v])
        coords = a @ centres[(slice(None), *block)].reshape(3, -1) + b[:, None]
        in_box = ((coords >= box[0]) & (coords <= box[1])).all(0)  # outside the box is outside the mesh
        inside = _surface_voxels(n * to_object[v, :3, :3], n * (to_object[v, :3, 3] + 0.5), surface, n)
        inside[block] |= _scatter(in_box, lattice.interpolated(coords[:, in_box])).reshape(last - first)
        packed[v] = np.packbits(inside)
    return packed


def _surface_voxels(linear: np.ndarray, offset: np.ndarray, surface: np.ndarray, n: int) -> np.ndarray:
    """[n, n, n] bool: the voxels that any surface sample [3, S] falls in, its voxel coordinates being
    floor(linear @ x + offset). Samples off the grid land in a one-voxel border, cut off at the end, which
    costs less than masking them out. The coordinates are finite: a view's scale is at most 1e9
    (frame_cloud's floor on the cloud's extent)."""
    cell = linear @ surface
    cell += offset[:, None]
    np.floor(cell, out=cell)
    np.clip(cell, -1, n, out=cell)
    cell += 1
    m = n + 2
    flat = ((cell[0] * m + cell[1]) * m + cell[2]).astype(np.intp)  # integers below 2^53: exact
    hit = np.zeros(m**3, dtype=bool)
    hit[flat] = True
    return hit.reshape(m, m, m)[1:-1, 1:-1, 1:-1].copy()


def _scatter(mask: np.ndarray, values: np.ndarray) -> np.ndarray:
    """A boolean array shaped like `mask`, holding `values` where it is set."""
    out = np.zeros(mask.shape, dtype=bool)
    out[mask] = values
    return out
