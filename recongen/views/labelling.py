"""Views of one mesh: random orientations, ray-cast depth, noise, the object-frame cloud, SDF labels and the
32^3 occupancy, all batched over the mesh's views against one set of acceleration structures.

Frames: P is the catalog mesh in metres (canonical * scale, centred on its bounding box); the camera sees P
rotated by R and moved to t = (0, 0, distance); the view's object frame is (camera - center) * scale with the
cloud's bounding-box centre and (1/1.03) / its longest side, axes of the camera (REFERENCE.md).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import open3d as o3d
import trimesh
from scipy.ndimage import map_coordinates
from scipy.spatial.transform import Rotation

from recongen.meshes.repair import UnusableMesh
from recongen.meshes.scene import MeshScene
from recongen.sensors.camera import Camera
from recongen.sensors.kinect_noise import apply_noise
from recongen.views.settings import (
    LATERAL_MARGIN_PX,
    OCCUPANCY_RES,
    UNIT_BOX_MARGIN,
    VIEW_CHUNK,
    ViewSettings,
)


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


def sample_sdf_queries(
    tm: trimesh.Trimesh, to_object: np.ndarray, s: ViewSettings, rng: np.random.Generator
) -> np.ndarray:
    """[V, Q, 3] object-frame queries: surface samples + N(0, var_k) noise, then uniform in the volume."""
    v = len(to_object)
    bounds = np.rint(np.cumsum(s.sdf_near_fractions) * s.sdf_points).astype(int)  # never more than Q
    counts = np.diff(bounds, prepend=0).tolist()
    n_near = int(bounds[-1]) if len(bounds) else 0
    surface, _ = trimesh.sample.sample_surface(tm, v * n_near, seed=int(rng.integers(2**31)))
    surface = apply_transforms(to_object, surface.reshape(v, n_near, 3))
    sigma = np.concatenate(
        [np.full(c, np.sqrt(var)) for c, var in zip(counts, s.sdf_near_variances, strict=True)]
    )
    near = surface + rng.normal(0.0, 1.0, surface.shape) * sigma[None, :, None]
    uniform = s.volume.uniform(rng, (v, s.sdf_points - n_near))
    return np.concatenate([near, uniform], axis=1)


def label_sdf(scene: MeshScene, queries: np.ndarray, to_object: np.ndarray) -> np.ndarray:
    """Signed distances in object-frame units: queried in the canonical frame, times each view's scale."""
    canonical = apply_transforms(np.linalg.inv(to_object), queries)
    factor = np.cbrt(np.linalg.det(to_object[:, :3, :3]))  # the similarity's scale
    return scene.signed_distance(canonical) * factor[:, None]


def _winding_grid(scene: MeshScene, res: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Winding numbers on a res^3 lattice over the mesh's padded bounding box: (grid, origin, spacing)."""
    lo, hi = scene.vertices.min(0), scene.vertices.max(0)
    spacing = (hi - lo) / (res - 5)
    origin = lo - 2 * spacing
    axes = [origin[k] + spacing[k] * np.arange(res) for k in range(3)]
    lattice = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1)
    return scene.inside(lattice).astype(np.float32), origin, spacing


