"""The `grasps` stage: one shard per catalog mesh, its heuristic-planner grasps executed and labelled."""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from pipelines.config import PipelineConfig, config_hash
from pipelines.rundir import RunDir
from pipelines.stage import ShardOutput, ShardSkipped, ShardTask, Stage
from pipelines.stages.views import plan_per_mesh, view_settings
from recongen.catalog import CatalogMesh, read_catalog_shard
from recongen.grasp_planner import plan_grasp
from recongen.grasp_settings import ObjectLoadError, PhysicsSettings
from recongen.mcap_log import McapLog
from recongen.mesh_scene import MeshScene
from recongen.robots import proximal_of
from recongen.scene_camera import PLACEMENTS, look_at, mesh_in_camera, to_camera, to_world
from recongen.shards import write_shard
from recongen.views import observe


def _simulator(physics: PhysicsSettings, mode: str) -> Any:
    """A fresh pybullet world for one shard: a world reused across shards carries their history (body ids,
    contact caches), and the same shard would come out differently on different workers. Imported here:
    pybullet announces itself on stderr at import, which the CLI's one-line errors must not carry."""
    from recongen.grasp_sim import GraspSim

    return GraspSim(physics, mode)


def _pose7(position: np.ndarray, rotation: np.ndarray) -> np.ndarray:
    return np.concatenate([position, Rotation.from_matrix(rotation).as_quat()])


