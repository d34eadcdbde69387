"""Factories for tiny real data: mesh folders in the YCB and Grasp Database layouts, bad files, runs."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import trimesh

REPO = Path(__file__).resolve().parents[1]


def write_mesh(path: Path, mesh: trimesh.Trimesh) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    mesh.export(path)
    return path


@pytest.fixture
def ycb_folder(tmp_path: Path) -> Path:
    """Three YCB-style objects: google_16k and tsdf meshes of each (google_16k must win), plus extras."""
    root = tmp_path / "ycb"
    shapes = {
        "002_master_chef_can": trimesh.creation.cylinder(radius=0.05, height=0.14),
        "003_cracker_box": trimesh.creation.box((0.06, 0.16, 0.21)),
        "011_banana": trimesh.creation.capsule(height=0.15, radius=0.02),
    }
    for name, mesh in shapes.items():
        write_mesh(root / name / "google_16k" / "textured.obj", mesh)
        write_mesh(root / name / "google_16k" / "nontextured.ply", mesh)
        write_mesh(root / name / "tsdf" / "textured.obj", mesh.copy().apply_scale(1.01))
    return root


@pytest.fixture
def bad_mesh_folder(tmp_path: Path) -> Path:
    """One good mesh beside an empty file, NaN vertices, a text file named .obj and a zero-area mesh."""
    root = tmp_path / "mixed"
    write_mesh(root / "good_box.obj", trimesh.creation.box((0.05, 0.05, 0.08)))
    (root / "empty.obj").write_text("")
    (root / "nan_vertices.obj").write_text("v nan 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 2 3\nf 1 3 4\n")
    (root / "notes.obj").write_text("These are my notes about meshes, not a mesh.\n")
    (root / "zero_area.obj").write_text("v 0 0 0\nv 0 0 0\nv 0 0 0\nf 1 2 3\n")
    return root


def recon_grasp(*args: str, **kwargs) -> subprocess.CompletedProcess[str]:  # type: ignore[no-untyped-def]
    """Run the CLI as a user would, in a subprocess."""
    cmd = [sys.executable, "-c", "from cli import app; app()", *args]
    return subprocess.run(cmd, capture_output=True, text=True, cwd=REPO, timeout=600, **kwargs)


def builtin_set(limit: int) -> list[str]:
    return [f'meshes.sources=[{{kind="builtin", path="random_urdfs", limit={limit}}}]']


def arrays_of(path: Path) -> dict[str, np.ndarray]:
    from recongen.shards import ShardFile

    with ShardFile(path) as shard:
        return {k: shard[k] for k in shard.keys()}  # noqa: SIM118 - ShardFile is not a dict
