"""Depth rendering: exact on analytic shapes, where the object projects, uniform rotations, shadows."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import trimesh
from scipy import stats

from recongen.meshes.scene import MeshScene
from recongen.sensors.camera import CAMERAS
from recongen.sensors.kinect_noise import KinectNoise, apply_noise
from recongen.views.depth import random_rotations, render_depth
from recongen.views.labelling import label_views
from tests.recongen.views.conftest import SMALL


def test_shadows_belong_to_the_kinect_model_only() -> None:
    box = trimesh.creation.box((1.0, 0.6, 0.4))
    gauss = dataclasses.replace(SMALL, noise="none")
    a, _, _ = label_views(box.vertices, box.faces, 0.1, gauss, np.random.default_rng(0))
    b, _, _ = label_views(
        box.vertices,
        box.faces,
        0.1,
        dataclasses.replace(gauss, kinect=KinectNoise(projector_shadows=False)),
        np.random.default_rng(0),
    )
    np.testing.assert_array_equal(a["cloud_pixels"], b["cloud_pixels"])


def test_off_axis_object_is_rendered_where_it_projects() -> None:
    sphere = trimesh.creation.icosphere(subdivisions=4, radius=0.5)
    scene = MeshScene(sphere.vertices, sphere.faces)
    camera = CAMERAS["kinect_v1"]
    t = np.array(
        [[0.3, -0.2, 1.2], [0.0, 0.0, 1.5], [0.55, 0.0, 1.0]]
    )  # the last one is cut by the image edge
    crop = render_depth(scene, camera, np.tile(np.eye(3), (3, 1, 1)), t, 0.1, False)
    for v in range(3):
        rows, cols = crop.pixels(v)
        hit = np.isfinite(crop.depth[v])
        r, c, _ = camera.project(t[v])
        if v < 2:  # wholly in the image: centred where its centre projects, nearest point at z - r
            assert abs(rows[hit].mean() - r) < 1.5 and abs(cols[hit].mean() - c) < 1.5
            assert np.nanmin(crop.depth[v]) == pytest.approx(t[v, 2] - 0.05, abs=2e-4)
    assert (crop.pixels(2)[1][np.isfinite(crop.depth[2])] < camera.width).all()


def test_noise_free_depth_of_a_sphere_is_exact() -> None:
    radius, distance = 0.05, 1.5
    sphere = trimesh.creation.icosphere(subdivisions=6, radius=0.5)  # canonical: longest side 1
    camera = CAMERAS["ideal"]
    rotations = random_rotations(3, np.random.default_rng(0))
    crop = render_depth(MeshScene(sphere.vertices, sphere.faces), camera, rotations, distance, 0.1, False)
    crop.depth = apply_noise(crop.depth, crop.theta, camera, "none", KinectNoise(), np.random.default_rng(0))
    rows, cols = crop.pixels(0)  # the object is on the optical axis: every view has the same crop
    d = camera.rays(rows, cols)  # ray-sphere intersection: |t d - c|^2 = r^2, c = (0, 0, distance)
    a, b, c = (d * d).sum(-1), -2 * distance * d[..., 2], distance**2 - radius**2
    disc = b * b - 4 * a * c
    truth = np.where(disc > 0, (-b - np.sqrt(np.maximum(disc, 0))) / (2 * a), np.nan)
    for view in crop.depth:
        both = np.isfinite(view) & np.isfinite(truth)
        assert both.sum() > 900  # pi (554 px * 0.05 / 1.5)^2 pixels
        err = np.abs(view - truth)
        facing = both & (np.hypot(rows - camera.cy, cols - camera.cx) < 0.8 * 554 * radius / distance)
        assert err[facing].max() < 1e-5  # 81,920-face faceting and float32 rays
        assert err[both].max() < 2e-4  # grazing rays near the silhouette magnify the faceting
        assert np.mean(np.isfinite(view) == np.isfinite(truth)) > 0.995  # silhouettes differ by edge pixels


def test_rotations_are_uniform_on_so3() -> None:
    r = random_rotations(20000, np.random.default_rng(3))
    z = r[:, :, 2]  # the image of the z axis: uniform on the sphere
    assert np.abs(z.mean(0)).max() < 0.02 and np.abs((z**2).mean(0) - 1 / 3).max() < 0.01
    angle = np.arccos(np.clip((np.trace(r, axis1=1, axis2=2) - 1) / 2, -1, 1))
    ks = stats.kstest(angle, lambda a: (a - np.sin(a)) / np.pi)  # Haar measure of the rotation angle
    assert ks.pvalue > 0.01
    np.testing.assert_allclose(r @ r.transpose(0, 2, 1), np.broadcast_to(np.eye(3), r.shape), atol=1e-12)


def test_projector_shadows_drop_points() -> None:
    # An L-shaped object: a plate in front of a wall casts a projector shadow on the wall.
    plate = trimesh.creation.box((0.3, 0.3, 0.05))
    wall = trimesh.creation.box((1.0, 1.0, 0.05)).apply_translation([0, 0, 0.4])
    mesh = trimesh.util.concatenate([plate, wall])
    scene = MeshScene(mesh.vertices, mesh.faces)
    eye = np.eye(3)[None]
    camera = CAMERAS["kinect_v1"]
    with_shadow = render_depth(scene, camera, eye, 1.5, 1.0, True).depth
    without = render_depth(scene, camera, eye, 1.5, 1.0, False).depth
    lost = np.isfinite(without) & ~np.isfinite(with_shadow)
    assert lost.sum() > 50
    assert np.nanmin(without[lost]) > 1.5 + 0.3  # the lost points are on the wall, behind the plate
    # the projector sits at +x, so the plate's shadow falls on its -x side (left of it in the image)
    crop = render_depth(scene, camera, eye, 1.5, 1.0, True)
    cols = np.nonzero(lost)[2] + crop.col0[0]
    plate_left = camera.cx - camera.fx * 0.15 / (1.5 - 0.025)
    assert np.mean(cols < plate_left + 1) > 0.95
