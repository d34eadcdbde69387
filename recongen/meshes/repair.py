"""Loading, repairing and validating one mesh, and putting it in the canonical frame.

Canonical frame: the mesh in metres, centred on its bounding-box centre, divided by its longest side (so the
longest side is 1); `scale` is that side in metres, so physical = canonical * scale.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh

# trimesh logs every unparsable line of a bad file; the reason is recorded in the catalog instead.
logging.getLogger("trimesh").setLevel(logging.ERROR)

# A mesh flatter than this fraction of its longest side has no inside to grasp or label.
MIN_RELATIVE_EXTENT = 1e-4


class UnusableMesh(ValueError):
    """A mesh that cannot enter the catalog; the message is the reason recorded for it."""


@dataclass(frozen=True)
class CanonicalMesh:
    vertices: np.ndarray
    """float32 [V, 3], canonical frame."""
    faces: np.ndarray
    """int32 [F, 3]."""
    scale: float
    """Metres per canonical unit (the longest bounding-box side in metres)."""
    file_to_canonical: np.ndarray
    """float64 [4, 4]: mesh file coordinates to the canonical frame."""
    extents: np.ndarray
    """Bounding-box size in metres."""
    volume: float
    """m^3: exact when watertight, else the convex hull's (see volume_from_hull)."""
    volume_from_hull: bool
    area: float
    """m^2."""
    watertight: bool
    winding_consistent: bool


def load_mesh_file(path: Path | str) -> trimesh.Trimesh:
    """Read any supported file as one triangle mesh (scenes are concatenated), without processing it."""
    path = Path(path)
    if not path.is_file():
        raise UnusableMesh(f"unreadable: {path} does not exist")
    if path.stat().st_size == 0:
        raise UnusableMesh("unreadable: empty file")
    try:
        mesh = trimesh.load(path, force="mesh", process=False, skip_materials=True)
    except Exception as err:  # trimesh raises many types for malformed files
        raise UnusableMesh(f"unreadable: {type(err).__name__}: {err}".splitlines()[0]) from None
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise UnusableMesh("empty: no triangles in the file")
    return mesh


def repair_mesh(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    """Merge duplicate vertices, drop degenerate and duplicate faces and unreferenced vertices."""
    vertices = np.asarray(mesh.vertices, dtype=np.float64)
    bad = ~np.isfinite(vertices).all(axis=1)
    if bad.any():
        raise UnusableMesh(f"non-finite vertex coordinates ({int(bad.sum())} of {len(vertices)} vertices)")
    mesh = trimesh.Trimesh(vertices=vertices, faces=np.asarray(mesh.faces), process=False)
    mesh.merge_vertices()
    mesh.update_faces(mesh.nondegenerate_faces())
    mesh.update_faces(mesh.unique_faces())
    mesh.remove_unreferenced_vertices()
    if len(mesh.faces) == 0:
        raise UnusableMesh("empty: every triangle is degenerate")
    trimesh.repair.fix_winding(mesh)  # consistent face order, so winding numbers do not cancel
    if mesh.is_watertight:
        trimesh.repair.fix_inversion(mesh)  # outward normals, positive volume
    return mesh


def canonicalize(mesh_file: Path | str, file_to_physical: np.ndarray, max_faces: int) -> CanonicalMesh:
    """Load, repair, check and normalise one mesh; raises UnusableMesh with the reason."""
    mesh = repair_mesh(load_mesh_file(mesh_file))
    if len(mesh.faces) > max_faces:
        raise UnusableMesh(f"too large: {len(mesh.faces)} faces exceeds meshes.max_faces={max_faces}")
    mesh.apply_transform(np.asarray(file_to_physical, dtype=np.float64))
    if not mesh.area > 0:
        raise UnusableMesh("zero surface area")
    lo, hi = mesh.bounds
    extents = hi - lo
    longest = float(extents.max())
    if extents.min() < MIN_RELATIVE_EXTENT * longest:
        raise UnusableMesh(f"flat: extents {np.round(extents, 6).tolist()} m have no thickness")
    watertight = bool(mesh.is_watertight)
    volume = abs(float(mesh.volume)) if watertight else float(mesh.convex_hull.volume)
    center = (lo + hi) / 2.0
    to_canonical = np.eye(4)
    to_canonical[:3, :3] /= longest
    to_canonical[:3, 3] = -center / longest
    return CanonicalMesh(
        vertices=((mesh.vertices - center) / longest).astype(np.float32),
        faces=np.asarray(mesh.faces, dtype=np.int32),
        scale=longest,
        file_to_canonical=to_canonical @ np.asarray(file_to_physical, dtype=np.float64),
        extents=extents.astype(np.float32),
        volume=volume,
        volume_from_hull=not watertight,
        area=float(mesh.area),
        watertight=watertight,
        winding_consistent=bool(mesh.is_winding_consistent),
    )


def surface_samples(mesh: CanonicalMesh, count: int, seed: int) -> np.ndarray:
    """`count` area-weighted surface points, reproducible from `seed`."""
    tm = trimesh.Trimesh(mesh.vertices, mesh.faces, process=False)
    points, _ = trimesh.sample.sample_surface(tm, count, seed=seed)
    return np.asarray(points, dtype=np.float32)
