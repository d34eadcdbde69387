"""The views science: rendering, frames, SDF labels, occupancy and determinism on analytic shapes."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import trimesh
from scipy import stats

from recongen.meshes.repair import UnusableMesh
from recongen.meshes.scene import MeshScene
from recongen.sensors.camera import CAMERAS
from recongen.sensors.kinect_noise import KinectNoise, apply_noise
from recongen.views.labelling import label_views, random_rotations, render_depth
from recongen.views.settings import ViewSettings

SMALL = ViewSettings(views=12, points=300, sdf_points=600, camera=CAMERAS["kinect_v1"])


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


@pytest.fixture(scope="module")
def sphere_views():
    sphere = trimesh.creation.icosphere(subdivisions=4, radius=0.5)
    cols, _, to_object = label_views(sphere.vertices, sphere.faces, 0.1, SMALL, np.random.default_rng(5))
    return sphere, cols, to_object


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


def test_same_seed_same_arrays_and_other_seed_differs() -> None:
    box = trimesh.creation.box((1.0, 0.6, 0.4))
    a, _, _ = label_views(box.vertices, box.faces, 0.1, SMALL, np.random.default_rng(9))
    b, _, _ = label_views(box.vertices, box.faces, 0.1, SMALL, np.random.default_rng(9))
    c, _, _ = label_views(box.vertices, box.faces, 0.1, SMALL, np.random.default_rng(10))
    for key in a:
        np.testing.assert_array_equal(a[key], b[key])
    assert not np.array_equal(a["rotation"], c["rotation"])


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


def test_object_larger_than_the_camera_distance_is_unusable() -> None:
    box = trimesh.creation.box((1.0, 1.0, 1.0))
    with pytest.raises(UnusableMesh, match="too large"):
        label_views(box.vertices, box.faces, 3.0, SMALL, np.random.default_rng(0))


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
