"""A sensor's cloud put in the object frame and its mesh put back in metres: with the true SDF in place of the
network, the mesh lands on the true box in the world."""

from __future__ import annotations

import numpy as np
import trimesh

from recongen.meshes.scene import MeshScene
from recongen.sensors.camera import CAMERAS
from recongen.sensors.depth_frames import Intrinsics, depth_to_points, segment_object
from recongen.sensors.placements import PLACEMENTS, to_world
from recontrain.evaluation.metrics import mesh_metrics
from recontrain.evaluation.mise import mise
from recontrain.evaluation.sensor_mesh import SensorFrame, frame_sensor_cloud, mesh_in_output, sdf_grid
from tests.recongen.sensors.test_depth_frames import BOX, box_at, tabletop


def framed(box: trimesh.Trimesh) -> SensorFrame:
    """The box on the table seen by the high Kinect: segmented from the frame and framed as a view."""
    eye, camera = PLACEMENTS["high"], CAMERAS["kinect_v1"]
    depth, r_wc = tabletop([box], eye)
    k = Intrinsics(camera.fx, camera.fy, camera.cx, camera.cy)
    points = segment_object(to_world(depth_to_points(depth, k, camera.max_depth), r_wc, eye), eye).points
    pose = np.eye(4)
    pose[:3, :3], pose[:3, 3] = r_wc, eye
    return frame_sensor_cloud(points, pose, 1000, "random", np.random.default_rng(0))


def test_the_true_sdf_meshed_in_the_object_frame_lands_on_the_box_in_metres() -> None:
    box = box_at(0.02, -0.03)
    frame = framed(box)
    assert np.abs(frame.points).max() <= 0.5  # the views stage's frame: the cloud's box in the unit cube
    truth = MeshScene(box.vertices, box.faces)
    metres = np.cbrt(np.linalg.det(frame.object_to_output[:3, :3]))

    def true_sdf(q: np.ndarray) -> np.ndarray:  # object-frame queries -> object-frame units
        world = q @ frame.object_to_output[:3, :3].T + frame.object_to_output[:3, 3]
        return truth.signed_distance(world) / metres

    mesh = mesh_in_output(true_sdf, frame, 64)
    assert mesh is not None
    assert np.abs(truth.distance(mesh.vertices)).max() < 0.004  # on the box, in metres, within a grid cell
    lo, hi = mesh.bounds
    assert np.allclose(lo, box.bounds[0], atol=0.004) and np.allclose(hi, box.bounds[1], atol=0.004)
    assert np.isclose(mesh.volume, np.prod(BOX), rtol=0.1)
    grid = sdf_grid(true_sdf, frame, 32)
    assert grid["sdf"].shape == (33, 33, 33)
    corner = frame.object_to_output[:3, :3] @ grid["lo"] + frame.object_to_output[:3, 3]
    assert np.isclose(grid["sdf"][0, 0, 0], truth.signed_distance(corner[None])[0], atol=1e-5)  # metres


def test_the_mesh_written_scores_the_iou_the_evaluation_gives_that_view() -> None:
    """reconstruct's mesh (metres, world) against the true mesh in the world scores the IoU that the
    evaluation's route (the mesh and the truth in the view's object frame) gives the same field."""
    box = box_at(0.0, 0.01, (0.05, 0.08, 0.06))
    frame = framed(box)

    def ball(q: np.ndarray) -> np.ndarray:  # a field that overlaps the box in part: an IoU far from 0 and 1
        return np.linalg.norm(q - [0.0, 0.0, 0.15], axis=1) - 0.45

    world_mesh = mesh_in_output(ball, frame, 64)
    assert world_mesh is not None
    written = mesh_metrics(world_mesh, box).iou
    to_object = np.linalg.inv(frame.object_to_output)
    in_view = mesh_metrics(mise(ball, 64).mesh, box.copy().apply_transform(to_object)).iou  # held_out's route
    assert 0.2 < written < 0.9 and abs(written - in_view) <= 0.05
