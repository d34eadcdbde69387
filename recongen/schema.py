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
    shape: tuple[int, ...] = ()
    """Trailing shape after the row axis."""
    ragged: bool = False
    """Concatenated over rows (its own length), indexed by a start column, rather than one entry per row."""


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
        if col.dtype != "str" and tuple(arr.shape[1:]) != col.shape:
            raise ValueError(f"{stage}.{name}: trailing shape {tuple(arr.shape[1:])}, expected {col.shape}")
    return rows.pop()
