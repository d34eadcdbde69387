"""The `plan` job: a grasp by either planner for an object the grasps stage observed, or for a cloud file;
saved under plans/."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from pipelines.engine.rundir import RunDir
from pipelines.errors import BadInput, storage_faults
from pipelines.jobs.train import require_models, require_stage
from pipelines.stages.trials import plan_settings
from recongen.meshes.catalog import read_catalog
from recongen.robots import ALLEGRO_JOINTS
from recongen.sensors.placements import PLACEMENTS
from recongen.store.records import write_json_atomic
from recontrain.planning.observations import grasp_scenes, observation_from_cloud, observation_from_sensor
from recontrain.planning.planners import METHODS, PLANNERS, Planners
from recontrain.planning.synthesis import Plan
from recontrain.planning.trials import penetration
from recontrain.training.distributed import pick_device

if TYPE_CHECKING:  # the reconstruct job imports this module
    from pipelines.jobs.reconstruct import SensorInput

NEEDED = ("pointsdf", "grasp-pointsdf-fixed", "grasp-pointsdf-scratch", "prior")


def _planners(run: RunDir) -> Planners:
    require_models(run, NEEDED, "planning")
    cfg = run.load_config()
    device = pick_device(cfg.train.device)
    return Planners.of_run(run.root / "models", cfg.grasps.planner, cfg.grasps.physics, device)


def _methods(method: str) -> list[str]:
    """'both': the paper's two learned planners; 'all': those and the heuristic."""
    methods = {"both": list(METHODS), "all": list(PLANNERS)}.get(method, [method])
    if any(m not in PLANNERS for m in methods):
        raise BadInput(f"--method {method!r}: one of {', '.join(PLANNERS)}, both or all")
    return methods


def _save(run: RunDir, stem: str, record: dict[str, Any]) -> dict[str, Any]:
    out_dir = run.root / "plans"
    path = out_dir / f"{stem}-{record['method']}.json"
    with storage_faults(out_dir):
        out_dir.mkdir(exist_ok=True)
        write_json_atomic(path, record)
    return {**record, "file": str(path)}


def _record(p: Plan, method: str) -> dict[str, Any]:
    return {
        "method": method, "accepted": p.accepted, "probability": p.probability, "cost": p.cost,
        "log_prior": p.log_prior, "seconds": p.seconds, "seeds_tried": p.seeds_tried,
        "min_object_distance_m": p.min_object_distance, "min_table_distance_m": p.min_table_distance,
        "rehearsal": p.rehearsal,
        "arm_joints": p.q[:7].tolist(),
        "hand_joints": dict(zip(ALLEGRO_JOINTS, p.q[7:].tolist(), strict=True)), "solver": p.diagnostics,
    }  # fmt: skip


def plan(run_root: str | Path, mesh_id: str, method: str = "both", seed: int = 0) -> list[dict[str, Any]]:
    """Plan for the first grasps-stage observation of `mesh_id` with one planner or both; each plan is
    written to plans/<object>-<method>.json and returned."""
    run = RunDir(run_root)
    cfg = run.load_config()
    methods = _methods(method)
    require_stage(run, "grasps", "planning")
    catalog = {m.mesh_id: m for m in read_catalog(run.stage_dir("meshes"))}
    scenes = grasp_scenes(run.stage_dir("grasps"), catalog, {mesh_id})
    if not scenes:
        near = sorted(m for m in catalog if catalog[m].split == "test")[:5]
        raise BadInput(f"no grasps-stage observation of {mesh_id!r}; test objects include {', '.join(near)}")
    scene = scenes[0]
    planners = _planners(run)
    results = []
    for m in methods:
        p = planners.plan(
            m, scene.observation, np.random.default_rng((cfg.run.seed, seed)), plan_settings(cfg)
        )
        depth = penetration(planners, p.q, scene.truth)
        record = {"mesh_id": mesh_id, "attempt_index": scene.attempt, **_record(p, m),
                  "penetration_depth_m": depth,
                  "penetrates_true_object": depth > cfg.grasps.physics.penetration}  # fmt: skip
        results.append(_save(run, mesh_id.replace("/", "_"), record))
    return results


