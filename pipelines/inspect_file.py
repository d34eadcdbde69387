"""Summaries of one output file for `recon-grasp inspect`: an HDF5 shard or an MCAP log."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from pipelines.errors import BadInput
from recongen.store.mcap_log import summarize_mcap
from recongen.store.shards import SchemaError, ShardFile


def describe_shard(path: Path) -> dict[str, Any]:
    with ShardFile(path) as shard:
        return {"kind": "hdf5 shard", "rows": len(shard), "attrs": shard.attrs, "datasets": shard.datasets()}


def describe_file(path: str | Path) -> dict[str, Any]:
    path = Path(path)
    if path.is_dir():
        raise BadInput(f"{path} is a directory; inspect takes one .h5 shard or .mcap log")
    if not path.is_file():
        raise BadInput(f"no such file: {path}")
    try:
        if path.suffix == ".h5":
            return describe_shard(path)
        if path.suffix == ".mcap":
            return {"kind": "mcap log", **summarize_mcap(path)}
    except SchemaError as err:
        raise BadInput(str(err)) from None
    except Exception as err:  # h5py and mcap raise their own types for damaged files
        raise BadInput(f"{path}: cannot be read ({type(err).__name__}: {err})".splitlines()[0]) from None
    raise BadInput(f"{path}: inspect reads .h5 shards and .mcap logs")
