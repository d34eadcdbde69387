"""HDF5 compression for shards: size, write and read time of each filter on shard-shaped data.

Arrays shaped like a views shard (200 views: 1000-point clouds, 3072 SDF points with values, 32^3 packed
occupancy) and a meshes shard (a 20k-face mesh), written with each candidate filter; the choice in
recongen/store/shards.py (COMPRESSION) is the one this measures as the best size for its write time.

    python benchmarks/storage.py
"""

from __future__ import annotations

import recongen  # noqa: F401  (first: pins OpenBLAS's kernels before numpy loads)

# isort: split

import tempfile
import time
from pathlib import Path

import h5py
import numpy as np
import trimesh

CANDIDATES = {
    "none": {},
    "lzf+shuffle": {"compression": "lzf", "shuffle": True},
    "gzip1+shuffle": {"compression": "gzip", "compression_opts": 1, "shuffle": True},
    "gzip4+shuffle": {"compression": "gzip", "compression_opts": 4, "shuffle": True},
    "gzip9+shuffle": {"compression": "gzip", "compression_opts": 9, "shuffle": True},
    "gzip4": {"compression": "gzip", "compression_opts": 4},
}


def views_like(rng: np.random.Generator) -> dict[str, np.ndarray]:
    """Noisy object-frame geometry as float32, like a views shard: points on surfaces, not white noise."""
    sphere = trimesh.creation.icosphere(4)
    surface, _ = trimesh.sample.sample_surface(sphere, 200 * 1000, seed=0)
    points = (surface * 0.5 + rng.normal(0, 0.002, surface.shape)).astype(np.float32).reshape(200, 1000, 3)
    sdf_points = rng.uniform(-0.6, 0.6, (200, 3072, 3)).astype(np.float32)
    sdf = (np.linalg.norm(sdf_points, axis=-1) - 0.5).astype(np.float32)
    occupancy = np.packbits(rng.random((200, 32**3)) < 0.2, axis=1)
    return {"points": points, "sdf_points": sdf_points, "sdf": sdf, "occupancy": occupancy}


def mesh_like() -> dict[str, np.ndarray]:
    mesh = trimesh.creation.icosphere(6)  # 81,920 faces
    return {"vertices": mesh.vertices.astype(np.float32), "faces": mesh.faces.astype(np.int32)}


def measure(
    arrays: dict[str, np.ndarray], opts: dict, folder: Path, row_chunks: bool
) -> tuple[float, float, int]:
    path = folder / "x.h5"
    start = time.perf_counter()
    with h5py.File(path, "w") as f:
        for name, arr in arrays.items():
            chunks = (1, *arr.shape[1:]) if row_chunks and arr.ndim > 1 else (True if opts else None)
            f.create_dataset(name, data=arr, chunks=chunks, **opts)
    write = time.perf_counter() - start
    start = time.perf_counter()
    with h5py.File(path, "r") as f:
        for name in arrays:
            f[name][()]
    return write, time.perf_counter() - start, path.stat().st_size


def main() -> None:
    rng = np.random.default_rng(0)
    datasets = {
        "views shard (200 views)": (views_like(rng), True),
        "meshes shard (82k faces)": (mesh_like(), False),
    }
    with tempfile.TemporaryDirectory() as tmp:
        for title, (arrays, row_chunks) in datasets.items():
            raw = sum(a.nbytes for a in arrays.values())
            print(f"{title}: {raw / 1e6:.1f} MB raw")
            print(f"  {'filter':<15}{'size MB':>9}{'ratio':>7}{'write s':>9}{'read s':>8}")
            for name, opts in CANDIDATES.items():
                write, read, size = measure(arrays, opts, Path(tmp), row_chunks)
                print(f"  {name:<15}{size / 1e6:>9.2f}{raw / size:>7.2f}{write:>9.3f}{read:>8.3f}")
            print("  per column, gzip1+shuffle (ratio, write s):")
            for col, arr in arrays.items():
                write, _, size = measure({col: arr}, CANDIDATES["gzip1+shuffle"], Path(tmp), row_chunks)
                print(f"    {col:<12} {arr.dtype!s:<8} {arr.nbytes / size:6.2f}x {write:7.3f}")


if __name__ == "__main__":
    main()