def occupancy_grids(
    scene: MeshScene, tm: trimesh.Trimesh, to_object: np.ndarray, winding_res: int, rng: np.random.Generator
) -> np.ndarray:
    """[V, 4096] bit-packed 32^3 occupancy of the true mesh in each view's object frame.

    A voxel is occupied when its centre is inside (winding number, trilinear from a per-mesh lattice) or the
    surface passes through it, like a filled voxelisation of the mesh.
    """
    grid, origin, spacing = _winding_grid(scene, winding_res)
    lo, hi = scene.vertices.min(0), scene.vertices.max(0)
    n = OCCUPANCY_RES
    centres = (np.stack(np.meshgrid(*[np.arange(n)] * 3, indexing="ij"), -1).reshape(-1, 3) + 0.5) / n - 0.5
    factor = np.cbrt(np.linalg.det(to_object[:, :3, :3]))
    voxel = 1.0 / (n * float(factor.max()))  # the finest voxel, in canonical units
    count = int(min(40_000, max(1_000, 2 * tm.area / voxel**2)))  # about two surface samples per voxel face
    surface, _ = trimesh.sample.sample_surface(tm, count, seed=int(rng.integers(2**31)))
    from_object = np.linalg.inv(to_object)
    packed = np.zeros((len(to_object), n**3 // 8), np.uint8)
    for a in range(0, len(to_object), VIEW_CHUNK):
        sl = slice(a, a + VIEW_CHUNK)
        canonical = apply_transforms(from_object[sl], centres)
        in_box = ((canonical >= lo) & (canonical <= hi)).all(-1)  # outside the box is outside the mesh
        inside = np.zeros(in_box.shape, dtype=bool)
        coords = ((canonical[in_box] - origin) / spacing).T
        inside[in_box] = map_coordinates(grid, coords, order=1, cval=0.0) > 0.5
        idx = np.floor((apply_transforms(to_object[sl], surface) + 0.5) * n).astype(np.int64)
        ok = ((idx >= 0) & (idx < n)).all(-1)
        inside[np.nonzero(ok)[0], idx[ok] @ np.array([n * n, n, 1])] = True
        packed[sl] = np.packbits(inside, axis=1)
    return packed


class StepTimer:
    """Seconds spent per named step, for the shard record and the benchmark's breakdown."""

    def __init__(self) -> None:
        self.seconds: dict[str, float] = {}
        self._last = time.perf_counter()

    def lap(self, step: str) -> None:
        now = time.perf_counter()
        self.seconds[step] = self.seconds.get(step, 0.0) + now - self._last
        self._last = now


def observe(
    scene: MeshScene,
    mesh_scale: float,
    rotations: np.ndarray,
    translations: np.ndarray,
    s: ViewSettings,
    rng: np.random.Generator,
    timer: StepTimer | None = None,
) -> tuple[DepthCrop, ViewFrames, np.ndarray]:
    """What the depth camera sees of the mesh at these poses: noisy depth crops, the object-frame clouds and
    the canonical-to-object transforms. The grasps stage observes its scenes through this same function."""
    timer = timer or StepTimer()
    shadows = s.noise == "kinect_v1" and s.kinect.projector_shadows  # part of the Kinect model only
    crop = render_depth(scene, s.camera, rotations, translations, mesh_scale, shadows)
    timer.lap("ray_cast")
    crop.depth = apply_noise(crop.depth, crop.theta, s.camera, s.noise, s.kinect, rng)
    timer.lap("noise")
    frames = make_clouds(crop, s.camera, s, 1.0 / UNIT_BOX_MARGIN / mesh_scale, translations, rng)
    to_object = canonical_to_object(rotations, mesh_scale, translations, frames)
    timer.lap("cloud")
    return crop, frames, to_object


def label_views(
    vertices: np.ndarray,
    faces: np.ndarray,
    mesh_scale: float,
    s: ViewSettings,
    rng: np.random.Generator,
    timer: StepTimer | None = None,
) -> tuple[dict[str, np.ndarray], DepthCrop, np.ndarray]:
    """All views of one catalog mesh (canonical vertices, longest side 1, `mesh_scale` metres per unit).

    Returns the shard columns (without the mesh's identity columns), the depth crops for logging, and the
    canonical-to-object transforms [V, 4, 4].
    """
    timer = timer or StepTimer()
    radius = float(np.linalg.norm(vertices, axis=1).max()) * mesh_scale
    nearest = s.distance_range[0] if s.distance_range else s.distance
    if radius >= nearest - s.camera.min_depth:
        raise UnusableMesh(
            f"object too large for the camera: bounding radius {radius:.3f} m at views.distance {nearest} m"
        )
    scene = MeshScene(vertices, faces)
    tm = trimesh.Trimesh(vertices, faces, process=False)
    rotations = random_rotations(s.views, rng)
    # drawn only when asked, so that runs without a range keep their random stream (and their shards)
    distances = rng.uniform(*s.distance_range, s.views) if s.distance_range else np.full(s.views, s.distance)
    timer.lap("setup")
    translations = object_translations(distances, s.views)
    crop, frames, to_object = observe(scene, mesh_scale, rotations, translations, s, rng, timer)
    queries = sample_sdf_queries(tm, to_object, s, rng)
    sdf = label_sdf(scene, queries, to_object)
    timer.lap("sdf")
    occupancy = occupancy_grids(scene, tm, to_object, s.winding_grid, rng)
    timer.lap("occupancy")
    columns = {
        "points": frames.points,
        "extent": frames.extent,
        "center": frames.center,
        "scale": frames.scale,
        "rotation": rotations,
        "distance": distances,
        "sdf_points": queries,
        "sdf": sdf,
        "occupancy": occupancy,
        "cloud_pixels": frames.cloud_pixels,
        "valid": frames.valid,
        "view_index": np.arange(s.views),
    }
    return columns, crop, to_object
