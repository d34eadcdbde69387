"""The inside lattice against libigl's exact winding numbers: its flags, and the SDF signs taken from it."""

from __future__ import annotations

import igl
import numpy as np
import pytest
import trimesh

from recongen.meshes.inside_lattice import inside_lattice
from recongen.meshes.scene import MeshScene
from recongen.views.labels import label_sdf, sample_sdf_queries
from tests.recongen.views.conftest import SMALL


def _overlapping_parts() -> trimesh.Trimesh:
    """Two closed boxes that overlap, not merged: how most of pybullet's random_urdfs are made."""
    a = trimesh.creation.box((0.6, 0.3, 0.3))
    b = trimesh.creation.box((0.3, 0.6, 0.2))
    b.apply_translation((0.2, 0.15, 0.05))
    return trimesh.Trimesh(
        np.vstack([a.vertices, b.vertices]), np.vstack([a.faces, b.faces + 8]), process=False
    )


def _open_box() -> trimesh.Trimesh:
    """A box with one side missing: winding numbers leak through the hole."""
    box = trimesh.creation.box((0.5, 0.4, 0.3))
    top = box.triangles_center[:, 2] > 0.14
    return trimesh.Trimesh(box.vertices, box.faces[~top], process=False)


MESHES = {
    "torus": trimesh.creation.torus(0.3, 0.1, major_sections=24, minor_sections=12),
    "overlapping parts": _overlapping_parts(),
    "open box": _open_box(),
}


def _lattice_points(lattice) -> np.ndarray:  # type: ignore[no-untyped-def]
    axes = [lattice.origin[k] + lattice.spacing[k] * np.arange(n) for k, n in enumerate(lattice.inside.shape)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)


@pytest.mark.parametrize("name", list(MESHES))
def test_lattice_flags_are_the_exact_winding_flags(name: str) -> None:
    mesh = MESHES[name]
    scene = MeshScene(mesh.vertices, mesh.faces)
    lattice = inside_lattice(scene, 40)
    points = _lattice_points(lattice)
    exact = np.abs(igl.winding_number(scene.vertices, scene.faces, points)) > 0.5
    assert np.array_equal(lattice.inside.ravel() > 0.5, exact)
    assert 0.05 < exact.mean() < 0.9  # the lattice holds the mesh and room around it


@pytest.mark.parametrize("name", list(MESHES))
def test_sdf_signs_from_the_lattice_are_the_exact_signs(name: str) -> None:
    mesh = MESHES[name]
    scene = MeshScene(mesh.vertices, mesh.faces)
    rng = np.random.default_rng(3)
    rotations = trimesh.transformations.random_rotation_matrix  # one similarity per view, scale 1.3
    to_object = np.stack([rotations(rng.random(3)) for _ in range(6)])
    to_object[:, :3, :3] *= 1.3
    queries = sample_sdf_queries(mesh, to_object, SMALL, rng)
    canonical = (queries - to_object[:, None, :3, 3]) @ np.linalg.inv(to_object[:, :3, :3]).transpose(0, 2, 1)
    exact = scene.signed_distance(canonical) * 1.3
    lattice = inside_lattice(scene, 64)
    np.testing.assert_allclose(label_sdf(scene, queries, to_object, lattice), exact, rtol=1e-9, atol=1e-12)
    known, _ = lattice.inside_near(canonical.reshape(-1, 3), np.abs(exact).ravel() / 1.3)
    if name == "open box":  # the winding number is fractional all round a hole: each point by itself
        assert known.mean() < 0.05
    else:  # the lattice, not each point's winding number, signs many of them
        assert known.mean() > 0.2
