"""A depth frame of objects resting on the table, as the scene's camera would take it: ray cast with the
camera model and its noise, written as a 16-bit PNG in millimetres (as a Kinect or RealSense driver writes
one). `recon-grasp frame` makes one of a run's object to try `reconstruct` and `plan --depth` without a
sensor; the tests make theirs with it."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import trimesh
from PIL import Image

from recongen.meshes.scene import MeshScene
from recongen.sensors.camera import Camera
from recongen.sensors.kinect_noise import KinectNoise, apply_noise
from recongen.sensors.placements import TARGET, look_at, to_camera

TABLE_SIDE = 1.0
"""Metres: the table top's side, centred under the camera's target, its top at z = 0."""


def resting(vertices: np.ndarray, yaw: float = 0.0, at: np.ndarray = TARGET) -> np.ndarray:
    """Vertices turned by `yaw` about the vertical, their box centred over `at` and their lowest point on
    the table top (a static rest in the mesh's own upright pose)."""
    c, s = np.cos(yaw), np.sin(yaw)
    v = np.asarray(vertices, dtype=np.float64) @ np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]).T
    lo, hi = v.min(0), v.max(0)
    return v + np.array([at[0] - (lo[0] + hi[0]) / 2, at[1] - (lo[1] + hi[1]) / 2, -lo[2]])


def render_tabletop(
    objects: list[trimesh.Trimesh], eye: np.ndarray, camera: Camera, noise: str, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """Depth [H, W] (metres, NaN without a return) of the objects (world frame) on the table, seen from
    `eye` looking at the target with `noise` ('none', 'gaussian', 'kinect_v1'), and the camera-to-world
    rotation (OpenCV axes)."""
    table = trimesh.creation.box((TABLE_SIDE, TABLE_SIDE, 0.02))
    table.apply_translation((TARGET[0], TARGET[1], -0.01))
    world = trimesh.util.concatenate([*objects, table])
    r_wc = look_at(eye)
    rows, cols = np.mgrid[0 : camera.height, 0 : camera.width]
    rays = camera.rays(rows, cols)
    t, normals = MeshScene(to_camera(world.vertices, r_wc, eye), world.faces).cast(np.zeros_like(rays), rays)
    depth = np.where(np.isfinite(t), t, np.nan)
    cos = np.abs((normals * rays).sum(-1)) / np.linalg.norm(rays, axis=-1)
    theta = np.arccos(np.clip(cos, 0, 1))
    return apply_noise(depth[None], theta[None], camera, noise, KinectNoise(), rng)[0], r_wc


def write_depth_png(depth: np.ndarray, path: Path) -> Path:
    """Millimetres as a 16-bit PNG, 0 where there is no return."""
    mm = np.where(np.isfinite(depth), np.rint(depth * 1000), 0).astype(np.uint16)
    Image.fromarray(mm).save(path, format="PNG")  # by name: a temporary name has no .png suffix
    return path
