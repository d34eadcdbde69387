"""The `plan` job: a grasp for one object the grasps stage observed, by either planner, saved under plans/."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch

from pipelines.errors import BadInput
from pipelines.rundir import RunDir
from pipelines.train_job import require_models, require_stage
from recongen.catalog import read_catalog
from recongen.records import write_json_atomic
from recongen.robots import ALLEGRO_JOINTS, KUKA_BASE
from recontrain.distributed import pick_device
from recontrain.observations import grasp_scenes
from recontrain.planner import METHODS, Planners
from recontrain.robot_model import ArmHand

NEEDED = ("pointsdf", "grasp-pointsdf-fixed", "grasp-pointsdf-scratch", "prior")


def plan(run_root: str | Path, mesh_id: str, method: str = "both", seed: int = 0) -> list[dict[str, Any]]:
    """Plan for the first grasps-stage observation of `mesh_id` with one planner or both; each plan is
    written to plans/<object>-<method>.json and returned."""
    run = RunDir(run_root)
    cfg = run.load_config()
    methods = list(METHODS) if method == "both" else [method]
    if any(m not in METHODS for m in methods):
        raise BadInput(f"--method {method!r}: one of {', '.join(METHODS)} or both")
    require_stage(run, "grasps", "planning")
    models = run.root / "models"
    require_models(run, NEEDED, "planning")
    catalog = {m.mesh_id: m for m in read_catalog(run.stage_dir("meshes"))}
    scenes = grasp_scenes(run.stage_dir("grasps"), catalog, {mesh_id})
    if not scenes:
        near = sorted(m for m in catalog if catalog[m].split == "test")[:5]
        raise BadInput(f"no grasps-stage observation of {mesh_id!r}; test objects include {', '.join(near)}")
    scene = scenes[0]
    robot, base = ArmHand(), np.eye(4)
    base[:3, 3] = KUKA_BASE
    planners = Planners(models, robot, base, pick_device(cfg.train.device))
    out_dir = run.root / "plans"
    out_dir.mkdir(exist_ok=True)
    results = []
    for m in methods:
        p = planners.plan(m, scene.observation, np.random.default_rng((cfg.run.seed, seed)))
        pts = robot.link_points(torch.tensor(p.q[None]), torch.tensor(base))[0].reshape(-1, 3).numpy()
        inside = scene.truth.inside(pts)
        record = {
            "mesh_id": mesh_id, "attempt_index": scene.attempt, "method": m, "accepted": p.accepted,
            "probability": p.probability, "cost": p.cost, "log_prior": p.log_prior, "seconds": p.seconds,
            "seeds_tried": p.seeds_tried, "min_object_distance_m": p.min_object_distance,
            "min_table_distance_m": p.min_table_distance, "penetrates_true_object": bool(inside.any()),
            "arm_joints": p.q[:7].tolist(),
            "hand_joints": dict(zip(ALLEGRO_JOINTS, p.q[7:].tolist(), strict=True)),
            "solver": p.diagnostics,
        }  # fmt: skip
        path = out_dir / f"{mesh_id.replace('/', '_')}-{m}.json"
        write_json_atomic(path, record)
        results.append({**record, "file": str(path)})
    return results
