"""Mesh extraction from a learned SDF by multiresolution iso-surface extraction (MISE, Occupancy Networks):
evaluate a 32^3 grid, then, level by level, evaluate the finer grid only inside the cells whose corners
straddle zero (and their neighbours); everywhere else the finer values are interpolated from the coarser
ones. Marching cubes (scikit-image) on the final grid; vertices mapped back to the object frame. The grid
spans the reconstruction volume (`recongen.volume`), where the views stage put the uniform SDF labels.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F
import trimesh
from scipy import ndimage
from skimage import measure

from recongen.volume import DEFAULT_VOLUME, Volume

SdfFn = Callable[[np.ndarray], np.ndarray]
"""[M, 3] object-frame points -> [M] signed distances (negative inside)."""


@dataclass
class Extraction:
    mesh: trimesh.Trimesh | None
    """None when the level set is empty."""
    queries: int
    """Points at which the SDF was evaluated."""
    resolution: int


def _corner_sign_change(values: np.ndarray, level: float) -> np.ndarray:
    """[R, R, R] cells of an [R+1]^3 grid whose 8 corners are not all on one side of the level."""
    inside = values < level
    lo = np.ones(tuple(s - 1 for s in values.shape), dtype=bool)
    hi = np.zeros_like(lo)
    for dx in (0, 1):
        for dy in (0, 1):
            for dz in (0, 1):
                c = inside[dx : dx + lo.shape[0], dy : dy + lo.shape[1], dz : dz + lo.shape[2]]
                lo &= c
                hi |= c
    return hi & ~lo


def _grid_points(index: np.ndarray, resolution: int, volume: Volume) -> np.ndarray:
    return index * (2 * volume.half / resolution) + volume.lo


def mise(
    sdf: SdfFn,
    resolution: int = 128,
    start: int = 32,
    level: float = 0.0,
    volume: Volume = DEFAULT_VOLUME,
    dilate: int = 1,
) -> Extraction:
    """Extract the level set of `sdf` in the volume at `resolution` cells a side (start * 2^k)."""
    if resolution < start or resolution % start or (resolution // start) & (resolution // start - 1):
        raise ValueError(f"MISE resolution {resolution} must be {start} times a power of two")
    r = start
    axis = np.arange(r + 1)
    index = np.stack(np.meshgrid(axis, axis, axis, indexing="ij"), -1).reshape(-1, 3)
    values = sdf(_grid_points(index, r, volume)).reshape(r + 1, r + 1, r + 1).astype(np.float32)
    queries = len(index)
    while r < resolution:
        active = _corner_sign_change(values, level)
        if dilate:
            active = ndimage.binary_dilation(active, iterations=dilate)  # a thin feature between corners
        # finer grid: trilinear from the coarse one, then the points in active cells evaluated exactly
        fine = F.interpolate(
            torch.from_numpy(values)[None, None], size=(2 * r + 1,) * 3, mode="trilinear", align_corners=True
        )[0, 0].numpy()
        mark = np.zeros(fine.shape, dtype=bool)
        cells = np.argwhere(active)
        for dx in range(3):
            for dy in range(3):
                for dz in range(3):
                    mark[2 * cells[:, 0] + dx, 2 * cells[:, 1] + dy, 2 * cells[:, 2] + dz] = True
        # corners of the coarse grid are known already
        mark[::2, ::2, ::2] = False
        todo = np.argwhere(mark)
        if len(todo):
            fine[tuple(todo.T)] = sdf(_grid_points(todo, 2 * r, volume))
        queries += len(todo)
        values, r = fine, 2 * r
    return Extraction(marching_cubes(values, level, volume), queries, resolution)


def marching_cubes(values: np.ndarray, level: float, volume: Volume) -> trimesh.Trimesh | None:
    """Triangles of the level set of an [R+1]^3 grid spanning the volume (outward normals), or None."""
    if not (values.min() < level < values.max()):
        return None
    padded = np.pad(values, 1, mode="constant", constant_values=max(values.max(), level + 1e-3))
    verts, faces, _, _ = measure.marching_cubes(padded, level)  # padding closes a surface cut by the box
    r = values.shape[0] - 1
    verts = (verts - 1) * (2 * volume.half / r) + volume.lo
    return _clean(verts, faces)


def dense_grid(
    sdf: SdfFn, resolution: int, volume: Volume = DEFAULT_VOLUME, chunk: int = 1 << 20
) -> Extraction:
    """The baseline: every point of the (R+1)^3 grid evaluated."""
    grid = sample_grid(sdf, resolution, volume, chunk)
    return Extraction(marching_cubes(grid, 0.0, volume), grid.size, resolution)


def sample_grid(
    sdf: SdfFn, resolution: int, volume: Volume = DEFAULT_VOLUME, chunk: int = 1 << 20
) -> np.ndarray:
    """[R+1]^3 values of the SDF on the lattice spanning the volume (corners included)."""
    values = np.empty((resolution + 1) ** 3, dtype=np.float32)
    for start in range(0, len(values), chunk):  # the grid's points made chunk by chunk, never all at once
        i = np.arange(start, min(start + chunk, len(values)))
        ijk = np.stack(np.unravel_index(i, (resolution + 1,) * 3), -1)
        values[i] = sdf(_grid_points(ijk, resolution, volume))
    return values.reshape((resolution + 1,) * 3)


def occupancy_mesh(occupancy: np.ndarray, box: float = 0.5) -> trimesh.Trimesh | None:
    """Marching cubes of a voxel occupancy probability grid [G, G, G] whose cells tile [-box, box]^3
    (VoxelCNN's 32^3), at 0.5; the cell centres are the sample points."""
    g = occupancy.shape[0]
    padded = np.pad(occupancy.astype(np.float32), 1)
    if not (padded.min() < 0.5 < padded.max()):
        return None
    verts, faces, _, _ = measure.marching_cubes(padded, 0.5)
    verts = (verts - 1 + 0.5) * (2 * box / g) - box
    return _clean(verts, faces[:, ::-1])  # values fall outwards here, so the winding flips


def _clean(verts: np.ndarray, faces: np.ndarray) -> trimesh.Trimesh | None:
    """A marching-cubes mesh without the zero-area triangles it makes where the level set passes through a
    grid point (they leave the mesh non-manifold), vertices merged; None when nothing is left."""
    mesh = trimesh.Trimesh(verts, faces, process=True)
    mesh.update_faces(mesh.nondegenerate_faces())
    mesh.remove_unreferenced_vertices()
    mesh.merge_vertices()
    return mesh if len(mesh.faces) else None
