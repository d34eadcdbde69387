"""Per-shard seeds: a function of (pipeline seed, stage, shard index) only, whoever runs the shard."""

import hashlib


def shard_seed(pipeline_seed: int, stage: str, index: int) -> int:
    """A 63-bit seed (fits an int64 HDF5 attribute) for one shard."""
    digest = hashlib.sha256(f"recon-grasp:{pipeline_seed}:{stage}:{index}".encode()).digest()
    return int.from_bytes(digest[:8], "big") >> 1
