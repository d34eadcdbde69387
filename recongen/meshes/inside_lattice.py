"""Inside flags on a lattice over a mesh's box, with generalised winding numbers evaluated exactly only near
the surface, and the signs of points near a lattice point taken from it (docs/reference.md#inside-lattice).

- Off the surface the winding number is constant on each connected region that no surface crosses (an
  integer on a closed mesh), so a check of a few points settles a whole region of lattice points. The points
  of the cells the surface samples fall in, and every point of a region whose checks disagree (a leak through
  an open mesh's hole), are evaluated one by one.
- A point whose distance to the surface exceeds its distance to the nearest lattice point has that point's
  flag: no surface lies between them. Only lattice points whose winding number is an integer lend their flag.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
import trimesh
from scipy import ndimage

from recongen.meshes.scene import MeshScene

# Surface samples per lattice spacing squared: a cell the surface crosses over a spacing-wide disc goes
# unsampled with probability e^-19, and a missed cell can only join two regions, which their checks catch.
SAMPLES_PER_CELL_FACE = 6
REGION_CHECKS = 32  # points a region is checked at before its flag is taken for all of it
INTEGER_TOLERANCE = 0.05  # how close to an integer every check must be: a leaking region is not


@dataclass
class InsideLattice:
    inside: np.ndarray
    """[a, b, c] float32, 1 at lattice points inside the mesh."""
    trusted: np.ndarray
    """[a, b, c] bool: the winding number there is an integer, so the flag holds up to the surface."""
    origin: np.ndarray
    spacing: np.ndarray

    def to_lattice(self, transform: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(A, b) with A @ x + b the lattice coordinates of a point x that `transform` [4, 4] takes to the
        mesh's frame."""
        return transform[:3, :3] / self.spacing[:, None], (transform[:3, 3] - self.origin) / self.spacing

    @cached_property
    def cells(self) -> np.ndarray:
        """[a-1, b-1, c-1] int8: 0 or 1 where a cell's 8 corners all hold that flag, 2 where they differ."""
        a, b, c = (n - 1 for n in self.inside.shape)
        corners = [
            self.inside[x : x + a, y : y + b, z : z + c] for x in (0, 1) for y in (0, 1) for z in (0, 1)
        ]
        total = np.sum(corners, axis=0)
        return np.where(total == 0, 0, np.where(total == 8, 1, 2)).astype(np.int8)

    def interpolated(self, coords: np.ndarray) -> np.ndarray:
        """Inside by the trilinear flag above 1/2 at lattice coordinates [3, N] inside the lattice. A cell
        whose corners agree gives their flag without interpolating."""
        i = coords.astype(np.int64)  # the floor: coordinates inside the lattice are not negative
        _, b, c = self.cells.shape
        code = self.cells.ravel()[(i[0] * b + i[1]) * c + i[2]]
        out = code == 1
        mixed = code == 2
        out[mixed] = ndimage.map_coordinates(self.inside, coords[:, mixed], order=1) > 0.5
        return out

    def inside_near(self, points: np.ndarray, distance: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(known, inside) for points [N, 3] whose distance to the surface is `distance` [N]: known where the
        nearest lattice point is trusted and closer than the surface, so no surface lies between the two."""
        index = np.rint((points - self.origin) / self.spacing).astype(np.int64)
        ok = ((index >= 0) & (index < np.asarray(self.inside.shape))).all(-1)
        i = index[ok]
        offset = points[ok] - (self.origin + i * self.spacing)
        offset *= offset
        gap = np.sqrt(offset[:, 0] + offset[:, 1] + offset[:, 2])  # np.linalg.norm's sum, in its order
        _, b, c = self.inside.shape
        flat = (i[:, 0] * b + i[:, 1]) * c + i[:, 2]
        known = np.zeros(len(points), dtype=bool)
        inside = np.zeros(len(points), dtype=bool)
        known[ok] = self.trusted.ravel()[flat] & (gap < distance[ok])
        inside[ok] = self.inside.ravel()[flat] > 0.5
        return known, inside & known


def inside_lattice(scene: MeshScene, res: int) -> InsideLattice:
    """The flags on a lattice of cubic cells over the mesh's box, `res` points along its longest side and
    padded by 2 spacings on every side."""
    lo, hi = scene.vertices.min(0), scene.vertices.max(0)
    step = max(float((hi - lo).max()), 1e-9) / (res - 5)
    shape = tuple(int(n) for n in np.ceil((hi - lo) / step - 1e-9).astype(int) + 5)
    spacing = np.full(3, step)
    origin = (lo + hi) / 2 - step * (np.asarray(shape) - 1) / 2  # centred: 2+ spacings of padding
    axes = [origin[k] + step * np.arange(shape[k]) for k in range(3)]
    lattice = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)

    samples = _surface_samples(scene, SAMPLES_PER_CELL_FACE / step**2)
    cells = np.clip(np.floor((samples - origin) / step).astype(np.int64), 0, np.asarray(shape) - 2)
    crossed = np.zeros(tuple(n - 1 for n in shape), dtype=bool)
    crossed[cells[:, 0], cells[:, 1], cells[:, 2]] = True
    band = _corners_of(crossed)  # lattice points of any cell the surface passes through

    winding = np.zeros(len(lattice))
    flat_band = band.ravel()
    winding[flat_band] = scene.winding_number(lattice[flat_band])
    regions, count = ndimage.label(~band)  # 6-connected: two regions touch through a face, not a corner
    flat = regions.ravel()
    if count:
        picks = _spread_per_region(flat, REGION_CHECKS)
        w, label = scene.winding_number(lattice[picks]), flat[picks]
        ids = np.arange(1, count + 1)
        rounded = np.rint(w)
        far = (np.abs(w - rounded) >= INTEGER_TOLERANCE).astype(np.int8)
        one_integer = (ndimage.maximum(far, label, ids) == 0) & (
            ndimage.minimum(rounded, label, ids) == ndimage.maximum(rounded, label, ids)
        )
        value = np.concatenate(
            [[np.nan], np.where(one_integer, ndimage.minimum(rounded, label, ids), np.nan)]
        )
        winding[flat > 0] = value[flat[flat > 0]]
        rest = np.isnan(winding)  # a region that leaks (an open mesh's hole): every point by itself
        if rest.any():
            winding[rest] = scene.winding_number(lattice[rest])
    inside = (np.abs(winding) > 0.5).reshape(shape).astype(np.float32)  # |w|: inside-out meshes too
    trusted = (np.abs(winding - np.rint(winding)) < INTEGER_TOLERANCE).reshape(shape)
    return InsideLattice(inside, trusted, origin, spacing)


def _surface_samples(scene: MeshScene, per_area: float) -> np.ndarray:
    """About `per_area` points a unit area, uniform on the surface (a fixed seed: the lattice is the mesh's),
    and every vertex, so that no face goes without one."""
    mesh = trimesh.Trimesh(scene.vertices, scene.faces, process=False)
    count = int(min(2_000_000, max(1, mesh.area * per_area)))
    points, _ = trimesh.sample.sample_surface(mesh, count, seed=0)
    return np.concatenate([points, scene.vertices])


def _corners_of(cells: np.ndarray) -> np.ndarray:
    """[a+1, b+1, c+1] points that are a corner of any flagged cell of [a, b, c]."""
    a, b, c = cells.shape
    out = np.zeros((a + 1, b + 1, c + 1), dtype=bool)
    for dx in (0, 1):
        for dy in (0, 1):
            for dz in (0, 1):
                out[dx : dx + a, dy : dy + b, dz : dz + c] |= cells
    return out


def _spread_per_region(labels: np.ndarray, k: int) -> np.ndarray:
    """Indices of up to k points of each region > 0, spread over the region (every stride-th in C order)."""
    idx = np.nonzero(labels)[0]
    order = np.argsort(labels[idx], kind="stable")
    idx, lab = idx[order], labels[idx[order]]
    start = np.searchsorted(lab, lab, side="left")
    size = np.bincount(lab)[lab]
    rank = np.arange(len(idx)) - start
    stride = np.maximum(size // k, 1)
    keep = (rank % stride == 0) & (rank // stride < k)
    return idx[keep]
