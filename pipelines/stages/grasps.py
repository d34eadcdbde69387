"""The `grasps` stage: one shard per catalog mesh, its heuristic-planner grasps executed and labelled."""

from __future__ import annotations

from typing import Any

import numpy as np

from pipelines.config.schema import PipelineConfig
from pipelines.engine.rundir import RunDir
from pipelines.engine.stage import ShardOutput, ShardSkipped, ShardTask, Stage, shard_attrs
from pipelines.stages.views import plan_per_mesh, view_settings
from recongen.grasps.settings import ObjectLoadError
from recongen.meshes.catalog import CatalogMesh, read_catalog_shard
from recongen.store.mcap_log import McapLog
from recongen.store.shards import write_shard


def graspable_mesh(cfg: PipelineConfig, run: RunDir, task: ShardTask) -> CatalogMesh:
    """The shard's catalog mesh; skipped (with the reason) when it is too large for the Allegro."""
    (mesh,) = read_catalog_shard(run.shard_path("meshes", task.spec["mesh_shard"]))
    if mesh.scale > cfg.grasps.max_size:
        raise ShardSkipped(
            f"too large to grasp: {mesh.scale:.2f} m > grasps.max_size", {"mesh_id": mesh.mesh_id}
        )
    return mesh


class GraspsStage(Stage):
    name = "grasps"
    ref = "pipelines.stages.grasps:GRASPS"
    requires = ("meshes",)

    def plan(self, cfg: PipelineConfig, run: RunDir) -> list[dict[str, Any]]:
        return plan_per_mesh(run)

    def run_shard(self, cfg: PipelineConfig, run: RunDir, task: ShardTask) -> ShardOutput:
        from recongen.grasps.collect import GraspCollection, collect_grasps  # pybullet: in the workers only

        mesh = graspable_mesh(cfg, run, task)
        g, sensor = cfg.grasps, view_settings(cfg)
        collection = GraspCollection(
            g.grasps_per_mesh,
            g.orientations_per_mesh,
            tuple(g.placements),
            g.mode,
            g.physics,
            g.planner,
            sensor,
            g.executions,
            (g.nudge[0], g.nudge[1]),
        )
        with McapLog(run.log_path(self.name, task.index)) as log:
            try:
                rows = collect_grasps(mesh, collection, task.seed, log)
            except ObjectLoadError as err:
                raise ShardSkipped(str(err), {"mesh_id": mesh.mesh_id}) from None
            if not rows:  # which of the two: the shard's log says, pose by pose
                least = sensor.min_cloud_points
                why = (
                    f"no attempt: the camera saw fewer than {least} pixels of the object at every pose, or "
                    "every plan was out of the arm's reach or into the table"
                )
                raise ShardSkipped(why, {"mesh_id": mesh.mesh_id})
            labels = np.array(rows["label"])
            log.log(f"{mesh.mesh_id}: {labels.sum()} of {len(labels)} grasps lifted the object", t_ns=0)
        attrs = {
            **shard_attrs(cfg, task),
            "mode": cfg.grasps.mode,
            "executions": g.executions,
            "nudge": list(g.nudge),
            "palm_pose_frame": "the cloud's object frame (camera axes, xyz in object units), quaternion xyzw",
            "config_layout": "palm x y z, roll pitch yaw (extrinsic xyz), joints 0 1 4 5 8 9 12 13",
            **cfg.grasps.physics.attrs(),
            **{f"planner_{k}": v for k, v in cfg.grasps.planner.__dict__.items()},
            **sensor.camera.attrs(),
            "noise": cfg.views.noise,
        }
        write_shard(run.shard_path(self.name, task.index), self.name, attrs, rows)
        return ShardOutput(len(labels), {"mesh_id": mesh.mesh_id, "successes": int(labels.sum())})


GRASPS = GraspsStage()
