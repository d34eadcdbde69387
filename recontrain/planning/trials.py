"""Simulated grasp trials (Sec. V-C of the paper): a held-out object rests on the table in a few orientations,
each seen by the high and the low camera; every planner plans a whole arm-hand configuration for the cloud,
which is checked against the true object and along the straight joint-space path from the parked arm, then
set in pybullet, closed and lifted 15 cm."""

from __future__ import annotations

import contextlib
import dataclasses
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch
from scipy.spatial.transform import Rotation

from recongen.grasps.collect import observe_on_table, pose7
from recongen.grasps.settings import PhysicsSettings
from recongen.meshes.catalog import CatalogMesh
from recongen.meshes.scene import MeshScene
from recongen.store.mcap_log import McapLog
from recongen.views.settings import ViewSettings
from recontrain.planning.frames import ObjectFrame
from recontrain.planning.planners import PLANNERS, Observation, Planners
from recontrain.planning.synthesis import Plan, PlanSettings


@dataclass(frozen=True)
class TrialSettings:
    sensor: ViewSettings
    """The views stage's camera and noise (one view is taken per placement)."""
    physics: PhysicsSettings = field(default_factory=PhysicsSettings)
    orientations: int = 3
    placements: tuple[str, ...] = ("high", "low")
    methods: tuple[str, ...] = PLANNERS
    path_steps: int = 32
    plan: PlanSettings = field(default_factory=PlanSettings)


def penetration(planners: Planners, q: np.ndarray, truth: MeshScene) -> float:
    """How deep (m) the configuration's links reach into the true object, on points 3 mm apart over each
    link (`ArmHand.check_points`); 0 when none is inside."""
    base = torch.as_tensor(planners.base)
    pts = planners.robot.check_points(torch.as_tensor(q), base).numpy()
    inside = truth.inside(pts)
    return float(truth.distance(pts[inside]).max()) if inside.any() else 0.0


@contextlib.contextmanager
def _settled(
    new_sim: Callable[[], Any], mesh: CatalogMesh, yaw: float
) -> Iterator[tuple[Any, tuple[np.ndarray, np.ndarray]]]:
    """A new world with the mesh settled on its table at this yaw, and the pose it settled in; closed
    afterwards."""
    sim = new_sim()
    try:
        yield sim, sim.load_object(mesh.vertices * mesh.scale, mesh.volume, yaw, mesh.faces)
    finally:
        sim.close()


