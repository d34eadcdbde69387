"""The `frame` job: a depth frame of one of a run's objects resting on the table, taken by the run's camera
model with its noise, to try `reconstruct` and `plan --depth` without a sensor."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from pipelines.engine.rundir import RunDir
from pipelines.errors import BadInput, storage_faults
from recongen.meshes.catalog import read_catalog
from recongen.sensors.camera import CAMERAS
from recongen.sensors.placements import PLACEMENTS
from recongen.store.records import atomic_output


def pose_path(png: Path) -> Path:
    """Where the frame's camera pose is written beside it: frame.png -> frame.pose.txt."""
    return png.with_suffix(".pose.txt")


def sample_frame(
    run_root: str | Path, mesh_id: str, out: Path, placement: str = "high", yaw: float = 0.0, seed: int = 0
) -> dict[str, Any]:
    """Render catalog mesh `mesh_id` resting upright on the table, turned by `yaw` (radians), from the
    `placement` camera; write the depth PNG (mm) to `out` and the 4x4 camera-to-world pose beside it."""
    import trimesh

    from recongen.sensors.tabletop import render_tabletop, resting, write_depth_png

    run = RunDir(run_root)
    cfg = run.load_config()  # refuses a folder that is not a run
    if out.suffix.lower() != ".png":
        raise BadInput(f"-o {out}: a .png file (16-bit, millimetres)")
    if placement not in PLACEMENTS:
        raise BadInput(f"--camera {placement!r}: one of {', '.join(PLACEMENTS)}")
    catalog = {m.mesh_id: m for m in read_catalog(run.stage_dir("meshes"))}
    mesh = catalog.get(mesh_id)
    if mesh is None:
        tests = sorted(m for m in catalog if catalog[m].split == "test")[:5]
        raise BadInput(f"no mesh {mesh_id!r} in the run's catalog; test objects include {', '.join(tests)}")
    camera = CAMERAS[cfg.views.camera]
    world = trimesh.Trimesh(resting(mesh.vertices * mesh.scale, yaw), mesh.faces, process=False)
    eye = PLACEMENTS[placement]
    depth, r_wc = render_tabletop([world], eye, camera, cfg.views.noise, np.random.default_rng(seed))
    pose = np.eye(4)
    pose[:3, :3], pose[:3, 3] = r_wc, eye
    with storage_faults(out.parent):
        out.parent.mkdir(parents=True, exist_ok=True)
        with atomic_output(out) as tmp:
            write_depth_png(depth, tmp)
        with atomic_output(pose_path(out)) as tmp:
            np.savetxt(tmp, pose)
    return {"png": str(out), "pose": str(pose_path(out)), "pixels": int(np.isfinite(depth).sum()),
            "intrinsics": f"{camera.fx},{camera.fy},{camera.cx},{camera.cy}"}  # fmt: skip
