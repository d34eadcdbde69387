"""The views stage: labelled views per second, against a naive baseline and the bare kernels, in one run.

Meshes: one built-in mesh (random_urdfs/000, like most of the built-in set) and a bumpy 20,480-face sphere.
For each, 200 views at 640 x 480 with kinect_v1 noise and 3072 SDF points, through the stage's own shard code.

- ours:  VIEWS.run_shard (ray casts, noise, clouds, SDF labels, occupancy, MCAP log, HDF5 write).
- bare:  the ray cast of the same rays and the signed distances of the same points the plain way (Open3D's
         distance and libigl's winding number for each point), nothing else.
- naive: pybullet's TinyRenderer depth image, a per-pixel Python simkinect-style window filter, and
         trimesh.proximity.signed_distance for the SDF labels (timed on a few views: it is slow).

Each of ours and bare is timed `--repeats` times and the median kept: this 2-core VM's timings of one
run swing by a third.

Targets (issue 20): within 1.5x of the bare kernels and >= 30x naive on both meshes, and >= 100 labelled
views/s on the built-in one.

    python benchmarks/views.py [--naive-views 2] [--repeats 5]
"""

from __future__ import annotations

import recongen  # noqa: F401  (first: pins OpenBLAS's kernels before numpy loads)

# isort: split

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
import pybullet as p
import trimesh

from pipelines.config.loader import load_pipeline
from pipelines.engine.rundir import RunDir
from pipelines.engine.seeds import shard_seed
from pipelines.engine.stage import ShardTask
from pipelines.jobs.generate import ExecOptions, generate
from pipelines.stages.views import VIEWS, view_settings
from recongen.meshes.catalog import read_catalog
from recongen.meshes.scene import MeshScene
from recongen.views.depth import object_translations, random_rotations
from recongen.views.labels import sample_sdf_queries
from recongen.views.observe import observe


def bumpy_sphere(path: Path) -> None:
    sphere = trimesh.creation.icosphere(subdivisions=5)  # 20,480 faces
    v = sphere.vertices
    bumps = 1 + 0.08 * np.sin(5 * v[:, 0]) * np.cos(4 * v[:, 1]) + 0.05 * np.sin(7 * v[:, 2])
    trimesh.Trimesh(v * bumps[:, None] * [0.06, 0.045, 0.035], sphere.faces).export(path)


def bare_kernels(mesh, s, rng) -> float:  # type: ignore[no-untyped-def]
    """Seconds for just the ray cast and the SDF queries the stage makes for one mesh."""
    scene = MeshScene(mesh.vertices, mesh.faces)
    rotations = random_rotations(s.views, rng)
    translations = object_translations(s.distance, s.views)
    crop, _, to_object = observe(
        scene, mesh.scale, rotations, translations, s, rng
    )  # the same rays and points
    tm = trimesh.Trimesh(mesh.vertices, mesh.faces, process=False)
    queries = sample_sdf_queries(tm, to_object, s, rng)
    canonical = (queries - to_object[:, None, :3, 3]) @ np.linalg.inv(to_object[:, :3, :3]).transpose(0, 2, 1)
    rows, cols = np.stack([np.stack(crop.pixels(v)) for v in range(s.views)], axis=1)
    dirs = (s.camera.rays(rows, cols).reshape(s.views, -1, 3) @ rotations) / mesh.scale
    origins = np.broadcast_to(((-translations)[:, None] @ rotations) / mesh.scale, dirs.shape)
    start = time.perf_counter()
    scene.cast(origins, dirs)
    scene.signed_distance(canonical)
    return time.perf_counter() - start


def tinyrenderer_depth(obj_file: Path, rotation: np.ndarray, camera, distance: float) -> np.ndarray:  # type: ignore[no-untyped-def]
    from scipy.spatial.transform import Rotation

    cid = p.connect(p.DIRECT)
    shape = p.createVisualShape(p.GEOM_MESH, fileName=str(obj_file), physicsClientId=cid)
    p.createMultiBody(
        baseVisualShapeIndex=shape,
        basePosition=[0, 0, 0],
        baseOrientation=Rotation.from_matrix(rotation).as_quat().tolist(),
        physicsClientId=cid,
    )
    near, far = 0.1, 10.0
    fov = np.degrees(2 * np.arctan(camera.height / 2 / camera.fy))
    view = p.computeViewMatrix([0, 0, -distance], [0, 0, 0], [0, -1, 0])
    proj = p.computeProjectionMatrixFOV(fov, camera.width / camera.height, near, far)
    _, _, _, buf, _ = p.getCameraImage(
        camera.width, camera.height, view, proj, renderer=p.ER_TINY_RENDERER, physicsClientId=cid
    )
    p.disconnect(cid)
    d = np.asarray(buf, dtype=np.float64).reshape(camera.height, camera.width)
    z = far * near / (far - (far - near) * d)
    z[d >= 1.0] = np.nan
    return z


