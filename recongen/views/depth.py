"""Ideal depth of a mesh from the camera, by Embree ray casts in the mesh's own frame, and the projector's
shadows of the Kinect's structured light."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from recongen.meshes.scene import MeshScene
from recongen.sensors.camera import Camera
from recongen.views.settings import LATERAL_MARGIN_PX


def random_rotations(n: int, rng: np.random.Generator) -> np.ndarray:
    """n rotations uniform on SO(3) (normalised Gaussian quaternions)."""
    return Rotation.random(n, random_state=rng).as_matrix()


@dataclass
class DepthCrop:
    """Depth images of the pixels around the object, one per view; pixels outside it see no object."""

    depth: np.ndarray
    """[V, h, w] metres, NaN without a return."""
    theta: np.ndarray
    """[V, h, w] angle between the ray and the surface normal."""
    row0: np.ndarray
    """[V] image row of each crop's first row (crops may reach past the image: those pixels are NaN)."""
    col0: np.ndarray

    def pixels(self, view: int) -> tuple[np.ndarray, np.ndarray]:
        """Image rows and columns [h, w] of one view's crop."""
        h, w = self.depth.shape[1:]
        return np.meshgrid(np.arange(h) + self.row0[view], np.arange(w) + self.col0[view], indexing="ij")

    def full_frame(self, view: int, camera: Camera) -> np.ndarray:
        """The whole image of one view (0 where there is no return, as Kinect drivers report)."""
        img = np.zeros((camera.height, camera.width), dtype=np.float32)
        rows, cols = self.pixels(view)
        inside = (rows >= 0) & (rows < camera.height) & (cols >= 0) & (cols < camera.width)
        img[rows[inside], cols[inside]] = np.nan_to_num(self.depth[view][inside], nan=0.0)
        return img


def object_translations(distance: float | np.ndarray, views: int) -> np.ndarray:
    """[V, 3] object positions in the camera frame: a distance, or one per view [V], puts the object on the
    optical axis; [V, 3] are taken as they are."""
    t = np.asarray(distance, dtype=np.float64)
    if t.ndim == 0 or t.shape == (views,):
        return np.broadcast_to(t, (views,))[:, None] * np.array([0.0, 0.0, 1.0])
    return t.reshape(views, 3)


def _crop_origins(
    camera: Camera, radius: float, translations: np.ndarray
) -> tuple[np.ndarray, np.ndarray, int]:
    """Top-left pixel of each view's crop and the crop side: every pixel that can see the bounding sphere."""
    nearest = float(translations[:, 2].min())
    r_px = int(np.ceil(max(camera.fx, camera.fy) * np.tan(np.arcsin(radius / nearest)))) + LATERAL_MARGIN_PX
    rows, cols, _ = camera.project(translations)
    return np.floor(rows).astype(int) - r_px, np.floor(cols).astype(int) - r_px, 2 * r_px + 2


def render_depth(
    scene: MeshScene,
    camera: Camera,
    rotations: np.ndarray,
    distance: float | np.ndarray,
    mesh_scale: float,
    shadows: bool,
) -> DepthCrop:
    """Ideal depth of the canonical mesh at physical size, by Embree ray casts in the mesh's own frame.

    The camera sees the mesh as rotations @ p + t, with t = (0, 0, distance) or given per view [V, 3]. Rays
    are mapped into the canonical frame (rotated back, divided by `mesh_scale`): a hit's ray parameter is
    still the depth, so one acceleration structure serves every view.
    """
    t = object_translations(distance, len(rotations))
    radius = float(np.linalg.norm(scene.vertices, axis=1).max()) * mesh_scale
    row0, col0, side = _crop_origins(camera, radius, t)
    grid_r, grid_c = np.meshgrid(np.arange(side), np.arange(side), indexing="ij")
    rows, cols = grid_r[None] + row0[:, None, None], grid_c[None] + col0[:, None, None]
    dirs_cam = camera.rays(rows, cols)  # [V, h, w, 3], z = 1
    dirs = (dirs_cam.reshape(len(t), -1, 3) @ rotations).reshape(dirs_cam.shape) / mesh_scale  # R^T d
    origins = np.broadcast_to(((-t)[:, None, :] @ rotations)[:, :, None, :] / mesh_scale, dirs.shape)
    depth, normals = scene.cast(origins, dirs)
    outside = (rows < 0) | (rows >= camera.height) | (cols < 0) | (cols >= camera.width)
    depth[~np.isfinite(depth) | outside] = np.nan
    normals_cam = (normals.reshape(len(t), -1, 3) @ rotations.transpose(0, 2, 1)).reshape(normals.shape)
    unit = dirs_cam / np.linalg.norm(dirs_cam, axis=-1, keepdims=True)
    theta = np.arccos(np.clip(np.abs((normals_cam * unit).sum(-1)), 0.0, 1.0))
    theta[~np.isfinite(depth)] = np.nan  # a miss has no surface (Open3D reports a zero normal)
    if shadows and camera.baseline > 0:
        shadow = _in_projector_shadow(scene, depth, dirs_cam, rotations, t, camera.baseline, mesh_scale)
        depth[shadow] = np.nan
    return DepthCrop(depth, theta, row0, col0)


def _in_projector_shadow(
    scene: MeshScene,
    depth: np.ndarray,
    dirs_cam: np.ndarray,
    rotations: np.ndarray,
    t: np.ndarray,
    baseline: float,
    mesh_scale: float,
) -> np.ndarray:
    """Hit points that the projector, `baseline` along +x, cannot see (its ray to them hits first)."""
    valid = np.isfinite(depth)
    v_idx = np.nonzero(valid)[0]
    points = dirs_cam[valid] * depth[valid][:, None]
    projector = np.array([baseline, 0.0, 0.0])
    rot = rotations[v_idx]
    origins = ((projector - t[v_idx])[:, None, :] @ rot)[:, 0] / mesh_scale
    dirs = ((points - projector)[:, None, :] @ rot)[:, 0] / mesh_scale
    t_hit, _ = scene.cast(origins, dirs)
    shadow = np.zeros_like(valid)
    # The point itself is at t = 1; anything hit clearly before it (2 mm) blocks the projector.
    shadow[valid] = t_hit < 1.0 - 0.002 / np.linalg.norm(points - projector, axis=1)
    return shadow
