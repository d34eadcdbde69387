"""SDF labels and occupancy against the analytic sphere, in the object frame."""

from __future__ import annotations

import numpy as np
import pytest

from recongen.views.labels import _surface_voxels
from tests.recongen.views.conftest import SMALL


def test_sdf_labels_match_the_analytic_sphere_in_the_object_frame(sphere_views) -> None:
    _, cols, to_object = sphere_views
    centre = to_object[:, :3, 3]  # the canonical origin (the sphere's centre) in each object frame
    radius = 0.5 * np.cbrt(np.linalg.det(to_object[:, :3, :3]))
    truth = np.linalg.norm(cols["sdf_points"] - centre[:, None], axis=-1) - radius[:, None]
    # icosphere(4) faceting: 0.5 * (1 - cos(edge/2)) of the canonical radius, scaled per view
    assert np.abs(cols["sdf"] - truth).max() < 2e-3 * radius.max()
    third = SMALL.sdf_points // 3
    # the near-surface thirds have the configured variances (0.0025, 0.00025: sigma 0.05, 0.0158)
    assert np.std(truth[:, :third]) == pytest.approx(0.05, rel=0.1)
    assert np.std(truth[:, third : 2 * third]) == pytest.approx(np.sqrt(0.00025), rel=0.1)
    uniform = cols["sdf_points"][:, 2 * third :]
    assert SMALL.volume.contains(uniform).all()
    np.testing.assert_allclose(uniform.reshape(-1, 3).min(0), SMALL.volume.lo, atol=0.05)  # fills it
    np.testing.assert_allclose(uniform.reshape(-1, 3).max(0), SMALL.volume.hi, atol=0.05)


def test_the_volume_holds_the_unseen_back_of_the_sphere(sphere_views) -> None:
    to_object = sphere_views[2]
    centre = to_object[:, :3, 3]
    radius = 0.5 * np.cbrt(np.linalg.det(to_object[:, :3, :3]))
    back = centre + radius[:, None] * np.array([0.0, 0.0, 1.0])  # the far pole, away from the camera
    assert (back[:, 2] > 0.6).all()  # a cube of +-0.6 around the cloud would cut it off
    assert SMALL.volume.contains(back).all() and SMALL.volume.contains(centre - radius[:, None]).all()


def test_occupancy_matches_the_inside_of_the_sphere(sphere_views) -> None:
    _, cols, to_object = sphere_views
    n = 32
    occ = np.unpackbits(cols["occupancy"], axis=1).reshape(-1, n, n, n).astype(bool)
    centres = (np.stack(np.meshgrid(*[np.arange(n)] * 3, indexing="ij"), -1) + 0.5) / n - 0.5
    centre = to_object[:, :3, 3]
    radius = 0.5 * np.cbrt(np.linalg.det(to_object[:, :3, :3]))
    dist = np.linalg.norm(centres[None] - centre[:, None, None, None], axis=-1) - radius[:, None, None, None]
    clear = np.abs(dist) > 1.0 / n  # a voxel away from the surface
    assert np.array_equal(occ[clear], (dist < 0)[clear])
    assert occ[np.abs(dist) < 0.25 / n].mean() > 0.9  # voxels the surface passes through are filled


def test_surface_voxels_are_the_voxels_of_the_samples_on_the_grid() -> None:
    n = 8
    rng = np.random.default_rng(3)
    surface = rng.uniform(-1.0, 1.0, (3, 500))
    linear, offset = np.diag([6.0, 5.0, 7.0]), np.array([4.0, 4.0, 3.5])  # a part of the samples falls off
    cell = np.floor(linear @ surface + offset[:, None])
    on = ((cell >= 0) & (cell < n)).all(0)
    assert 0 < on.sum() < on.size
    expected = np.zeros((n, n, n), dtype=bool)
    expected[tuple(cell[:, on].astype(int))] = True
    assert np.array_equal(_surface_voxels(linear, offset, surface, n), expected)
    huge = _surface_voxels(linear * 1e9, offset, surface, n)  # a view of a few pixels: a huge scale
    assert huge.sum() <= 1  # only a sample within 1e-9 of the centre plane could land on the grid
