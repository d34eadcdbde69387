"""Collecting one mesh's grasp dataset: observe the resting object, plan with the heuristic planner, execute
in pybullet, and record the cloud, the grasp in the cloud's object frame and the outcome."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from recongen.grasps.planner import PlannedGrasp, plan_grasp
from recongen.grasps.settings import PhysicsSettings, PlannerSettings
from recongen.meshes.catalog import CatalogMesh
from recongen.meshes.scene import MeshScene
from recongen.robots import proximal_of
from recongen.sensors.placements import PLACEMENTS, look_at, mesh_in_camera, to_camera, to_world
from recongen.store.mcap_log import McapLog
from recongen.views.clouds import ViewFrames
from recongen.views.observe import observe
from recongen.views.settings import ViewSettings

MAX_REPLANS = 5


def _simulator(physics: PhysicsSettings, mode: str) -> Any:
    """A fresh pybullet world for one shard: a world reused across shards carries their history (body ids,
    contact caches), and the same shard would come out differently on different workers. Imported here:
    pybullet announces itself on stderr at import, which the CLI's one-line errors must not carry."""
    from recongen.grasps.sim import GraspSim

    return GraspSim(physics, mode)


def never_tried(reason: str) -> bool:
    """Whether an attempt ended before it was a grasp: a pose out of the arm's reach, or a preshape through
    the table. The table is known, not seen: grasp synthesis keeps every link clear of it by its analytic
    SDF, so such attempts teach a classifier nothing it needs, and recording them as failures made a quarter
    of the data trivially predictable from the palm's height (docs/experiments.md, "Grasp data: 5,000
    attempts"). The planner draws again instead."""
    return "unreachable" in reason or "penetrates the table" in reason


