"""Clouds from depth: each view's valid pixels back-projected, drawn down to the cloud's points and put in
its object frame (docs/reference.md#paper, #authors-code)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import open3d as o3d

from recongen.sensors.camera import Camera
from recongen.views.depth import DepthCrop
from recongen.views.settings import UNIT_BOX_MARGIN, ViewSettings


def _sample_cloud(points: np.ndarray, count: int, how: str, rng: np.random.Generator) -> np.ndarray:
    n = len(points)
    if n == 0:
        return np.zeros((count, 3))
    if how == "farthest" and n > count:
        pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points[rng.permutation(n)]))
        return np.asarray(pcd.farthest_point_down_sample(count).points)
    return points[rng.choice(n, count, replace=n < count)]


@dataclass
class ViewFrames:
    points: np.ndarray  # [V, P, 3] object frame
    center: np.ndarray  # [V, 3] camera frame
    extent: np.ndarray  # [V, 3] metres
    scale: np.ndarray  # [V]
    cloud_pixels: np.ndarray  # [V]
    valid: np.ndarray  # [V]


def make_clouds(
    crop: DepthCrop,
    camera: Camera,
    s: ViewSettings,
    fallback_scale: float,
    translations: np.ndarray,
    rng: np.random.Generator,
) -> ViewFrames:
    """Back-project each view's valid pixels, draw the cloud and put it in its object frame."""
    v = crop.depth.shape[0]
    out = ViewFrames(
        np.zeros((v, s.points, 3)),
        np.zeros((v, 3)),
        np.zeros((v, 3)),
        np.zeros(v),
        np.zeros(v, np.int64),
        np.zeros(v, bool),
    )
    for i in range(v):
        rr, cc = np.nonzero(np.isfinite(crop.depth[i]))
        cam = camera.back_project(rr + crop.row0[i], cc + crop.col0[i], crop.depth[i, rr, cc])
        out.cloud_pixels[i], out.valid[i] = len(cam), len(cam) >= s.min_cloud_points
        if len(cam) == 0:  # no frame to take from the cloud: the object's own centre and size
            out.center[i], out.scale[i] = translations[i], fallback_scale
            continue
        out.points[i], out.center[i], out.extent[i], out.scale[i] = frame_cloud(
            cam, s.points, s.cloud_sampling, rng
        )
    return out


def frame_cloud(
    camera_points: np.ndarray, count: int, how: str, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """A camera-frame cloud drawn down to `count` points and put in its object frame: (points, centre,
    extent, scale), centred on its box, its longest side scaled to 1/1.03."""
    cloud = _sample_cloud(camera_points, count, how, rng)
    lo, hi = cloud.min(0), cloud.max(0)
    scale = 1.0 / UNIT_BOX_MARGIN / max(float((hi - lo).max()), 1e-9)
    return (cloud - (lo + hi) / 2) * scale, (lo + hi) / 2, hi - lo, scale


def canonical_to_object(
    rotations: np.ndarray, mesh_scale: float, translations: np.ndarray, f: ViewFrames
) -> np.ndarray:
    """[V, 4, 4]: catalog canonical frame -> each view's object frame (a similarity)."""
    m = np.zeros((len(rotations), 4, 4))
    m[:, :3, :3] = (f.scale * mesh_scale)[:, None, None] * rotations
    m[:, :3, 3] = f.scale[:, None] * (translations - f.center)
    m[:, 3, 3] = 1.0
    return m


def apply_transforms(transforms: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Per-view 4x4 transforms [V, 4, 4] applied to points [V, N, 3] (or [N, 3], shared by all views)."""
    return points @ transforms[:, :3, :3].transpose(0, 2, 1) + transforms[:, None, :3, 3]