def palm_in_object_frame(
    palm_world: np.ndarray,
    palm_rot: np.ndarray,
    r_wc: np.ndarray,
    eye: np.ndarray,
    center: np.ndarray,
    scale: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Palm position (object-frame units) and rotation in the cloud's object frame (camera axes)."""
    position = (to_camera(palm_world[None], r_wc, eye)[0] - center) * scale
    return position, r_wc.T @ palm_rot


def grasp_config(palm_position: np.ndarray, palm_rotation: np.ndarray, joints: np.ndarray) -> np.ndarray:
    """The 14-D classifier input: palm xyz and roll-pitch-yaw in the object frame, the 8 proximal joints."""
    rpy = Rotation.from_matrix(palm_rotation).as_euler("xyz")
    return np.concatenate([palm_position, rpy, proximal_of(joints)])


def _grasp_mesh(mesh: CatalogMesh, cfg: PipelineConfig, seed: int, log: McapLog) -> dict[str, list[Any]]:
    g, s = cfg.grasps, dataclasses.replace(view_settings(cfg), views=1)
    rng = np.random.default_rng(seed)
    sim = _simulator(g.physics, g.mode)
    try:
        return _attempts(mesh, g, s, sim, rng, log)
    finally:
        sim.close()


def _attempts(
    mesh: CatalogMesh, g: Any, s: Any, sim: Any, rng: np.random.Generator, log: McapLog
) -> dict[str, list[Any]]:
    scene = MeshScene(mesh.vertices, mesh.faces)
    physical = mesh.vertices * mesh.scale
    rows: dict[str, list[Any]] = {}
    combos = [(o, pl) for o in range(g.orientations_per_mesh) for pl in g.placements]
    per_combo = -(-g.grasps_per_mesh // len(combos))
    attempt = 0
    for k, (_, placement) in enumerate(combos):
        if k % len(g.placements) == 0:
            try:
                obj_pos, obj_quat = sim.load_object(physical, mesh.volume, rng.uniform(0, 2 * np.pi))
            except ObjectLoadError as err:
                raise ShardSkipped(str(err), {"mesh_id": mesh.mesh_id}) from None
        eye = PLACEMENTS[placement]
        r_wc = look_at(eye)
        rot, trans = mesh_in_camera(r_wc, eye, obj_pos, obj_quat)
        _, frames, to_object = observe(scene, mesh.scale, rot[None], trans[None], s, rng)
        if frames.cloud_pixels[0] == 0:  # nothing seen, nothing to plan from: said in the log, not invented
            log.log(f"{mesh.mesh_id}: the {placement} camera sees nothing at this pose", "warning")
            continue
        cloud_cam = frames.points[0] / frames.scale[0] + frames.center[0]
        cloud_world = to_world(cloud_cam, r_wc, eye)
        t_ns = attempt * 100_000_000
        log.point_cloud("/object/cloud", cloud_world, "world", t_ns)
        log.frame_transform(
            "/camera/pose", "world", "camera", eye, Rotation.from_matrix(r_wc).as_quat(), t_ns
        )
        for _ in range(per_combo):
            if attempt == g.grasps_per_mesh:
                break
            plan = plan_grasp(cloud_world, eye, g.planner, rng)
            out = sim.attempt(plan.palm_position, plan.palm_quat, plan.joints)
            palm_rot = Rotation.from_quat(plan.palm_quat).as_matrix()
            pos_obj, rot_obj = palm_in_object_frame(
                plan.palm_position, palm_rot, r_wc, eye, frames.center[0], float(frames.scale[0])
            )
            t_ns = attempt * 100_000_000
            log.frame_transform("/grasp/palm", "world", "palm", plan.palm_position, plan.palm_quat, t_ns)
            result = {
                "attempt": attempt,
                "label": int(out.label),
                "lift": out.lift,
                "fingers": out.fingers,
                "face": plan.face,
                "failure": out.reason,
            }
            log.write("/grasp/result", None, result, t_ns)
            row = {
                "mesh_id": mesh.mesh_id,
                "mesh_file": mesh.mesh_file,
                "attempt_index": attempt,
                "placement": placement,
                "points": frames.points[0],
                "extent": frames.extent[0],
                "center": frames.center[0],
                "scale": frames.scale[0],
                "rotation": rot,
                "mesh_to_object": to_object[0] @ mesh.file_to_canonical,
                "cloud_pixels": frames.cloud_pixels[0],
                "camera_pose": _pose7(eye, r_wc),
                "object_pose": np.concatenate([obj_pos, obj_quat]),
                "palm_pose": _pose7(pos_obj, rot_obj),
                "palm_world": np.concatenate([plan.palm_position, plan.palm_quat]),
                "joints": plan.joints,
                "config": grasp_config(pos_obj, rot_obj, plan.joints),
                "label": int(out.label),
                "top_grasp": plan.top,
                "face": plan.face,
                "lift_height": out.lift,
                "finger_contacts": out.fingers,
                "failure": out.reason,
            }
            for key, value in row.items():
                rows.setdefault(key, []).append(value)
            attempt += 1
    return rows


class GraspsStage(Stage):
    name = "grasps"
    ref = "pipelines.stages.grasps:GRASPS"
    requires = ("meshes",)

    def plan(self, cfg: PipelineConfig, run: RunDir) -> list[dict[str, Any]]:
        return plan_per_mesh(run)

    def run_shard(self, cfg: PipelineConfig, run: RunDir, task: ShardTask) -> ShardOutput:
        (mesh,) = read_catalog_shard(run.shard_path("meshes", task.spec["mesh_shard"]))
        if mesh.scale > cfg.grasps.max_size:
            raise ShardSkipped(
                f"too large to grasp: {mesh.scale:.2f} m > grasps.max_size", {"mesh_id": mesh.mesh_id}
            )
        with McapLog(run.log_path(self.name, task.index)) as log:
            rows = _grasp_mesh(mesh, cfg, task.seed, log)
            if not rows:
                raise ShardSkipped("the camera saw nothing of the object", {"mesh_id": mesh.mesh_id})
            labels = np.array(rows["label"])
            log.log(f"{mesh.mesh_id}: {labels.sum()} of {len(labels)} grasps lifted the object", t_ns=0)
        attrs = {
            "shard_index": task.index,
            "seed": task.seed,
            "pipeline_hash": config_hash(cfg),
            "mesh_shard": task.spec["mesh_shard"],
            "mode": cfg.grasps.mode,
            "palm_pose_frame": "the cloud's object frame (camera axes, xyz in object units), quaternion xyzw",
            "config_layout": "palm x y z, roll pitch yaw (extrinsic xyz), joints 0 1 4 5 8 9 12 13",
            **cfg.grasps.physics.attrs(),
            **{f"planner_{k}": v for k, v in cfg.grasps.planner.__dict__.items()},
            **view_settings(cfg).camera.attrs(),
            "noise": cfg.views.noise,
        }
        write_shard(run.shard_path(self.name, task.index), self.name, attrs, rows)
        return ShardOutput(len(labels), {"mesh_id": mesh.mesh_id, "successes": int(labels.sum())})


GRASPS = GraspsStage()
