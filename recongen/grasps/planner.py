"""The heuristic geometric grasp planner (after Lu et al.): a palm pose on a face of the cloud's bounding box.

Palm frame of the Allegro (its URDF palm_link): +x leaves the palm (towards the object), +z runs along the
fingers, +y to the thumb side; standoffs are measured from the palm's centre (PALM_CENTRE). Top grasps put
the palm above the box (x down, the thumb axis y along the box's long edge); side grasps face a side seen by
the camera (x into the face, y up, so the thumb is on top).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from recongen.grasps.settings import PlannerSettings
from recongen.robots import PALM_CENTRE, sample_preshape


@dataclass
class PlannedGrasp:
    palm_position: np.ndarray
    """World frame, metres, of the URDF palm_link frame."""
    palm_quat: np.ndarray
    """World frame, xyzw."""
    joints: np.ndarray
    """The 16-joint preshape."""
    top: bool
    face: str


def _box_axes(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Horizontal axes of the cloud's yaw-aligned bounding box: the major one first (PCA of x, y)."""
    xy = points[:, :2] - points[:, :2].mean(0)
    _, vecs = np.linalg.eigh(xy.T @ xy)
    u = np.array([*vecs[:, 1], 0.0])
    return u, np.array([-u[1], u[0], 0.0])


def _frame(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Rotation with columns x, y (made orthogonal to x), z = x cross y."""
    x = x / np.linalg.norm(x)
    y = y - x * (x @ y)
    y /= np.linalg.norm(y)
    return np.stack([x, y, np.cross(x, y)], axis=1)


def plan_grasp(
    cloud_world: np.ndarray, eye: np.ndarray, s: PlannerSettings, rng: np.random.Generator
) -> PlannedGrasp:
    """One grasp for a segmented cloud (world frame, table at z = 0) seen from a camera at `eye`."""
    u, v = _box_axes(cloud_world)
    cu, cv = cloud_world @ u, cloud_world @ v
    z_lo, z_hi = cloud_world[:, 2].min(), cloud_world[:, 2].max()
    mid_u, mid_v, mid_z = (cu.min() + cu.max()) / 2, (cv.min() + cv.max()) / 2, (z_lo + z_hi) / 2
    centre = mid_u * u + mid_v * v
    faces = {"top": (np.array([0.0, 0.0, 1.0]), np.array([centre[0], centre[1], z_hi]))}
    if z_hi - z_lo >= s.short_object:
        for name, axis, half in (
            ("+u", u, cu.max() - mid_u),
            ("-u", -u, mid_u - cu.min()),
            ("+v", v, cv.max() - mid_v),
            ("-v", -v, mid_v - cv.min()),
        ):
            face_centre = centre + axis * half + np.array([0.0, 0.0, mid_z])
            if axis @ (eye - face_centre) > 0:  # the sides the camera (and the robot beside it) faces
                faces[name] = (axis, face_centre)
    sides = [f for f in faces if f != "top"]
    name = "top" if not sides or rng.random() < s.top_probability else sides[rng.integers(len(sides))]
    normal, face_centre = faces[name]
    nearest = cloud_world[np.argmin(np.linalg.norm(cloud_world - face_centre, axis=1))]
    top = name == "top"
    thumb = u * rng.choice([-1.0, 1.0]) if top else np.array([0.0, 0.0, 1.0])
    rotation = _frame(-normal, thumb) @ Rotation.from_rotvec(rng.normal(0.0, s.angle_noise, 3)).as_matrix()
    centre = nearest + normal * (s.top_standoff if top else s.side_standoff)  # where the palm's centre goes
    if not top:
        centre[2] = max(centre[2], s.palm_clearance)
    position = centre + rng.normal(0.0, s.position_noise, 3) - rotation @ PALM_CENTRE
    quat = Rotation.from_matrix(rotation).as_quat()
    return PlannedGrasp(position, quat, sample_preshape(rng), top, name)
