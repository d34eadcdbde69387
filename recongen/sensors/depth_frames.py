"""A real sensor's depth frame to the object's cloud: the image read in metres, back-projected with the user's
intrinsics, the table plane removed by RANSAC and the object taken as a DBSCAN cluster above it (Open3D for
both). Frames: the camera's OpenCV axes (x right, y down, z forward), as `recongen.sensors.camera`."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np


class FrameError(ValueError):
    """A depth frame or cloud that yields no object: the message says why, in one line."""


@dataclass(frozen=True)
class Intrinsics:
    fx: float
    fy: float
    cx: float
    cy: float

    @classmethod
    def parse(cls, text: str) -> Intrinsics:
        """From 'fx,fy,cx,cy' (pixels)."""
        try:
            fx, fy, cx, cy = (float(v) for v in text.split(","))
        except ValueError:
            raise FrameError(f"--intrinsics {text!r}: four numbers fx,fy,cx,cy in pixels") from None
        if not (fx > 0 and fy > 0):
            raise FrameError(f"--intrinsics {text!r}: the focal lengths must be positive")
        return cls(fx, fy, cx, cy)

    def check(self, height: int, width: int) -> None:
        """The principal point inside the image, else these intrinsics belong to another camera."""
        if not (0 <= self.cx < width and 0 <= self.cy < height):
            raise FrameError(
                f"intrinsics cx={self.cx:g}, cy={self.cy:g} fall outside the {width} x {height} depth image"
            )


def read_depth(path: Path, depth_scale: float = 0.001) -> np.ndarray:
    """[H, W] depth in metres, NaN where the sensor has none: a 16-bit PNG times `depth_scale` (millimetres by
    default), or a float .npy / .tif(f) already in metres."""
    if not path.is_file():
        raise FrameError(f"--depth {path}: no such file")
    suffix = path.suffix.lower()
    try:
        if suffix == ".npy":
            depth = np.load(path, allow_pickle=False).astype(np.float64)
        elif suffix in (".png", ".tif", ".tiff"):
            from PIL import Image

            with Image.open(path) as image:
                raw = np.asarray(image)
            integer = np.issubdtype(raw.dtype, np.integer)
            depth = raw.astype(np.float64) * (depth_scale if integer else 1.0)
        else:
            raise FrameError(f"--depth {path}: a 16-bit .png, or a float .npy or .tiff in metres")
    except (OSError, ValueError) as err:
        if isinstance(err, FrameError):
            raise
        raise FrameError(
            f"--depth {path}: unreadable ({type(err).__name__}: {err})".splitlines()[0]
        ) from None
    if depth.ndim != 2:
        raise FrameError(f"--depth {path}: a single-channel image, got shape {depth.shape}")
    depth[~np.isfinite(depth) | (depth <= 0)] = np.nan  # 0 is a Kinect's and a RealSense's "no return"
    return depth


def depth_to_points(depth: np.ndarray, k: Intrinsics, max_depth: float) -> np.ndarray:
    """[N, 3] camera-frame points of the pixels with a depth up to `max_depth` metres."""
    k.check(*depth.shape)
    rows, cols = np.nonzero(np.isfinite(depth) & (depth <= max_depth))
    z = depth[rows, cols]
    return np.stack([(cols - k.cx) / k.fx * z, (rows - k.cy) / k.fy * z, z], axis=1)


@dataclass(frozen=True)
class Segmentation:
    points: np.ndarray
    """[N, 3] the object's points, in the frame they came in."""
    plane: np.ndarray
    """(a, b, c, d) of the table plane, a x + b y + c z + d = 0, its normal toward the camera."""
    clusters: list[int]
    """Point counts of every cluster above the table, largest first."""
    index: int
    """Which of them the object is."""


def segment_object(
    points: np.ndarray,
    camera: np.ndarray,
    plane_threshold: float = 0.01,
    cluster_eps: float = 0.02,
    min_cluster: int = 50,
    index: int = 0,
    seed: int = 0,
) -> Segmentation:
    """The table plane by RANSAC (inliers within `plane_threshold` m), then the clusters of the points above
    it (DBSCAN, neighbours within `cluster_eps` m, at least `min_cluster` points), largest first; the object
    is cluster `index`. `camera`: the camera's position in the points' frame (above the table is its side)."""
    import open3d as o3d  # here: the CLI must start without it

    if len(points) < 3:
        raise FrameError(f"no table plane: {len(points)} points in the frame")
    o3d.utility.random.seed(seed)
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.asarray(points, dtype=np.float64)))
    plane, inliers = pcd.segment_plane(plane_threshold, 3, 1000)
    plane = np.asarray(plane, dtype=np.float64)
    if len(inliers) < max(100, 0.1 * len(points)):
        raise FrameError(f"no table plane: its best fit holds {len(inliers)} of {len(points)} points")
    plane /= np.linalg.norm(plane[:3])
    if plane[:3] @ camera + plane[3] < 0:  # the normal toward the camera: positive distance is above
        plane = -plane
    height = points @ plane[:3] + plane[3]
    above = np.asarray(points)[height > 2 * plane_threshold]
    if len(above) < min_cluster:
        raise FrameError(f"no object above the table plane ({len(above)} points above it)")
    labels = np.asarray(
        o3d.geometry.PointCloud(o3d.utility.Vector3dVector(above)).cluster_dbscan(cluster_eps, min_cluster)
    )
    ids, counts = np.unique(labels[labels >= 0], return_counts=True)
    if len(ids) == 0:
        raise FrameError(f"no object above the table plane: no cluster of {min_cluster} points")
    order = np.argsort(-counts, kind="stable")
    if not 0 <= index < len(ids):
        raise FrameError(
            f"--object-index {index}: the frame has {len(ids)} object cluster(s) above the table"
        )
    chosen = above[labels == ids[order[index]]]
    return Segmentation(chosen, plane, counts[order].tolist(), index)
