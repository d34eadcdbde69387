"""The `views` stage: one shard per catalog mesh, its views rendered, noised, back-projected and labelled."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from pipelines.config.schema import PipelineConfig, volume_of
from pipelines.engine.rundir import RunDir
from pipelines.engine.stage import ShardOutput, ShardSkipped, ShardTask, Stage, shard_attrs
from recongen.meshes.catalog import read_catalog_shard
from recongen.sensors.camera import CAMERAS
from recongen.store.mcap_log import McapLog
from recongen.store.records import read_record, record_indices
from recongen.store.shards import write_shard
from recongen.views.settings import ViewSettings

if TYPE_CHECKING:
    from recongen.views.depth import DepthCrop


def view_settings(cfg: PipelineConfig, split: str = "") -> ViewSettings:
    """The sensor and labelling settings; a training-split mesh's views take `views.train_distance`."""
    v = cfg.views
    ranged = split == "train" and bool(v.train_distance)
    return ViewSettings(
        views=v.views_per_mesh,
        points=v.points_per_cloud,
        sdf_points=v.sdf_points,
        distance=v.distance,
        distance_range=tuple(v.train_distance) if ranged else None,  # type: ignore[arg-type]
        camera=CAMERAS[v.camera],
        noise=v.noise,
        kinect=v.kinect,
        cloud_sampling=v.cloud_sampling,
        min_cloud_points=v.min_cloud_points,
        sdf_near_fractions=tuple(v.sdf_near_fractions),  # type: ignore[arg-type]
        sdf_near_variances=tuple(v.sdf_near_variances),  # type: ignore[arg-type]
        volume=volume_of(cfg),
        winding_grid=v.winding_grid,
    )


def _log_views(
    path: Any, columns: dict[str, np.ndarray], crop: DepthCrop, s: ViewSettings, every: int, mesh_id: str
) -> None:
    """Every k-th view: full depth image, the cloud in metres in the camera frame, the mesh pose."""
    from scipy.spatial.transform import Rotation

    with McapLog(path) as log:
        for i in range(0, s.views, every):
            t_ns = i * 100_000_000  # views 0.1 s apart, so playback steps through them
            log.depth_image("/camera/depth", crop.full_frame(i, s.camera), "camera", t_ns)
            cloud = columns["points"][i] / columns["scale"][i] + columns["center"][i]
            log.point_cloud("/object/cloud", cloud, "camera", t_ns)
            quat = Rotation.from_matrix(columns["rotation"][i]).as_quat()
            log.frame_transform(
                "/camera/pose", "camera", "mesh", np.array([0.0, 0.0, columns["distance"][i]]), quat, t_ns
            )
        invalid = int((~columns["valid"]).sum())
        log.log(f"{mesh_id}: {s.views} views, {invalid} with fewer than {s.min_cloud_points} points", t_ns=0)


def plan_per_mesh(run: RunDir) -> list[dict[str, Any]]:
    """One shard per done catalog mesh, in catalog order."""
    meshes_dir = run.stage_dir("meshes")
    shards = []
    for i in record_indices(meshes_dir):
        rec = read_record(meshes_dir, i)
        if rec is not None and rec.state == "done":
            shards.append({"mesh_shard": i, "mesh_id": rec.details.get("mesh_id", "")})
    return shards


class ViewsStage(Stage):
    name = "views"
    ref = "pipelines.stages.views:VIEWS"
    requires = ("meshes",)

    def plan(self, cfg: PipelineConfig, run: RunDir) -> list[dict[str, Any]]:
        return plan_per_mesh(run)

    def run_shard(self, cfg: PipelineConfig, run: RunDir, task: ShardTask) -> ShardOutput:
        from recongen.meshes.repair import UnusableMesh  # Open3D, trimesh and scipy: in the workers only
        from recongen.timing import StepTimer
        from recongen.views.labelling import label_views

        (mesh,) = read_catalog_shard(run.shard_path("meshes", task.spec["mesh_shard"]))
        s = view_settings(cfg, mesh.split)
        timer = StepTimer()
        try:
            columns, crop, to_object = label_views(
                mesh.vertices, mesh.faces, mesh.scale, s, np.random.default_rng(task.seed), timer
            )
        except UnusableMesh as err:
            raise ShardSkipped(str(err), {"mesh_id": mesh.mesh_id}) from None
        n = s.views
        columns["mesh_id"] = [mesh.mesh_id] * n
        columns["mesh_file"] = [mesh.mesh_file] * n
        columns["mesh_to_object"] = to_object @ mesh.file_to_canonical
        _log_views(run.log_path(self.name, task.index), columns, crop, s, cfg.views.log_every, mesh.mesh_id)
        attrs = {
            **shard_attrs(cfg, task),
            **s.attrs(),
        }
        timer.lap("log")
        write_shard(run.shard_path(self.name, task.index), self.name, attrs, columns)
        timer.lap("write")
        invalid = int((~columns["valid"]).sum())
        seconds = {k: round(v, 4) for k, v in timer.seconds.items()}
        return ShardOutput(n, {"mesh_id": mesh.mesh_id, "invalid_views": invalid, "step_seconds": seconds})


VIEWS = ViewsStage()
