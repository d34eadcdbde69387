"""Factories for tiny real data: mesh folders in the YCB and Grasp Database layouts, bad files, runs."""

from __future__ import annotations

import shutil
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
import trimesh

from tests.http_host import Host, serving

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


def recon_grasp_here(*args: str) -> subprocess.CompletedProcess[str]:
    """Run the CLI in this process (typer's runner): for messages and exit codes, where starting a fresh
    interpreter would cost seconds and show nothing more."""
    from typer.testing import CliRunner

    from cli import app

    result = CliRunner().invoke(app, list(args))
    return subprocess.CompletedProcess(args, result.exit_code, result.stdout, result.stderr)


def tiny_pipeline(folder: Path) -> list[str]:
    """Six boxes written to `folder` and the `--set` overrides of a tiny pipeline over them (3 train, rest
    val/test): 3 views and 6 grasps per box (3 on each of two clouds, one per camera), 128-point clouds."""
    for i in range(6):
        write_mesh(folder / f"box{i}.obj", trimesh.creation.box((0.04 + 0.01 * i, 0.05, 0.07)))
    return [
        f'meshes.sources=[{{kind="dir", path="{folder}"}}]',
        "meshes.split={train=0.5, val=0.25, test=0.25}",
        "views.views_per_mesh=3", "views.points_per_cloud=128", "views.sdf_points=300",
        "views.winding_grid=24", "grasps.grasps_per_mesh=6", "grasps.orientations_per_mesh=1",
        "views.log_every=3",
    ]  # fmt: skip


@pytest.fixture(scope="session")
def tiny_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A generated run of the tiny pipeline, shared by the training tests, which must not write into it
    (they train into their own copies)."""
    from pipelines.jobs.generate import ExecOptions, generate

    root = tmp_path_factory.mktemp("data")
    sets = tiny_pipeline(root / "objs")
    assert generate("quickstart", root / "run", sets, None, ExecOptions(workers=2)).exit_code == 0
    return root / "run"


def copy_run(run: Path, dest: Path) -> Path:
    """A private copy of a generated run (its shards and config, no models), for a test that trains."""
    shutil.copytree(run, dest, ignore=shutil.ignore_patterns("models", ".lock*"))
    return dest


def builtin_set(limit: int) -> list[str]:
    return [f'meshes.sources=[{{kind="builtin", path="random_urdfs", limit={limit}}}]']


def arrays_of(path: Path) -> dict[str, np.ndarray]:
    from recongen.store.shards import ShardFile

    with ShardFile(path) as shard:
        return {k: shard[k] for k in shard.keys()}  # noqa: SIM118 - ShardFile is not a dict


@pytest.fixture
def ycb_host() -> Iterator[tuple[Host, str]]:
    """A local stand-in for the YCB archive host (`tests/http_host.py`) and its base URL."""
    with serving() as served:
        yield served
