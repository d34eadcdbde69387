"""MISE on an analytic SDF: the surface is recovered with a fraction of a dense grid's queries."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from recongen.volume import DEFAULT_VOLUME
from recontrain.evaluation.metrics import surface_metrics
from recontrain.evaluation.mise import dense_grid, mise, occupancy_mesh


class CountingSphere:
    def __init__(self, radius: float):
        self.radius, self.calls = radius, 0

    def __call__(self, points: np.ndarray) -> np.ndarray:
        self.calls += len(points)
        return np.linalg.norm(points, axis=1) - self.radius


def test_mise_recovers_a_sphere_with_under_a_tenth_of_the_dense_queries() -> None:
    sdf = CountingSphere(0.3)
    out = mise(sdf, resolution=128)
    assert out.queries == sdf.calls and out.mesh is not None
    assert sdf.calls <= 0.10 * 129**3
    truth = trimesh.creation.icosphere(5, radius=0.3)
    acc, comp, normals = surface_metrics(out.mesh, truth)
    assert (acc + comp) / 2 < 0.01 * 0.3 and normals > 0.99
    assert out.mesh.is_watertight and out.mesh.volume == pytest.approx(4 / 3 * np.pi * 0.3**3, rel=0.02)


def test_mise_equals_the_dense_grid_near_the_surface() -> None:
    sdf = CountingSphere(0.25)
    a, b = mise(sdf, resolution=64), dense_grid(CountingSphere(0.25), 64)
    assert a.mesh is not None and b.mesh is not None
    assert np.allclose(np.sort(a.mesh.vertices, axis=0), np.sort(b.mesh.vertices, axis=0), atol=1e-5)
    assert b.queries == 65**3 and a.queries < b.queries


def test_empty_level_set_and_bad_resolution() -> None:
    assert mise(lambda p: np.ones(len(p)), resolution=64).mesh is None
    with pytest.raises(ValueError, match="power of two"):
        mise(CountingSphere(0.3), resolution=96)


def test_occupancy_mesh_of_a_voxel_ball() -> None:
    c = (np.arange(32) + 0.5) / 32 - 0.5
    x, y, z = np.meshgrid(c, c, c, indexing="ij")
    mesh = occupancy_mesh((x**2 + y**2 + z**2 < 0.3**2).astype(np.float32))
    assert mesh is not None and mesh.is_watertight
    assert mesh.volume == pytest.approx(4 / 3 * np.pi * 0.3**3, rel=0.1)


def test_a_coarser_start_finds_the_same_surface_in_fewer_queries() -> None:
    coarse, fine = CountingSphere(0.25), CountingSphere(0.25)
    a, b = mise(coarse, resolution=64, start=16), mise(fine, resolution=64, start=32)
    assert a.mesh is not None and b.mesh is not None and a.queries < 0.8 * b.queries
    assert np.allclose(np.sort(a.mesh.vertices, axis=0), np.sort(b.mesh.vertices, axis=0), atol=1e-6)
    # a slab thinner than the start's cells, through a 32^3 grid's plane between two of the 16^3 one's
    middle = DEFAULT_VOLUME.lo[2] + 2 * DEFAULT_VOLUME.half / 32 * 17
    slab = lambda p: np.abs(p[:, 2] - middle) - 0.02  # noqa: E731
    assert mise(slab, resolution=64, start=32).mesh is not None
    assert mise(slab, resolution=64, start=16).mesh is None