def plan_cloud(
    run_root: str | Path, cloud: str | Path, camera: str, method: str = "both", seed: int = 0
) -> list[dict[str, Any]]:
    """Plan for a user's point cloud (.ply/.pcd/.xyz, world frame: table top z = 0, the arm's base at
    KUKA_BASE) seen from the `camera` placement; saved as plans/<file stem>-<method>.json."""
    run = RunDir(run_root)
    if not run.exists():
        raise BadInput(f"{run.root} is not a recon-grasp run (no pipeline.toml)")
    cfg = run.load_config()
    methods = _methods(method)
    if camera not in PLACEMENTS:
        raise BadInput(f"--camera {camera!r}: one of {', '.join(PLACEMENTS)}")
    world = read_cloud(Path(cloud))
    rng = np.random.default_rng((cfg.run.seed, seed))
    obs = observation_from_cloud(world, camera, cfg.views.points_per_cloud, cfg.views.cloud_sampling, rng)
    planners = _planners(run)
    results = []
    for m in methods:
        p = planners.plan(m, obs, np.random.default_rng((cfg.run.seed, seed)), plan_settings(cfg))
        record = {"cloud": str(cloud), "camera": camera, "points": len(world), **_record(p, m)}
        results.append(_save(run, Path(cloud).stem, record))
    return results


def plan_sensor(
    run_root: str | Path, inp: SensorInput, method: str = "both", seed: int = 0
) -> list[dict[str, Any]]:
    """Plan for the object on the table in a user's depth frame (or scene cloud) `inp` (a `SensorInput`),
    found as `reconstruct` finds it; the camera pose puts it in the robot's world (table top z = 0, the arm's
    base at KUKA_BASE). Saved as plans/<file stem>-<method>.json with the object cluster planned for."""
    from pipelines.jobs.reconstruct import object_points
    from recongen.sensors.camera import CAMERAS

    run = RunDir(run_root)
    cfg = run.load_config()  # refuses a folder that is not a run
    if inp.camera_pose is None:
        raise BadInput(
            "--camera-pose is needed: the camera's pose in the robot's world puts the object there"
        )
    methods = _methods(method)
    points, pose, found = object_points(inp, CAMERAS[cfg.views.camera].max_depth, cfg.views.min_cloud_points)
    rng = np.random.default_rng((cfg.run.seed, seed))
    obs = observation_from_sensor(points, pose[:3, :3], pose[:3, 3], cfg.views.points_per_cloud,
                                  cfg.views.cloud_sampling, rng)  # fmt: skip
    planners = _planners(run)
    source = inp.depth if inp.depth is not None else inp.cloud
    results = []
    for m in methods:
        p = planners.plan(m, obs, np.random.default_rng((cfg.run.seed, seed)), plan_settings(cfg))
        record = {"input": str(source), "camera_pose": pose.tolist(), "object": found, **_record(p, m)}
        results.append(_save(run, Path(source).stem, record))
    return results


def read_cloud(path: Path) -> np.ndarray:
    """[N, 3] finite points of a point-cloud file (.ply, .pcd, or an [N, 3] .npy; or a mesh's vertices);
    BadInput when there are none."""
    if not path.is_file():
        raise BadInput(f"--cloud {path}: no such file")
    if path.suffix.lower() == ".npy":
        try:
            points = np.load(path, allow_pickle=False).astype(np.float64)
        except ValueError as err:
            raise BadInput(f"--cloud {path}: not an [N, 3] array ({err})".splitlines()[0]) from None
        if points.ndim != 2 or points.shape[1] != 3:  # a reshape would scramble [N, 6] xyzrgb or [3, N]
            raise BadInput(f"--cloud {path}: an array of shape {points.shape}, not [N, 3] points")
    else:
        import open3d as o3d  # here: the CLI must start without it

        points = np.asarray(o3d.io.read_point_cloud(str(path)).points, dtype=np.float64)
    points = points[np.isfinite(points).all(1)]
    if len(points) < 10:
        raise BadInput(
            f"--cloud {path}: {len(points)} readable points; need a cloud of the object (.ply, .pcd)"
        )
    return points
