"""Observations to plan for, from the grasps stage: each record's cloud with its object frame (camera pose,
box centre, scale) and the true mesh placed where the object stood."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import h5py
import numpy as np
from scipy.spatial.transform import Rotation

from recongen.meshes.catalog import CatalogMesh
from recongen.meshes.scene import MeshScene
from recongen.sensors.placements import PLACEMENTS, look_at, to_camera
from recongen.store.records import done_shard_paths
from recongen.views.clouds import frame_cloud
from recontrain.planning.frames import ObjectFrame
from recontrain.planning.planners import Observation


@dataclass
class Scene:
    mesh_id: str
    attempt: int
    observation: Observation
    truth: MeshScene
    """The true mesh in the world, for penetration checks."""


def grasp_scenes(
    grasps_dir: Path, catalog: dict[str, CatalogMesh], wanted: set[str] | None = None, split: str = "test"
) -> list[Scene]:
    """The first record of each object of `split` (or of the `wanted` mesh ids, whatever their split)."""
    out, seen = [], set()
    for path in done_shard_paths(grasps_dir):
        with h5py.File(path) as f:
            for row, mesh_id in enumerate(f["mesh_id"].asstr()[:]):
                mesh = catalog.get(mesh_id)
                keep = mesh_id in wanted if wanted is not None else (mesh is not None and mesh.split == split)
                if mesh is None or not keep or mesh_id in seen:
                    continue
                seen.add(mesh_id)
                cam, obj = f["camera_pose"][row], f["object_pose"][row]
                frame = ObjectFrame(Rotation.from_quat(cam[3:]).as_matrix(), cam[:3].astype(np.float64),
                                    f["center"][row].astype(np.float64), float(f["scale"][row]))  # fmt: skip
                world = (mesh.vertices * mesh.scale) @ Rotation.from_quat(obj[3:]).as_matrix().T + obj[:3]
                obs = Observation(f["points"][row], f["extent"][row], frame)
                out.append(Scene(mesh_id, int(f["attempt_index"][row]), obs, MeshScene(world, mesh.faces)))
    return out


def observation_from_sensor(
    world: np.ndarray, r_wc: np.ndarray, eye: np.ndarray, count: int, how: str, rng: np.random.Generator
) -> Observation:
    """A cloud of the object (world frame: the table top at z = 0, the arm at -x) seen by a camera at `eye`
    with OpenCV axes `r_wc` (camera to world): drawn to the run's cloud size and put in its object frame."""
    points, center, extent, scale = frame_cloud(to_camera(world, r_wc, eye), count, how, rng)
    return Observation(
        points.astype(np.float32), extent.astype(np.float32), ObjectFrame(r_wc, eye, center, scale)
    )


def observation_from_cloud(
    world: np.ndarray, camera: str, count: int, how: str, rng: np.random.Generator
) -> Observation:
    """A user's cloud of the object (world frame) as seen from the `camera` placement."""
    if camera not in PLACEMENTS:
        raise ValueError(f"unknown camera placement {camera!r}; one of {', '.join(PLACEMENTS)}")
    eye = PLACEMENTS[camera]
    return observation_from_sensor(world, look_at(eye), eye, count, how, rng)
