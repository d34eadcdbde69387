"""The `reconstruct` job: a trained run's PointSDF mesh of the object in a user's depth frame or cloud,
written in metres in the input's frame (the world frame of `--camera-pose`, else the camera's)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from pipelines.config.schema import volume_of
from pipelines.engine.rundir import RunDir
from pipelines.errors import BadInput, storage_faults
from pipelines.jobs.train import require_models
from recongen.sensors.camera import CAMERAS
from recongen.sensors.depth_frames import FrameError, Intrinsics, depth_to_points, read_depth, segment_object
from recongen.store.records import atomic_output


@dataclass(frozen=True)
class SensorInput:
    """One of: a depth image with its intrinsics, or a cloud file; and the camera's pose."""

    depth: Path | None = None
    intrinsics: str | None = None
    depth_scale: float = 0.001
    cloud: Path | None = None
    camera_pose: Path | None = None
    object_index: int = 0


def read_pose(path: Path | None) -> np.ndarray:
    """4x4 camera-to-world from a text file of 16 numbers (identity without one); refused unless rigid."""
    if path is None:
        return np.eye(4)
    try:
        pose = np.loadtxt(path, dtype=np.float64).reshape(4, 4)
    except (OSError, ValueError) as err:
        raise BadInput(f"--camera-pose {path}: a text file of a 4x4 matrix ({type(err).__name__})") from None
    r = pose[:3, :3]
    rigid = np.allclose(r @ r.T, np.eye(3), atol=1e-4) and np.linalg.det(r) > 0
    if not rigid or not np.allclose(pose[3], [0, 0, 0, 1]):
        raise BadInput(f"--camera-pose {path}: not a rigid transform (rotation and translation)")
    return pose


def object_points(
    inp: SensorInput, max_depth: float, min_points: int
) -> tuple[np.ndarray, np.ndarray, dict[str, Any]]:
    """The object's points in the output frame, the camera pose, and what the segmentation found."""
    from pipelines.jobs.plan import read_cloud

    if (inp.depth is None) == (inp.cloud is None):
        raise BadInput("give one of --depth FILE (with --intrinsics) or --cloud FILE")
    pose = read_pose(inp.camera_pose)
    try:
        if inp.depth is not None:
            if inp.intrinsics is None:
                raise FrameError("--depth needs --intrinsics fx,fy,cx,cy")
            k = Intrinsics.parse(inp.intrinsics)
            camera = depth_to_points(read_depth(inp.depth, inp.depth_scale), k, max_depth)
            points = camera @ pose[:3, :3].T + pose[:3, 3]
        else:
            points = read_cloud(inp.cloud)  # type: ignore[arg-type]
        seg = segment_object(points, pose[:3, 3], index=inp.object_index)
    except FrameError as err:
        raise BadInput(str(err)) from None
    if len(seg.points) < min_points:
        raise BadInput(
            f"the object has {len(seg.points)} points, fewer than views.min_cloud_points ({min_points})"
        )
    found = {"object_points": len(seg.points), "clusters": seg.clusters, "object_index": seg.index,
             "table_plane": seg.plane.tolist()}  # fmt: skip
    return seg.points, pose, found


def reconstruct(
    run_root: str | Path, inp: SensorInput, out: Path, resolution: int = 128, sdf_out: Path | None = None
) -> dict[str, Any]:
    """Segment, frame, mesh by MISE, write `out` (.ply, metres) and, with `sdf_out`, the SDF grid (.npz)."""
    from recontrain.evaluation.reconstruct import PointSDFField, load_trained
    from recontrain.evaluation.sensor_mesh import frame_sensor_cloud, mesh_in_output, sdf_grid
    from recontrain.training.distributed import pick_device

    run = RunDir(run_root)
    if not run.exists():
        raise BadInput(f"{run.root} is not a recon-grasp run (no pipeline.toml)")
    if resolution < 32 or resolution & (resolution - 1):
        raise BadInput(f"--resolution {resolution}: a power of two, at least 32")
    if out.suffix.lower() != ".ply" or (sdf_out is not None and sdf_out.suffix.lower() != ".npz"):
        raise BadInput("-o takes a .ply file and --sdf a .npz file")
    cfg = run.load_config()
    require_models(run, ("pointsdf",), "reconstruction")
    points, pose, found = object_points(inp, CAMERAS[cfg.views.camera].max_depth, cfg.views.min_cloud_points)
    rng = np.random.default_rng(cfg.run.seed)
    frame = frame_sensor_cloud(points, pose, cfg.views.points_per_cloud, cfg.views.cloud_sampling, rng)
    device = pick_device(cfg.train.device)
    net = load_trained("pointsdf", run.root / "models", device)
    field = PointSDFField(net, frame.points, device)
    mesh = mesh_in_output(field, frame, resolution, volume_of(cfg))  # the field queries without autograd
    if mesh is None:
        raise BadInput("PointSDF found no surface for this object's cloud: nothing was written")
    grid = sdf_grid(field, frame, resolution, volume_of(cfg)) if sdf_out is not None else None
    with storage_faults(out.parent):
        out.parent.mkdir(parents=True, exist_ok=True)
        with atomic_output(out) as tmp:
            tmp.write_bytes(mesh.export(file_type="ply"))
        if sdf_out is not None and grid is not None:
            with atomic_output(sdf_out) as tmp, tmp.open("wb") as f:
                np.savez_compressed(f, **grid)
    return {**found, "faces": len(mesh.faces), "mesh": str(out), "sdf": str(sdf_out) if sdf_out else None}
