import os
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest

from recongen.store.records import (
    ShardRecord,
    done_shard_paths,
    partial_path,
    remove_stale_partials,
    sha256_file,
    write_record,
)
from recongen.store.schema import SCHEMA_VERSION
from recongen.store.shards import SchemaError, ShardFile, StageReader, write_shard


def mesh_columns(n_vertices: int = 8) -> dict:
    rng = np.random.default_rng(0)
    return {
        "mesh_id": ["src/a"],
        "source": ["src"],
        "split": ["train"],
        "mesh_file": ["/x/a.obj"],
        "source_file": ["/x/a.obj"],
        "file_to_canonical": np.eye(4)[None],
        "scale": [0.1],
        "extents": np.ones((1, 3)),
        "volume": [1e-3],
        "volume_from_hull": [False],
        "area": [0.06],
        "watertight": [True],
        "winding_consistent": [True],
        "vertex_count": [n_vertices],
        "face_count": [2],
        "vertex_start": [0],
        "face_start": [0],
        "vertices": rng.random((n_vertices, 3)),
        "faces": np.array([[0, 1, 2], [2, 3, 4]]),
    }


ATTRS = {"shard_index": 0, "seed": 7, "pipeline_hash": "abc"}


def test_round_trip_with_attributes(tmp_path: Path) -> None:
    path = tmp_path / "shard-00000.h5"
    assert write_shard(path, "meshes", ATTRS, mesh_columns()) == 1
    with ShardFile(path) as shard:
        attrs = shard.attrs
        assert attrs["schema_version"] == SCHEMA_VERSION and attrs["stage"] == "meshes" and attrs["seed"] == 7
        assert "recon_grasp_version" in attrs and attrs["pipeline_hash"] == "abc"
        assert shard["mesh_id"].tolist() == ["src/a"]
        assert shard["vertices"].dtype == np.float32 and shard["faces"].dtype == np.int32
        assert len(shard) == 1
    assert not list(tmp_path.glob("*.partial*"))


def test_same_content_same_bytes(tmp_path: Path) -> None:
    a, b = tmp_path / "a.h5", tmp_path / "b.h5"
    write_shard(a, "meshes", ATTRS, mesh_columns())
    write_shard(b, "meshes", ATTRS, mesh_columns())
    assert sha256_file(a) == sha256_file(b)


def test_schema_is_enforced_on_write(tmp_path: Path) -> None:
    cols = mesh_columns()
    del cols["scale"]
    with pytest.raises(ValueError, match="missing"):
        write_shard(tmp_path / "x.h5", "meshes", ATTRS, cols)
    cols = mesh_columns()
    cols["extents"] = np.ones((1, 4))
    with pytest.raises(ValueError, match="trailing shape"):
        write_shard(tmp_path / "x.h5", "meshes", ATTRS, cols)
    with pytest.raises(ValueError, match="attributes missing"):
        write_shard(tmp_path / "x.h5", "meshes", {"seed": 1}, mesh_columns())
    assert not list(tmp_path.iterdir())


def test_unknown_schema_version_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "shard-00000.h5"
    write_shard(path, "meshes", ATTRS, mesh_columns())
    with h5py.File(path, "a") as f:
        f.attrs["schema_version"] = 99
    with pytest.raises(SchemaError, match="schema_version 99"):
        ShardFile(path)


def test_stage_reader_reads_only_done_shards(tmp_path: Path) -> None:
    for i in range(3):
        path = tmp_path / f"shard-{i:05d}.h5"
        write_shard(path, "meshes", {**ATTRS, "shard_index": i}, mesh_columns(8 + i))
        state = "done" if i != 1 else "failed"
        write_record(tmp_path, ShardRecord(i, state, 1, sha256_file(path), path.stat().st_size))
    assert [p.name for p in done_shard_paths(tmp_path)] == ["shard-00000.h5", "shard-00002.h5"]
    reader = StageReader(tmp_path)
    assert len(reader) == 2
    assert reader.column("vertex_count").tolist() == [8, 10]


def test_a_column_newer_than_a_shard_reads_as_its_stand_in_there(tmp_path: Path) -> None:
    for i in range(2):
        path = tmp_path / f"shard-{i:05d}.h5"
        write_shard(path, "meshes", {**ATTRS, "shard_index": i}, mesh_columns())
        if i == 0:  # written before the column existed
            with h5py.File(path, "a") as f:
                del f["area"]
        write_record(tmp_path, ShardRecord(i, "done", 1, sha256_file(path), path.stat().st_size))
    reader = StageReader(tmp_path)
    read = reader.columns(["area", "scale"], missing={"area": "unknown"})
    assert read["area"].tolist() == ["unknown", 0.06] and read["scale"].tolist() == [0.1, 0.1]
    with pytest.raises(KeyError):
        reader.columns(["area"])


def test_a_dead_writers_partial_file_is_removed_and_a_live_ones_kept(tmp_path: Path) -> None:
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()  # reaped: its pid names no process (pids are not reused this soon)
    host = os.uname().nodename
    stale = tmp_path / f"last.pt.partial-{host}-{dead.pid}"
    live = partial_path(tmp_path / "best.pt")  # this process's own, mid-write
    elsewhere = tmp_path / f"last.pt.partial-another-host-{dead.pid}"  # another host's: not ours to judge
    for p in (stale, live, elsewhere):
        p.write_bytes(b"half a checkpoint")
    remove_stale_partials(tmp_path)
    assert not stale.exists() and live.exists() and elsewhere.exists()
