"""A mesh of an object seen by a real sensor: its segmented cloud put in the object frame exactly as the
views stage frames a view (`recongen.views.clouds.frame_cloud`: camera axes, centred on the cloud's box, its
longest side 1/1.03), the SDF meshed by MISE there, and the mesh mapped back to the input's frame in
metres."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh

from recongen.views.clouds import frame_cloud
from recongen.volume import DEFAULT_VOLUME, Volume
from recontrain.evaluation.mise import SdfFn, mise, sample_grid


@dataclass
class SensorFrame:
    points: np.ndarray
    """[P, 3] the cloud in its object frame, the network's input."""
    object_to_output: np.ndarray
    """4x4 similarity from the object frame to the output frame (metres)."""


def frame_sensor_cloud(
    points: np.ndarray, camera_to_output: np.ndarray, count: int, how: str, rng: np.random.Generator
) -> SensorFrame:
    """`points` [N, 3] of the object in the output frame, seen by a camera with pose `camera_to_output`."""
    r, t = camera_to_output[:3, :3], camera_to_output[:3, 3]
    in_camera = (np.asarray(points, dtype=np.float64) - t) @ r  # R^T (p - t), row-wise
    cloud, center, _, scale = frame_cloud(in_camera, count, how, rng)
    to_camera = np.eye(4)
    to_camera[:3, :3] /= scale
    to_camera[:3, 3] = center
    return SensorFrame(cloud.astype(np.float32), camera_to_output @ to_camera)


def mesh_in_output(
    sdf: SdfFn, frame: SensorFrame, resolution: int, volume: Volume = DEFAULT_VOLUME
) -> trimesh.Trimesh | None:
    """The SDF's zero level by MISE in the object frame, in the output frame; None when it has none."""
    mesh = mise(sdf, resolution, volume=volume).mesh
    return None if mesh is None else mesh.copy().apply_transform(frame.object_to_output)


def sdf_grid(
    sdf: SdfFn, frame: SensorFrame, resolution: int, volume: Volume = DEFAULT_VOLUME
) -> dict[str, np.ndarray]:
    """The SDF on the (R+1)^3 lattice of the reconstruction volume, in metres, with the lattice's object-frame
    bounds and the transform from the object frame to the output frame."""
    metres_per_unit = np.cbrt(np.linalg.det(frame.object_to_output[:3, :3]))
    values = sample_grid(sdf, resolution, volume) * metres_per_unit
    return {"sdf": values.astype(np.float32), "lo": volume.lo, "hi": volume.hi,
            "object_to_output": frame.object_to_output}  # fmt: skip
