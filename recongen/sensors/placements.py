"""The depth camera of the grasp scene: placed beside the robot, looking at the table (the paper's `high` and
`low` placements), and the transforms between its frame and the world."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

TARGET = np.array([0.0, 0.0, 0.05])  # the camera looks at the object's place on the table
PLACEMENTS = {
    "high": np.array([-0.55, 0.25, 0.65]),
    "low": np.array([-0.75, 0.2, 0.25]),
}
"""Camera positions (m, world frame; the robot stands at -x, the table top is z = 0)."""


def look_at(eye: np.ndarray, target: np.ndarray = TARGET) -> np.ndarray:
    """World-from-camera rotation for OpenCV axes: z towards the target, x right, y down (world up is +z)."""
    z = (target - eye) / np.linalg.norm(target - eye)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    return np.stack([x, np.cross(z, x), z], axis=1)


def mesh_in_camera(
    r_wc: np.ndarray, eye: np.ndarray, position: np.ndarray, quat: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """(rotation, translation) of a body (world pose) in the camera frame: camera = R mesh + t."""
    r_wo = Rotation.from_quat(quat).as_matrix()
    return r_wc.T @ r_wo, r_wc.T @ (np.asarray(position) - eye)


def to_world(points_camera: np.ndarray, r_wc: np.ndarray, eye: np.ndarray) -> np.ndarray:
    return points_camera @ r_wc.T + eye


def to_camera(points_world: np.ndarray, r_wc: np.ndarray, eye: np.ndarray) -> np.ndarray:
    return (points_world - eye) @ r_wc