def python_window_filter(
    depth: np.ndarray, window: int = 9, inlier: float = 0.02, fraction: float = 0.6
) -> np.ndarray:
    """simkinect's approach: a Python loop over every pixel of the frame, a window test and inlier mean."""
    h, w = depth.shape
    r = window // 2
    out = np.full_like(depth, np.nan)
    for i in range(r, h - r):
        for j in range(r, w - r):
            centre = depth[i, j]  # simkinect visits every pixel: its scenes have a background everywhere
            win = depth[i - r : i + r + 1, j - r : j + r + 1]
            same = np.abs(win - centre) < inlier
            if same.sum() >= fraction * window * window:
                out[i, j] = win[same].mean()
    return out


def naive_views(mesh, s, n: int, folder: Path, rng) -> float:  # type: ignore[no-untyped-def]
    """Seconds per view of the naive pipeline."""
    obj = folder / "naive.obj"
    tm = trimesh.Trimesh(mesh.vertices * mesh.scale, mesh.faces, process=False)
    tm.export(obj)
    rotations = random_rotations(n, rng)
    start = time.perf_counter()
    for r in rotations:
        depth = tinyrenderer_depth(obj, r, s.camera, s.distance)
        depth = python_window_filter(depth + rng.normal(0, 0.001, depth.shape))
        q = rng.uniform(-0.6, 0.6, (s.sdf_points, 3)) * mesh.scale
        trimesh.proximity.signed_distance(tm, q)
    return (time.perf_counter() - start) / n


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--naive-views", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp) / "meshes"
        folder.mkdir()
        bumpy_sphere(folder / "bumpy_20k.obj")
        builtin = '{kind="builtin", path="random_urdfs", limit=1}'
        sources = f'meshes.sources=[{builtin}, {{kind="dir", path="{folder}"}}]'
        sets = [sources, "views.views_per_mesh=200", "views.sdf_points=3072", "views.noise=kinect_v1"]
        run_root = Path(tmp) / "run"
        generate("quickstart", run_root, sets, "meshes", ExecOptions(workers=1))
        run, cfg = RunDir(run_root), load_pipeline("quickstart", sets)
        s = view_settings(cfg)
        plan = VIEWS.plan(cfg, run)
        run.write_plan("views", cfg, plan)
        meshes = {m.mesh_id: m for m in read_catalog(run.stage_dir("meshes"))}
        rng = np.random.default_rng(0)
        for i, spec in enumerate(plan):
            mesh = meshes[spec["mesh_id"]]
            task = ShardTask(VIEWS.ref, str(run_root), i, shard_seed(0, "views", i), spec)
            VIEWS.run_shard(cfg, run, task)  # warm-up: imports, thread pools
            runs = []
            for _ in range(args.repeats):
                start = time.perf_counter()
                out = VIEWS.run_shard(cfg, run, task)
                runs.append(time.perf_counter() - start)
            ours = float(np.median(runs))
            bare = float(np.median([bare_kernels(mesh, s, rng) for _ in range(args.repeats)]))
            naive = naive_views(mesh, s, args.naive_views, Path(tmp), rng)
            rate = s.views / ours
            print(f"{mesh.mesh_id} ({len(mesh.faces)} faces), {s.views} views, {s.sdf_points} SDF points:")
            spread = f"(runs {min(runs):.2f}-{max(runs):.2f} s)"
            print(f"  ours   {ours:6.2f} s  {rate:7.1f} labelled views/s  {spread}")
            print(f"  bare   {bare:6.2f} s  (ray cast + SDF queries only)  ours/bare = {ours / bare:.2f}x")
            print(
                f"  naive  {naive:6.2f} s per view  {1 / naive:7.3f} views/s  "
                f"ours/naive = {rate * naive:.0f}x"
            )
            steps = ", ".join(f"{k} {v:.2f}" for k, v in out.details["step_seconds"].items())
            print(f"  steps (s): {steps}")
            builtin = spec["mesh_id"].startswith("builtin/")  # the views/s target is the built-in mesh's
            ok = (rate >= 100 or not builtin) and rate * naive >= 30 and ours / bare <= 1.5
            rule = ">= 100 views/s, " if builtin else ""
            print(f"  targets ({rule}>= 30x naive, <= 1.5x bare): {'PASS' if ok else 'FAIL'}")


if __name__ == "__main__":
    main()