def nudged(
    position: np.ndarray, quat: np.ndarray, nudge: tuple[float, float], rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """The palm pose moved by N(0, nudge[0]) m and turned by N(0, nudge[1]) rad about each axis: the
    perception and control error a robust grasp must survive (docs/experiments.md, "Robust grasp labels")."""
    turn = Rotation.from_rotvec(rng.normal(0.0, nudge[1], 3)) * Rotation.from_quat(quat)
    return position + rng.normal(0.0, nudge[0], 3), turn.as_quat()


def _nudged_execution(
    sim: Any, plan: PlannedGrasp, nudge: tuple[float, float], rng: np.random.Generator
) -> int:
    """1 when the plan, nudged (`nudged`), lifts the object; a nudge that `never_tried` is drawn again, as the
    plan itself is, so that a preshape pushed into the table does not vote against the grasp."""
    for _ in range(MAX_REPLANS):
        out = sim.attempt(*nudged(plan.palm_position, plan.palm_quat, nudge, rng), plan.joints)
        if not never_tried(out.reason):
            break
    return int(out.label)


def pose7(position: np.ndarray, rotation: np.ndarray) -> np.ndarray:
    """xyz and quaternion xyzw of a pose given by its position and 3x3 rotation."""
    return np.concatenate([position, Rotation.from_matrix(rotation).as_quat()])


def palm_in_object_frame(
    palm_world: np.ndarray,
    palm_rot: np.ndarray,
    r_wc: np.ndarray,
    eye: np.ndarray,
    center: np.ndarray,
    scale: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Palm position (object-frame units) and rotation in the cloud's object frame (camera axes)."""
    position = (to_camera(palm_world[None], r_wc, eye)[0] - center) * scale
    return position, r_wc.T @ palm_rot


def grasp_config(palm_position: np.ndarray, palm_rotation: np.ndarray, joints: np.ndarray) -> np.ndarray:
    """The 14-D classifier input: palm xyz and roll-pitch-yaw in the object frame, the 8 proximal joints."""
    rpy = Rotation.from_matrix(palm_rotation).as_euler("xyz")
    return np.concatenate([palm_position, rpy, proximal_of(joints)])


@dataclass
class TableView:
    """One camera's observation of the resting object: the cloud in its object frame and the poses."""

    frames: ViewFrames
    """One view's cloud, centre, scale and extent."""
    to_object: np.ndarray
    """[1, 4, 4] canonical mesh frame -> object frame."""
    rotation: np.ndarray
    """Mesh to camera rotation."""
    r_wc: np.ndarray
    eye: np.ndarray


def observe_on_table(
    scene: MeshScene,
    mesh: CatalogMesh,
    placement: str,
    obj_pos: np.ndarray,
    obj_quat: np.ndarray,
    s: ViewSettings,
    rng: np.random.Generator,
) -> TableView:
    """What the `placement` camera sees of the object resting at this pose (s: one view's settings)."""
    eye = PLACEMENTS[placement]
    r_wc = look_at(eye)
    rot, trans = mesh_in_camera(r_wc, eye, obj_pos, obj_quat)
    _, frames, to_object = observe(scene, mesh.scale, rot[None], trans[None], s, rng)
    return TableView(frames, to_object, rot, r_wc, eye)


@dataclass(frozen=True)
class GraspCollection:
    """How one mesh's grasp attempts are collected."""

    attempts: int
    orientations: int
    placements: tuple[str, ...]
    mode: str
    physics: PhysicsSettings
    planner: PlannerSettings
    sensor: ViewSettings
    executions: int = 1
    """Executions of each grasp: the plan, then the rest with the palm nudged; the label is a majority."""
    nudge: tuple[float, float] = (0.002, 0.0175)
    """Standard deviations of the nudge: palm position (m) and rotation about each axis (rad)."""


def collect_grasps(mesh: CatalogMesh, g: GraspCollection, seed: int, log: McapLog) -> dict[str, list[Any]]:
    """Every attempt on one catalog mesh, as shard columns; ObjectLoadError when pybullet cannot load it."""
    rng = np.random.default_rng(seed)
    sim = _simulator(g.physics, g.mode)
    try:
        return _attempts(mesh, g, dataclasses.replace(g.sensor, views=1), sim, rng, log)
    finally:
        sim.close()


def _attempts(
    mesh: CatalogMesh, g: GraspCollection, s: ViewSettings, sim: Any, rng: np.random.Generator, log: McapLog
) -> dict[str, list[Any]]:
    scene = MeshScene(mesh.vertices, mesh.faces)
    physical = mesh.vertices * mesh.scale
    rows: dict[str, list[Any]] = {}
    combos = [(o, pl) for o in range(g.orientations) for pl in g.placements]
    per_combo = -(-g.attempts // len(combos))
    attempt = 0
    for k, (_, placement) in enumerate(combos):
        if k % len(g.placements) == 0:
            obj_pos, obj_quat = sim.load_object(physical, mesh.volume, rng.uniform(0, 2 * np.pi), mesh.faces)
            if sim.unsettled:
                log.log(f"{mesh.mesh_id}: {sim.unsettled}", "warning", t_ns=k)
        seen = observe_on_table(scene, mesh, placement, obj_pos, obj_quat, s, rng)
        frames, to_object, rot, r_wc, eye = seen.frames, seen.to_object, seen.rotation, seen.r_wc, seen.eye
        if not frames.valid[0]:  # too little to plan from or to frame (the views rule): logged, not invented
            log.log(
                f"{mesh.mesh_id}: the {placement} camera sees {frames.cloud_pixels[0]} pixels at this pose, "
                f"fewer than {s.min_cloud_points}",
                "warning",
                t_ns=k,
            )
            continue
        cloud_cam = frames.points[0] / frames.scale[0] + frames.center[0]
        cloud_world = to_world(cloud_cam, r_wc, eye)
        t_ns = attempt * 100_000_000
        log.point_cloud("/object/cloud", cloud_world, "world", t_ns)
        log.frame_transform(
            "/camera/pose", "world", "camera", eye, Rotation.from_matrix(r_wc).as_quat(), t_ns
        )
        for _ in range(per_combo):
            if attempt == g.attempts:
                break
            for _ in range(MAX_REPLANS):
                plan = plan_grasp(cloud_world, eye, g.planner, rng)
                out = sim.attempt(plan.palm_position, plan.palm_quat, plan.joints)
                if not never_tried(out.reason):
                    break
            else:
                log.log(
                    f"{mesh.mesh_id}: {MAX_REPLANS} plans in a row out of the arm's reach or into the table",
                    "warning",
                    t_ns=t_ns,
                )
                continue
            successes = int(out.label) + sum(
                _nudged_execution(sim, plan, g.nudge, rng) for _ in range(g.executions - 1)
            )
            label = 2 * successes > g.executions
            palm_rot = Rotation.from_quat(plan.palm_quat).as_matrix()
            pos_obj, rot_obj = palm_in_object_frame(
                plan.palm_position, palm_rot, r_wc, eye, frames.center[0], float(frames.scale[0])
            )
            t_ns = attempt * 100_000_000
            log.frame_transform("/grasp/palm", "world", "palm", plan.palm_position, plan.palm_quat, t_ns)
            result = {
                "attempt": attempt,
                "label": int(label),
                "successes": successes,
                "lift": out.lift,
                "fingers": out.fingers,
                "face": plan.face,
                "failure": out.reason,
            }
            log.json("/grasp/result", result, t_ns)
            row = {
                "mesh_id": mesh.mesh_id,
                "mesh_file": mesh.mesh_file,
                "attempt_index": attempt,
                "placement": placement,
                "points": frames.points[0],
                "extent": frames.extent[0],
                "center": frames.center[0],
                "scale": frames.scale[0],
                "rotation": rot,
                "mesh_to_object": to_object[0] @ mesh.file_to_canonical,
                "cloud_pixels": frames.cloud_pixels[0],
                "camera_pose": pose7(eye, r_wc),
                "object_pose": np.concatenate([obj_pos, obj_quat]),
                "palm_pose": pose7(pos_obj, rot_obj),
                "palm_world": np.concatenate([plan.palm_position, plan.palm_quat]),
                "joints": plan.joints,
                "config": grasp_config(pos_obj, rot_obj, plan.joints),
                "label": int(label),
                "executions": g.executions,
                "successes": successes,
                "top_grasp": plan.top,
                "face": plan.face,
                "lift_height": out.lift,
                "finger_contacts": out.fingers,
                "failure": out.reason,
            }
            for key, value in row.items():
                rows.setdefault(key, []).append(value)
            attempt += 1
    return rows
