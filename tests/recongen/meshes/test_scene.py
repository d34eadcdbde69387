import numpy as np
import trimesh

from recongen.meshes.scene import MeshScene


def box_sdf(q: np.ndarray, half: np.ndarray) -> np.ndarray:
    d = np.abs(q) - half
    return np.linalg.norm(np.maximum(d, 0), axis=-1) + np.minimum(d.max(-1), 0)


def queries(n: int, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).uniform(-0.8, 0.8, (n, 3))


def test_box_and_sphere_match_their_analytic_sdf() -> None:
    half = np.array([0.5, 0.3, 0.2])
    box = trimesh.creation.box(half * 2)
    q = queries(20000)
    err = np.abs(MeshScene(box.vertices, box.faces).signed_distance(q) - box_sdf(q, half))
    assert err.max() < 1e-4 * 1.0  # the box's size is 1
    sphere = trimesh.creation.icosphere(subdivisions=6, radius=0.5)
    err = np.abs(
        MeshScene(sphere.vertices, sphere.faces).signed_distance(q) - (np.linalg.norm(q, axis=1) - 0.5)
    )
    assert err.max() < 1e-4 * 1.0  # faceting of 81,920 triangles is below this


def test_open_box_keeps_its_signs() -> None:
    box = trimesh.creation.box((1.0, 1.0, 1.0))
    top = box.face_normals[:, 2] > 0.9
    open_box = MeshScene(box.vertices, box.faces[~top])  # one face removed, as scans and UV splits leave
    q = queries(50000, seed=1)
    truth = box_sdf(q, np.full(3, 0.5))
    far = np.abs(truth) > 0.01
    got = open_box.signed_distance(q)
    assert np.mean((got[far] < 0) == (truth[far] < 0)) >= 0.995
    outside = truth > 0.01  # outside, the removed face was never the nearest for points below the top
    below = outside & (q[:, 2] < 0.5)
    np.testing.assert_allclose(got[below], truth[below], atol=1e-5)


def test_inside_out_mesh_keeps_its_signs() -> None:
    box = trimesh.creation.box((1.0, 1.0, 1.0))
    flipped = MeshScene(box.vertices, box.faces[:, ::-1])
    q = queries(5000, seed=3)
    truth = box_sdf(q, np.full(3, 0.5))
    far = np.abs(truth) > 0.01
    assert np.array_equal(flipped.signed_distance(q)[far] < 0, truth[far] < 0)


def test_fast_winding_path_on_a_large_mesh() -> None:
    sphere = trimesh.creation.icosphere(subdivisions=5, radius=0.5)  # 20,480 faces: the fast path
    assert len(sphere.faces) > 1500
    q = queries(20000, seed=2)
    inside = MeshScene(sphere.vertices, sphere.faces).winding_number(q) > 0.5
    r = np.linalg.norm(q, axis=1)
    clear = np.abs(r - 0.5) > 0.005
    assert np.array_equal(inside[clear], (r < 0.5)[clear])


def test_ray_cast_depth_and_normals() -> None:
    box = trimesh.creation.box((1.0, 1.0, 1.0))
    scene = MeshScene(box.vertices, box.faces)
    origins = np.array([[0.0, 0.0, -2.0], [0.2, 0.1, -2.0], [3.0, 3.0, -2.0]])
    t, n = scene.cast(origins, np.tile([0.0, 0.0, 1.0], (3, 1)))
    np.testing.assert_allclose(t[:2], 1.5, atol=1e-6)
    assert np.isinf(t[2])
    np.testing.assert_allclose(np.abs(n[0]), [0, 0, 1], atol=1e-6)
