"""Depth noise, vectorised over views and pixels: Kinect v1 (disparity quantisation, Nguyen-Izadi-Lovell axial
and lateral noise, dropout at depth discontinuities, projector shadows), i.i.d. Gaussian, or none.

Depth images here are float arrays [V, H, W] with NaN for pixels without a return.

Order, as in simkinect: lateral shift, discontinuity test, axial noise, then disparity quantisation. Nguyen's
sigma_z was measured on a real (quantising) sensor, so quantising after it adds sqrt(step^2 / 12) on top,
and the depth's spread comes out a little above sigma_z
(docs/experiments.md, "Kinect v1 noise: quantisation after the axial noise").
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from recongen.sensors.camera import Camera
from recongen.threads import over_views

MAX_ANGLE = np.deg2rad(89.0)  # the NIL terms diverge at grazing incidence (theta -> pi/2)


@dataclass(frozen=True)
class KinectNoise:
    lateral: bool = True
    """Nguyen 2012 lateral noise: each pixel reads the depth at a Gaussian-shifted pixel."""
    axial: bool = True
    """Nguyen 2012 axial noise sigma_z(z, theta)."""
    quantise: bool = True
    """Disparity d = f b / z rounded to 1/8 px (needs a camera baseline)."""
    edge_window: int = 9
    """Side of the window of the discontinuity test (simkinect: 9)."""
    edge_threshold: float = 0.02
    """Metres: a window pixel within this depth of the centre counts as the same surface."""
    edge_min_inliers: float = 0.6
    """Pixels whose window holds fewer same-surface pixels than this fraction are dropped."""
    projector_shadows: bool = True
    """Drop points the projector (offset by the baseline) cannot see."""
    max_incidence_deg: float = 80.0
    """Pixels whose surface is seen at a steeper angle return no depth, as on a real sensor, whose projected
    pattern smears out there. Nguyen's angle term diverges as theta -> 90 deg (sigma_z 0.65 m at 89 deg and
    1.5 m, 5 mm at 80 deg): left in, it throws points far off the object, and they stretch the cloud's
    object frame (docs/experiments.md, "Kinect max_incidence_deg")."""

    def attrs(self) -> dict[str, float | int | bool]:
        return {f"noise_{k}": v for k, v in asdict(self).items()}


def axial_sigma(z: np.ndarray, theta: np.ndarray) -> np.ndarray:
    """Nguyen, Izadi, Lovell 2012: 0.0012 + 0.0019 (z - 0.4)^2, plus the surface-angle term above 60 deg."""
    theta = np.minimum(theta, MAX_ANGLE)
    sigma = 0.0012 + 0.0019 * (z - 0.4) ** 2
    steep = theta > np.deg2rad(60.0)
    extra = 0.0001 / np.sqrt(z) * theta**2 / (np.pi / 2 - theta) ** 2
    return np.where(steep, sigma + extra, sigma)


def lateral_sigma_px(theta: np.ndarray) -> np.ndarray:
    """Nguyen 2012 lateral noise in pixels: 0.8 + 0.035 theta / (pi/2 - theta)."""
    theta = np.minimum(theta, MAX_ANGLE)
    return 0.8 + 0.035 * theta / (np.pi / 2 - theta)


def quantise_depth(z: np.ndarray, camera: Camera) -> np.ndarray:
    """Depth through a disparity measured to 1/8 pixel: z = f b / (round(8 f b / z) / 8)."""
    fb = camera.fx * camera.baseline
    disparity = np.round(8.0 * fb / z) / 8.0
    with np.errstate(divide="ignore"):
        return np.where(disparity > 0, fb / disparity, np.nan)


def shift_laterally(depth: np.ndarray, theta: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, ...]:
    """Each pixel takes the depth and angle of a pixel displaced by N(0, sigma_L(theta)) (nearest)."""
    v, h, w = depth.shape
    sigma = lateral_sigma_px(np.nan_to_num(theta, nan=0.0))
    rows = np.arange(h)[None, :, None] + np.rint(rng.normal(0.0, 1.0, depth.shape) * sigma).astype(np.int64)
    cols = np.arange(w)[None, None, :] + np.rint(rng.normal(0.0, 1.0, depth.shape) * sigma).astype(np.int64)
    rows, cols = np.clip(rows, 0, h - 1), np.clip(cols, 0, w - 1)
    views = np.arange(v)[:, None, None]
    return depth[views, rows, cols], theta[views, rows, cols]


def discontinuity_mask(depth: np.ndarray, window: int, threshold: float, min_inliers: float) -> np.ndarray:
    """True where too few pixels of the window lie on the centre's surface (simkinect's window test)."""
    r = window // 2
    # float32 and in-place steps: a tenth of a micron at 1.5 m, at 2.4x the speed of float64 temporaries
    centre = depth.astype(np.float32)
    padded = np.pad(centre, ((0, 0), (r, r), (r, r)), constant_values=np.nan)
    h, w = depth.shape[1:]
    dropped = np.empty(depth.shape, dtype=bool)

    def fill(views: slice) -> None:
        inliers = np.zeros(centre[views].shape, dtype=np.int16)
        diff = np.empty(centre[views].shape, dtype=np.float32)
        for dy in range(window):  # window offsets, not pixels: each step is a whole-image operation
            for dx in range(window):
                shifted = padded[views, dy : dy + h, dx : dx + w]
                np.abs(np.subtract(shifted, centre[views], out=diff), out=diff)
                inliers += diff < threshold
        dropped[views] = inliers < min_inliers * window * window

    over_views(fill, len(depth))
    return dropped


def apply_noise(
    depth: np.ndarray,
    theta: np.ndarray,
    camera: Camera,
    model: str,
    params: KinectNoise,
    rng: np.random.Generator,
) -> np.ndarray:
    """The noisy depth images of ideal ones; `theta` is each pixel's angle of incidence (radians)."""
    if model == "none":
        noisy = depth.copy()
    elif model == "gaussian":
        noisy = depth + rng.normal(0.0, 0.001, depth.shape)  # the authors' i.i.d. 1 mm
    elif model == "kinect_v1":
        noisy = _kinect_v1(depth, theta, camera, params, rng)
    else:
        raise ValueError(f"unknown noise model {model!r}")
    out_of_range = ~((noisy >= camera.min_depth) & (noisy <= camera.max_depth))
    noisy[out_of_range] = np.nan
    return noisy


def _kinect_v1(
    depth: np.ndarray, theta: np.ndarray, camera: Camera, params: KinectNoise, rng: np.random.Generator
) -> np.ndarray:
    if params.lateral:
        depth, theta = shift_laterally(depth, theta, rng)
    dropped = discontinuity_mask(depth, params.edge_window, params.edge_threshold, params.edge_min_inliers)
    dropped |= np.nan_to_num(theta, nan=0.0) > np.deg2rad(params.max_incidence_deg)
    # the float32 ray depths carry the axial noise in float64
    noisy = depth.astype(np.float64) if params.axial else depth.copy()
    if params.axial:
        draw = rng.normal(0.0, 1.0, depth.shape)  # every pixel's: the stream must not depend on the image
        seen = np.isfinite(noisy)  # most of a crop is background, whose NaN no noise changes
        noisy[seen] += draw[seen] * axial_sigma(noisy[seen], np.nan_to_num(theta[seen], nan=0.0))
    if params.quantise and camera.baseline > 0:
        noisy = quantise_depth(noisy, camera)
    noisy[dropped] = np.nan
    return noisy
