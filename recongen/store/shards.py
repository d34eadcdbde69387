"""HDF5 shard writer and readers, with the attributes and columns of `schema.py`."""

from __future__ import annotations

import io
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from recongen import __version__
from recongen.store.records import atomic_output, done_shard_paths
from recongen.store.schema import KNOWN_VERSIONS, REQUIRED_ATTRS, SCHEMA_VERSION, STAGE_COLUMNS, check_columns

# gzip 1 with byte shuffle: close to gzip 9's size at a fraction of its write time. Per-view float rows (noisy
# clouds, SDF points and values) barely compress, so they are stored raw. Measured by benchmarks/storage.py
# (docs/experiments.md, "HDF5 compression choice").
COMPRESSION: dict[str, Any] = {"compression": "gzip", "compression_opts": 1, "shuffle": True}

# Rows at least this large get a chunk each, so a DataLoader reading one sample decompresses one chunk.
ROW_CHUNK_BYTES = 4096


class SchemaError(ValueError):
    """A shard this reader cannot read: an unknown schema version or missing attributes."""


def _dataset_kwargs(arr: np.ndarray) -> dict[str, Any]:
    if arr.size == 0:
        return {}
    row_bytes = arr.itemsize * int(np.prod(arr.shape[1:], dtype=np.int64)) if arr.ndim > 1 else arr.itemsize
    big_rows = arr.ndim > 1 and row_bytes >= ROW_CHUNK_BYTES
    if arr.dtype.kind == "f" and big_rows:
        return {"chunks": (1, *arr.shape[1:])}
    return {"chunks": (1, *arr.shape[1:]) if big_rows else True, **COMPRESSION}


def write_shard(path: Path, stage: str, attrs: Mapping[str, Any], columns: Mapping[str, Any]) -> int:
    """Write one shard atomically (temporary file, fsync, rename); returns its row count."""
    arrays = {k: _as_array(stage, k, v) for k, v in columns.items()}
    rows = check_columns(stage, arrays)
    all_attrs = {
        "schema_version": SCHEMA_VERSION,
        "stage": stage,
        "recon_grasp_version": __version__,
        **attrs,
    }
    missing = [a for a in REQUIRED_ATTRS if a not in all_attrs]
    if missing:
        raise ValueError(f"shard attributes missing: {missing}")
    # The file is built in memory and written by Python: HDF5 writing to disk itself fails on a full disk in
    # its deallocators, where it can only print tracebacks; Python raises one OSError that names the file.
    image = io.BytesIO()
    with h5py.File(image, "w") as f:
        for key, value in all_attrs.items():
            f.attrs[key] = value
        for name, arr in arrays.items():
            # track_times=False keeps the file's bytes a function of its content, so checksums repeat.
            f.create_dataset(name, data=arr, track_times=False, **_dataset_kwargs(arr))
    with atomic_output(path) as tmp:
        tmp.write_bytes(image.getbuffer())
    return rows


def _as_array(stage: str, name: str, value: Any) -> np.ndarray:
    col = STAGE_COLUMNS[stage].get(name)
    if col is not None and col.dtype == "str":
        return np.array([str(v) for v in value], dtype=h5py.string_dtype())
    dtype = col.dtype if col is not None else None
    return np.asarray(value, dtype=dtype)


class ShardFile:
    """One shard opened for reading; refuses schema versions this code does not know."""

    def __init__(self, path: Path | str):
        self.path = Path(path)
        self._f = h5py.File(self.path, "r")
        version = self._f.attrs.get("schema_version")
        if version is None or int(version) not in KNOWN_VERSIONS:
            self._f.close()
            raise SchemaError(
                f"{self.path}: schema_version {version} is not one this recon-grasp reads "
                f"({sorted(KNOWN_VERSIONS)}); use the recon-grasp version that wrote it"
            )
        self.stage = str(self._f.attrs["stage"])

    @property
    def attrs(self) -> dict[str, Any]:
        return {k: _plain(v) for k, v in self._f.attrs.items()}

    def keys(self) -> list[str]:
        return list(self._f.keys())

    def __getitem__(self, name: str) -> np.ndarray:
        data = self._f[name]
        if h5py.check_string_dtype(data.dtype) is not None:
            return data.asstr()[()]
        return data[()]

    def datasets(self) -> dict[str, dict[str, Any]]:
        """Name -> shape, dtype ('str' for strings) and compression of every dataset."""
        out = {}
        for name, ds in self._f.items():
            dtype = "str" if h5py.check_string_dtype(ds.dtype) is not None else str(ds.dtype)
            out[name] = {"shape": list(ds.shape), "dtype": dtype, "compression": ds.compression or "none"}
        return out

    def __len__(self) -> int:
        spec = STAGE_COLUMNS.get(self.stage, {})
        row_cols = [k for k, c in spec.items() if not c.ragged and k in self._f]
        return int(self._f[row_cols[0]].shape[0]) if row_cols else 0

    def close(self) -> None:
        self._f.close()

    def __enter__(self) -> ShardFile:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _plain(value: Any) -> Any:
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    return value


class StageReader:
    """All done shards of one stage directory (e.g. runs/x/meshes), in shard order."""

    def __init__(self, stage_dir: Path | str):
        self.stage_dir = Path(stage_dir)
        self.paths = done_shard_paths(self.stage_dir)

    def __len__(self) -> int:
        return len(self.paths)

    def __iter__(self) -> Iterator[ShardFile]:
        for path in self.paths:
            with ShardFile(path) as shard:
                yield shard

    def column(self, name: str) -> np.ndarray:
        """One row column concatenated over every done shard."""
        return self.columns([name])[name]

    def columns(self, names: list[str], missing: dict[str, Any] | None = None) -> dict[str, np.ndarray]:
        """Several row columns, each concatenated over every done shard, opening each shard once; a column
        named in `missing` is that value on every row of a shard written before the column existed."""
        missing = missing or {}
        parts: dict[str, list[np.ndarray]] = {n: [] for n in names}
        for shard in self:
            present = set(shard.keys()) if missing else set()
            for n in names:
                absent = n in missing and n not in present
                parts[n].append(np.full(len(shard), missing[n], dtype=object) if absent else shard[n])
        return {n: np.concatenate(p) if p else np.empty(0) for n, p in parts.items()}
