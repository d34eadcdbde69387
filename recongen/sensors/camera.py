"""Depth cameras: intrinsics presets, pixel rays, projection and back-projection.

OpenCV axes (x right, y down, z forward); pixel (row i, column j) has its centre at u = j, v = i.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np


@dataclass(frozen=True)
class Camera:
    name: str
    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    baseline: float
    """Projector-to-camera offset in metres along +x (0: no disparity quantisation, no projector shadows)."""
    min_depth: float
    max_depth: float

    def attrs(self) -> dict[str, float | int | str]:
        """Shard attributes `camera_<field>`."""
        return {f"camera_{k}": v for k, v in asdict(self).items()}

    def rays(self, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
        """Ray directions with z = 1 for pixels (rows, cols): a hit at ray parameter t has depth t."""
        x = (cols - self.cx) / self.fx
        y = (rows - self.cy) / self.fy
        return np.stack([x, y, np.ones_like(x)], axis=-1)

    def back_project(self, rows: np.ndarray, cols: np.ndarray, depth: np.ndarray) -> np.ndarray:
        """Camera-frame points of pixels with the given depths."""
        return self.rays(rows, cols) * depth[..., None]

    def project(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(rows, cols, depth) of camera-frame points, sub-pixel."""
        z = points[..., 2]
        return self.cy + self.fy * points[..., 1] / z, self.cx + self.fx * points[..., 0] / z, z


# The authors' camera: 640 x 480 with a vertical field of view of 0.8203 rad (47 degrees).
_AUTHORS_F = 240.0 / math.tan(0.8203 / 2)

CAMERAS: dict[str, Camera] = {
    # Kinect v1 structured light: f about 580 px, 7.5 cm projector baseline, 0.5-6 m (BlenSor, Nguyen 2012).
    "kinect_v1": Camera("kinect_v1", 640, 480, 580.0, 580.0, 319.5, 239.5, 0.075, 0.5, 6.0),
    # Kinect v2 time of flight: 512 x 424, fx about 365 px, 0.5-4.5 m, no projector.
    "kinect_v2": Camera("kinect_v2", 512, 424, 365.0, 365.0, 255.5, 211.5, 0.0, 0.5, 4.5),
    "ideal": Camera("ideal", 640, 480, _AUTHORS_F, _AUTHORS_F, 319.5, 239.5, 0.0, 0.0, math.inf),
}