def run_trials(
    mesh: CatalogMesh,
    t: TrialSettings,
    planners: Planners,
    new_sim: Callable[[], Any],
    seed: int,
    log: McapLog,
    on_trial: Callable[[int], None] | None = None,
) -> dict[str, list[Any]]:
    """Every trial on one catalog mesh, as shard columns. `new_sim()` makes a GraspSim in arm mode: each
    orientation is settled in a world of its own, and each trial is executed in another, the object settled
    there anew to the same pose, bit for bit. So no trial depends on the executions before it, which in one
    shared world moved a later trial's lift (docs/experiments.md, "Each trial in a world of its own"). Every
    random draw comes from `seed` and the trial's place in the grid, so a shard made twice gives the same
    rows. `on_trial(n)` is told after each trial how many are done (for the progress bar)."""
    scene = MeshScene(mesh.vertices, mesh.faces)
    physical = mesh.vertices * mesh.scale
    one_view = dataclasses.replace(t.sensor, views=1)
    yaws = np.random.default_rng(seed).uniform(0, 2 * np.pi, t.orientations)
    rows: dict[str, list[Any]] = {}
    trial = 0
    for o, yaw in enumerate(yaws):
        with _settled(new_sim, mesh, float(yaw)) as (sim, (obj_pos, obj_quat)):
            if sim.unsettled:
                log.log(f"{mesh.mesh_id}: {sim.unsettled} (orientation {o})", "warning")
        world = physical @ Rotation.from_quat(obj_quat).as_matrix().T + obj_pos
        truth = MeshScene(world, mesh.faces)
        for k, placement in enumerate(t.placements):
            seen = observe_on_table(
                scene, mesh, placement, obj_pos, obj_quat, one_view, np.random.default_rng((seed, o, k))
            )
            f = seen.frames
            if not f.valid[0]:  # too few pixels to frame a cloud (the grasps stage skips these too): logged
                seen_px, least = f.cloud_pixels[0], t.sensor.min_cloud_points
                log.log(f"{mesh.mesh_id}: the {placement} camera sees {seen_px} pixels in orientation {o}, "
                        f"under {least}", "warning")  # fmt: skip
                continue
            frame = ObjectFrame(seen.r_wc, seen.eye, f.center[0].astype(np.float64), float(f.scale[0]))
            obs = Observation(f.points[0], f.extent[0], frame)
            t_ns = trial * 1_000_000_000
            cloud_world = (f.points[0] / f.scale[0] + f.center[0]) @ seen.r_wc.T + seen.eye
            log.point_cloud("/object/cloud", cloud_world, "world", t_ns)
            log.frame_transform(
                "/camera/pose", "world", "camera", seen.eye, Rotation.from_matrix(seen.r_wc).as_quat(), t_ns
            )
            for m, method in enumerate(t.methods):
                start = time.perf_counter()
                plan = planners.plan(method, obs, np.random.default_rng((seed, o, k, m)), t.plan)
                seconds = time.perf_counter() - start  # all of it, set-up and seeds too, as the heuristic's
                with _settled(new_sim, mesh, float(yaw)) as (sim, pose):
                    if not all(np.array_equal(a, b) for a, b in zip(pose, (obj_pos, obj_quat), strict=True)):
                        log.log(f"{mesh.mesh_id}: trial {trial} settled the object elsewhere than it was "
                                "seen", "warning")  # fmt: skip
                    result = _execute(planners, sim, plan, truth, t)
                t_ns = trial * 1_000_000_000
                palm = planners.robot.palm(torch.as_tensor(plan.q[None]), torch.as_tensor(planners.base))[0]
                palm_quat = Rotation.from_matrix(palm[:3, :3].numpy()).as_quat()
                log.frame_transform("/grasp/palm", "world", "palm", palm[:3, 3].numpy(), palm_quat, t_ns)
                log.json("/trial/result", {"trial": trial, "method": method, "placement": placement,
                                           "orientation": o, **_loggable(result)}, t_ns)  # fmt: skip
                row = {
                    "mesh_id": mesh.mesh_id, "mesh_file": mesh.mesh_file, "points": f.points[0],
                    "extent": f.extent[0], "center": f.center[0], "scale": f.scale[0],
                    "rotation": seen.rotation, "mesh_to_object": seen.to_object[0] @ mesh.file_to_canonical,
                    "cloud_pixels": f.cloud_pixels[0], "trial_index": trial, "orientation": o,
                    "placement": placement, "method": method, "camera_pose": pose7(seen.eye, seen.r_wc),
                    "object_pose": np.concatenate([obj_pos, obj_quat]), "arm_joints": plan.q[:7],
                    "hand_joints": plan.q[7:], "accepted": plan.accepted, "probability": plan.probability,
                    "cost": plan.cost, "log_prior": plan.log_prior, "seeds_tried": plan.seeds_tried,
                    "planning_seconds": seconds, "rehearsal": plan.rehearsal,
                    "predicted_clearance": plan.min_object_distance,
                    "table_clearance": plan.min_table_distance, **result,
                }  # fmt: skip
                for key, value in row.items():
                    rows.setdefault(key, []).append(value)
                trial += 1
                if on_trial:
                    on_trial(trial)
    return rows


def _execute(planners: Planners, sim: Any, plan: Plan, truth: MeshScene, t: TrialSettings) -> dict[str, Any]:
    """The plan's checks against the true object and along its path, then its execution."""
    depth = penetration(planners, plan.q, truth)
    at, _ = sim.path_collision(plan.q[:7], plan.q[7:], t.path_steps)
    out = sim.attempt_configuration(plan.q[:7], plan.q[7:])
    return {
        "penetrates": depth > t.physics.penetration,
        "penetration_depth": depth,
        "path_collides": bool(np.isfinite(at)),
        "path_collision_at": at,
        "success": out.label,
        "lift_height": out.lift,
        "finger_contacts": out.fingers,
        "failure": out.reason,
    }


def _loggable(result: dict[str, Any]) -> dict[str, Any]:
    """JSON-safe: numpy scalars as Python ones, a NaN fraction as null."""
    out = {}
    for k, v in result.items():
        v = v.item() if isinstance(v, np.generic) else v
        out[k] = None if isinstance(v, float) and not np.isfinite(v) else v
    return out
