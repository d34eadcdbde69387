"""The `meshes` stage: one shard per source mesh, repaired and canonicalised, or skipped with the reason."""

from __future__ import annotations

import json
from dataclasses import asdict
from functools import cache
from typing import Any

import numpy as np

from pipelines.config.loader import build
from pipelines.config.schema import MeshesConfig, MeshSource, PipelineConfig
from pipelines.engine.rundir import RunDir
from pipelines.engine.stage import ShardOutput, ShardSkipped, ShardTask, Stage, shard_attrs
from pipelines.errors import BadInput
from recongen.meshes.catalog import resize_of, split_of
from recongen.meshes.sources import MeshEntry, SourceError, discover_builtin, discover_dir
from recongen.store.mcap_log import McapLog
from recongen.store.shards import write_shard


def _source_entries(src: MeshSource) -> list[MeshEntry]:
    if src.kind == "builtin":
        entries = discover_builtin(src.path, src.name or "builtin")
    else:
        entries = discover_dir(src.path, src.name, src.unit_scale)
    return entries[: src.limit] if src.limit else entries


@cache
def _discover(meshes_json: str) -> tuple[MeshEntry, ...]:
    """Every mesh of every source with its split; cached so check() and plan() scan folders once."""
    cfg: MeshesConfig = build(MeshesConfig, json.loads(meshes_json), "meshes.")
    seen: dict[str, str] = {}
    out = []
    for i, src in enumerate(cfg.sources):
        try:
            entries = _source_entries(src)
        except SourceError as err:
            raise BadInput(f"meshes.sources[{i}]: {err}") from None
        for e in entries:
            if e.mesh_id in seen:
                raise BadInput(
                    f"meshes.sources[{i}]: mesh id {e.mesh_id!r} also comes from another source; "
                    f"give the sources distinct names"
                )
            seen[e.mesh_id] = e.source
            split = src.split if src.split != "auto" else split_of(e.mesh_id, cfg.split.train, cfg.split.val)
            to_physical = np.array(e.file_to_physical)
            if src.resize:  # about the file's origin: canonicalising centres the mesh anyway
                to_physical[:3] *= resize_of(e.mesh_id, *src.resize)
            physical = tuple(map(tuple, to_physical.tolist()))
            out.append(MeshEntry(**{**e.to_json(), "split": split, "file_to_physical": physical}))
    return tuple(out)


def discover(cfg: PipelineConfig) -> tuple[MeshEntry, ...]:
    return _discover(json.dumps(asdict(cfg.meshes), sort_keys=True))


class MeshesStage(Stage):
    name = "meshes"
    ref = "pipelines.stages.meshes:MESHES"

    def check(self, cfg: PipelineConfig) -> None:
        discover(cfg)

    def plan(self, cfg: PipelineConfig, run: RunDir) -> list[dict[str, Any]]:
        return [e.to_json() for e in discover(cfg)]

    def run_shard(self, cfg: PipelineConfig, run: RunDir, task: ShardTask) -> ShardOutput:
        from recongen.meshes.repair import (  # trimesh: workers only
            UnusableMesh,
            canonicalize,
            surface_samples,
        )

        entry = MeshEntry.from_json(task.spec)
        where = {"mesh_id": entry.mesh_id, "file": entry.source_file}
        if entry.problem:
            raise ShardSkipped(entry.problem, where)
        try:
            mesh = canonicalize(entry.mesh_file, np.array(entry.file_to_physical), cfg.meshes.max_faces)
        except UnusableMesh as err:
            raise ShardSkipped(str(err), where) from None
        with McapLog(run.log_path(self.name, task.index)) as log:
            log.point_cloud(
                "/object/cloud", surface_samples(mesh, cfg.meshes.surface_samples, task.seed), "object"
            )
            log.log(
                f"{entry.mesh_id}: {len(mesh.faces)} faces, watertight={mesh.watertight}, "
                f"scale={mesh.scale:.4f} m"
            )
        columns = {
            "mesh_id": [entry.mesh_id],
            "source": [entry.source],
            "split": [entry.split],
            "mesh_file": [entry.mesh_file],
            "source_file": [entry.source_file],
            "file_to_canonical": mesh.file_to_canonical[None],
            "scale": [mesh.scale],
            "extents": mesh.extents[None],
            "volume": [mesh.volume],
            "volume_from_hull": [mesh.volume_from_hull],
            "area": [mesh.area],
            "watertight": [mesh.watertight],
            "winding_consistent": [mesh.winding_consistent],
            "vertex_count": [len(mesh.vertices)],
            "face_count": [len(mesh.faces)],
            "vertex_start": [0],
            "face_start": [0],
            "vertices": mesh.vertices,
            "faces": mesh.faces,
        }
        attrs = {
            **shard_attrs(cfg, task),
            "max_faces": cfg.meshes.max_faces,
            "frame": "canonical: centred on the bounding box, longest side 1; physical = canonical * scale",
        }
        write_shard(run.shard_path(self.name, task.index), self.name, attrs, columns)
        return ShardOutput(1, {**where, "faces": len(mesh.faces), "watertight": mesh.watertight})


MESHES = MeshesStage()
