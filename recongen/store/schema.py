"""The versioned HDF5 shard schema: which columns each stage writes, their dtypes and trailing shapes."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

SCHEMA_VERSION = 1
"""Bumped whenever a column or attribute changes meaning; readers refuse versions they do not know."""

KNOWN_VERSIONS = frozenset({1})

REQUIRED_ATTRS = ("schema_version", "stage", "shard_index", "seed", "pipeline_hash", "recon_grasp_version")


@dataclass(frozen=True)
class Column:
    dtype: str
    """numpy dtype name, or 'str' for variable-length UTF-8 strings."""
    shape: tuple[int | None, ...] = ()
    """Trailing shape after the row axis; None where a config sets the size (e.g. points per cloud)."""
    ragged: bool = False
    """Concatenated over rows (its own length), indexed by a start column, rather than one entry per row."""


CLOUD_COLUMNS = {
    "mesh_id": Column("str"),
    "mesh_file": Column("str"),
    "points": Column("float32", (None, 3)),
    "extent": Column("float32", (3,)),
    "center": Column("float32", (3,)),
    "scale": Column("float32"),
    "rotation": Column("float32", (3, 3)),
    "mesh_to_object": Column("float32", (4, 4)),
    "cloud_pixels": Column("int32"),
}
"""An observed cloud in its object frame, as views and grasps both store it."""

STAGE_COLUMNS: dict[str, dict[str, Column]] = {
    # One row per catalog mesh; vertices/faces are concatenated: row i owns
    # vertices[vertex_start[i]: vertex_start[i] + vertex_count[i]], faces likewise (local indices).
    "meshes": {
        "mesh_id": Column("str"),
        "source": Column("str"),
        "split": Column("str"),
        "mesh_file": Column("str"),
        "source_file": Column("str"),
        "file_to_canonical": Column("float64", (4, 4)),
        "scale": Column("float64"),
        "extents": Column("float32", (3,)),
        "volume": Column("float64"),
        "volume_from_hull": Column("bool"),
        "area": Column("float64"),
        "watertight": Column("bool"),
        "winding_consistent": Column("bool"),
        "vertex_count": Column("int64"),
        "face_count": Column("int64"),
        "vertex_start": Column("int64"),
        "face_start": Column("int64"),
        "vertices": Column("float32", (3,), ragged=True),
        "faces": Column("int32", (3,), ragged=True),
    },
    # One row per view; object = (camera - center) * scale, camera = rotation @ mesh + (0, 0, distance).
    "views": {
        **CLOUD_COLUMNS,
        "view_index": Column("int32"),
        "distance": Column("float32"),
        "sdf_points": Column("float32", (None, 3)),
        "sdf": Column("float32", (None,)),
        "occupancy": Column("uint8", (4096,)),
        "valid": Column("bool"),
    },
    # One row per grasp attempt: the cloud the planner saw (object frame as in views), the grasp, the outcome.
    "grasps": {
        **CLOUD_COLUMNS,
        "attempt_index": Column("int32"),
        "placement": Column("str"),
        "camera_pose": Column("float32", (7,)),
        "object_pose": Column("float32", (7,)),
        "palm_pose": Column("float32", (7,)),
        "palm_world": Column("float32", (7,)),
        "joints": Column("float32", (16,)),
        "config": Column("float32", (14,)),
        "label": Column("uint8"),
        "executions": Column("int32"),
        "successes": Column("int32"),
        "top_grasp": Column("bool"),
        "face": Column("str"),
        "lift_height": Column("float32"),
        "finger_contacts": Column("int32"),
        "failure": Column("str"),
    },
    # One row per simulated trial of a planner: the observation, the plan, its checks and the outcome.
    "trials": {
        **CLOUD_COLUMNS,
        "trial_index": Column("int32"),
        "orientation": Column("int32"),
        "placement": Column("str"),
        "method": Column("str"),
        "camera_pose": Column("float32", (7,)),
        "object_pose": Column("float32", (7,)),
        "arm_joints": Column("float32", (7,)),
        "hand_joints": Column("float32", (16,)),
        "accepted": Column("bool"),
        "probability": Column("float32"),
        "cost": Column("float32"),
        "log_prior": Column("float32"),
        "seeds_tried": Column("int32"),
        "planning_seconds": Column("float32"),
        "rehearsal": Column("str"),  # '' lifted in rehearsal, else why not; 'off'[: why none could]
        "predicted_clearance": Column("float32"),
        "table_clearance": Column("float32"),
        "penetrates": Column("bool"),
        "penetration_depth": Column("float32"),
        "path_collides": Column("bool"),
        "path_collision_at": Column("float32"),
        "success": Column("bool"),
        "lift_height": Column("float32"),
        "finger_contacts": Column("int32"),
        "failure": Column("str"),
    },
}


def check_columns(stage: str, columns: dict[str, np.ndarray]) -> int:
    """Validate a shard's columns against the schema of its stage; returns the row count."""
    spec = STAGE_COLUMNS.get(stage)
    if spec is None:
        raise KeyError(f"no schema for stage {stage!r}")
    missing = sorted(set(spec) - set(columns))
    extra = sorted(set(columns) - set(spec))
    if missing or extra:
        raise ValueError(f"{stage} shard columns: missing {missing}, unexpected {extra}")
    rows = {len(columns[k]) for k, c in spec.items() if not c.ragged}
    if len(rows) != 1:
        raise ValueError(f"{stage} shard columns disagree on the row count: {sorted(rows)}")
    for name, col in spec.items():
        arr = columns[name]
        shape = tuple(arr.shape[1:])
        if col.dtype != "str" and (
            len(shape) != len(col.shape)
            or any(want is not None and got != want for got, want in zip(shape, col.shape, strict=True))
        ):
            raise ValueError(f"{stage}.{name}: trailing shape {shape}, expected {col.shape}")
    return rows.pop()
