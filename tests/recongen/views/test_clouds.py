"""Clouds in their object frame, farthest-point sampling and views with few pixels."""

from __future__ import annotations

import dataclasses

import numpy as np
import trimesh

from recongen.views.labelling import label_views
from tests.recongen.views.conftest import SMALL


def test_cloud_sits_in_the_unit_box_with_its_frame(sphere_views) -> None:
    _, cols, _ = sphere_views
    assert cols["valid"].all() and (cols["cloud_pixels"] > 300).all()
    points = cols["points"]
    assert np.abs(points).max() <= 0.5 / 1.03 + 1e-9
    extent = points.max(1) - points.min(1)
    np.testing.assert_allclose(extent.max(1), 1 / 1.03, rtol=1e-9)  # longest side fills 1/1.03
    # object = (camera - center) * scale: the camera-frame cloud lies on the sphere at (0, 0, 1.5), r = 0.05
    camera_pts = points / cols["scale"][:, None, None] + cols["center"][:, None, :]
    r = np.linalg.norm(camera_pts - [0, 0, 1.5], axis=-1)
    assert np.abs(r - 0.05).mean() < 0.004  # Kinect noise of a few mm at 1.5 m
    np.testing.assert_allclose(cols["extent"], (camera_pts.max(1) - camera_pts.min(1)), atol=1e-9)


def test_farthest_point_sampling_and_tiny_views() -> None:
    box = trimesh.creation.box((1.0, 0.6, 0.4))
    fps = dataclasses.replace(SMALL, cloud_sampling="farthest", points=64)
    far, _, _ = label_views(box.vertices, box.faces, 0.1, fps, np.random.default_rng(0))
    rnd, _, _ = label_views(
        box.vertices,
        box.faces,
        0.1,
        dataclasses.replace(fps, cloud_sampling="random"),
        np.random.default_rng(0),
    )

    def spacing(cloud: np.ndarray) -> float:  # smallest distance between two points of a cloud
        d = np.linalg.norm(cloud[:, None] - cloud[None], axis=-1)
        return float(d[~np.eye(len(cloud), dtype=bool)].min())

    assert len(np.unique(far["points"][0], axis=0)) == 64  # no repeats when the cloud is larger
    assert (
        np.mean([spacing(f) > 2 * spacing(r) for f, r in zip(far["points"], rnd["points"], strict=True)])
        > 0.9
    )
    tiny = dataclasses.replace(SMALL, min_cloud_points=10**6)
    cols, _, _ = label_views(box.vertices, box.faces, 0.1, tiny, np.random.default_rng(0))
    assert not cols["valid"].any() and (cols["cloud_pixels"] > 0).all()  # recorded, not dropped
