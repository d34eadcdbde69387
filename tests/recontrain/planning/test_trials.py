"""Trials: the planner's robot model and the simulator agree on where a configuration puts the hand, and a
planned configuration is executed, or refused, as the paper's trials need."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pybullet as pb
import pytest
import torch
import trimesh
from scipy.spatial.transform import Rotation

from recongen.grasps.planner import _frame
from recongen.grasps.settings import PhysicsSettings
from recongen.grasps.sim import GraspSim
from recongen.meshes.catalog import CatalogMesh
from recongen.meshes.scene import MeshScene
from recongen.robots import allegro_urdf
from recongen.store.mcap_log import McapLog
from recongen.views.settings import ViewSettings
from recontrain.planning.planners import arm_base
from recontrain.planning.robot_model import ArmHand, link_check_points
from recontrain.planning.synthesis import Plan
from recontrain.planning.trials import TrialSettings, penetration, run_trials

BOX = (0.05, 0.05, 0.08)


@pytest.fixture(scope="module")
def arm_sim():
    sim = GraspSim(PhysicsSettings(), "arm")
    box = trimesh.creation.box(BOX)
    sim.load_object(box.vertices, box.volume, 0.3)
    yield sim
    sim.close()


def _base() -> torch.Tensor:
    return torch.as_tensor(arm_base())


def _arm_joints(sim: GraspSim) -> np.ndarray:
    return np.array([pb.getJointState(sim.kuka, j, physicsClientId=sim.cid)[0] for j in sim.arm_joints])


def test_model_and_simulator_put_the_palm_in_the_same_place(arm_sim: GraspSim) -> None:
    robot = ArmHand(points_per_link=8)
    rng = np.random.default_rng(0)
    for _ in range(5):
        q = rng.uniform(np.maximum(robot.lower, -2.0), np.minimum(robot.upper, 2.0))
        arm_sim._set_configuration(q[:7], q[7:])
        position, quat = arm_sim.palm_link_pose()
        palm = robot.palm(torch.tensor(q[None]), _base())[0].numpy()
        assert np.linalg.norm(palm[:3, 3] - position) < 1e-4
        angle = Rotation.from_matrix(palm[:3, :3].T @ Rotation.from_quat(quat).as_matrix()).magnitude()
        assert angle < 1e-4


def test_a_configuration_inside_the_object_fails_and_its_path_is_flagged(arm_sim: GraspSim) -> None:
    down = Rotation.from_matrix(_frame(np.array([0, 0, -1.0]), np.array([1.0, 0, 0]))).as_quat()
    arm_sim._park()  # IK starts from the parked arm, so its solution does not depend on the test order
    assert arm_sim._set_palm(np.array([0.0, 0.0, 0.04]), down) == ""  # IK: the palm in the box's middle
    arm, hand = _arm_joints(arm_sim), np.zeros(16)
    out = arm_sim.attempt_configuration(arm, hand)
    assert not out.label and out.reason == "planned configuration: hand penetrates the object"
    at, what = arm_sim.path_collision(arm, hand)
    assert 0 < at <= 1 and what


def test_a_clear_configuration_is_closed_and_lifted(arm_sim: GraspSim) -> None:
    down = Rotation.from_matrix(_frame(np.array([0, 0, -1.0]), np.array([1.0, 0, 0]))).as_quat()
    arm_sim._park()
    assert arm_sim._set_palm(np.array([0.0, 0.0, 0.30]), down) == ""  # high above the box
    arm = _arm_joints(arm_sim)
    at, what = arm_sim.path_collision(arm, np.zeros(16))
    assert np.isnan(at) and what == ""
    out = arm_sim.attempt_configuration(arm, np.zeros(16))
    assert not out.label and out.reason == "object not lifted" and out.lift == pytest.approx(0, abs=0.01)


def test_a_configurations_outcome_does_not_depend_on_the_attempts_before_it(arm_sim: GraspSim) -> None:
    down = Rotation.from_matrix(_frame(np.array([0, 0, -1.0]), np.array([1.0, 0, 0]))).as_quat()
    configurations = []
    for x, z in ((0.0, 0.10), (0.005, 0.12), (-0.005, 0.11)):  # top grasps of the box
        arm_sim._park()
        assert arm_sim._set_palm(np.array([x, 0.0, z]), down) == ""
        configurations.append((_arm_joints(arm_sim), np.full(16, 0.1)))

    def outcome(arm: np.ndarray, hand: np.ndarray) -> tuple[str, float, int, str]:
        at, _ = arm_sim.path_collision(arm, hand)
        out = arm_sim.attempt_configuration(arm, hand)
        return f"{at:.6f}", out.lift, out.fingers, out.reason  # the lift to the last bit

    first = [outcome(*q) for q in configurations]
    again = [outcome(*q) for q in configurations[::-1]][::-1]
    assert first == again
    arm_sim._renew_object()  # what each attempt starts from: a new body where the object settled, at rest
    pose = pb.getBasePositionAndOrientation(arm_sim.object, physicsClientId=arm_sim.cid)
    assert pose == arm_sim._rest
    assert pb.getBaseVelocity(arm_sim.object, physicsClientId=arm_sim.cid) == ((0.0,) * 3, (0.0,) * 3)
    assert any(fingers > 0 for _, _, fingers, _ in first)  # the hand touches the box: the attempts interact


def test_a_world_of_its_own_settles_and_executes_alike_whatever_ran_before() -> None:
    """What `run_trials` relies on: each trial's new world settles the object to the pose it was seen in, to
    the bit, and a configuration's outcome there does not depend on the executions of other worlds."""
    box = trimesh.creation.box(BOX)
    down = Rotation.from_matrix(_frame(np.array([0, 0, -1.0]), np.array([1.0, 0, 0]))).as_quat()

    def world() -> tuple[GraspSim, tuple[np.ndarray, np.ndarray]]:
        sim = GraspSim(PhysicsSettings(), "arm")
        return sim, sim.load_object(box.vertices, box.volume, 0.3)

    def executed(palm: tuple[float, float, float]) -> tuple[tuple[np.ndarray, np.ndarray], float, int, str]:
        sim, pose = world()
        try:
            sim._park()
            assert sim._set_palm(np.array(palm), down) == ""
            out = sim.attempt_configuration(_arm_joints(sim), np.full(16, 0.1))
            return pose, out.lift, out.fingers, out.reason  # the lift to the last bit
        finally:
            sim.close()

    first = executed((0.0, 0.0, 0.10))
    other = executed((0.005, 0.0, 0.12))  # another execution in another world between the two
    again = executed((0.0, 0.0, 0.10))
    assert all(np.array_equal(a, b) for a, b in zip(first[0], again[0], strict=True))
    assert first[1:] == again[1:] and first[2] > 0  # the hand touched the box
    assert other[1] != first[1]  # the other execution was another one


def test_a_trial_does_not_depend_on_the_other_planners_executions(tmp_path: Path) -> None:
    box = trimesh.creation.box(BOX)
    mesh = CatalogMesh("test/box", "test", "test", "box.obj", np.eye(4), BOX[2], np.array(BOX) / BOX[2],
                       box.volume, True, box.vertices / BOX[2], box.faces)  # fmt: skip
    down = Rotation.from_matrix(_frame(np.array([0, 0, -1.0]), np.array([1.0, 0, 0]))).as_quat()
    sim = GraspSim(PhysicsSettings(), "arm")
    sim.load_object(box.vertices, box.volume, 0.3)
    grasps = []
    for palm in ((0.0, 0.0, 0.10), (0.005, 0.0, 0.12)):  # top grasps of the box, by IK
        sim._park()
        assert sim._set_palm(np.array(palm), down) == ""
        grasps.append(np.concatenate([_arm_joints(sim), np.full(16, 0.1)]))
    sim.close()
    settings = TrialSettings(ViewSettings(views=1), orientations=2, placements=("high",),
                             methods=("other", "kept"), path_steps=4)  # fmt: skip
    robot = ArmHand(points_per_link=8)

    def trials(other: np.ndarray, name: str) -> dict[str, list]:  # type: ignore[type-arg]
        def plan(method: str, *_: object) -> Plan:
            q = other if method == "other" else grasps[0]
            return Plan(q, 0.0, 1.0, 0.0, 0.01, 0.01, True, 0.0, 1)

        planners = SimpleNamespace(robot=robot, base=arm_base(), plan=plan)
        made: list[GraspSim] = []

        def new_sim() -> GraspSim:
            made.append(GraspSim(PhysicsSettings(), "arm"))
            return made[-1]

        with McapLog(tmp_path / f"{name}.mcap") as log:
            rows = run_trials(mesh, settings, planners, new_sim, 0, log)  # type: ignore[arg-type]
        assert len(made) == 2 + 4  # a world for each orientation and another for each of its 2 trials
        for world in made:  # each closed after its use
            with pytest.raises(pb.error):
                pb.getNumBodies(physicsClientId=world.cid)
        return rows

    first = trials(grasps[1], "first")
    again = trials(np.zeros(23), "again")  # the other planner executes another configuration
    kept = [i for i, m in enumerate(first["method"]) if m == "kept"]
    assert len(kept) == 2 and all(first["method"][i] == again["method"][i] for i in kept)
    for key in ("lift_height", "finger_contacts", "failure", "object_pose"):
        assert all(np.array_equal(first[key][i], again[key][i]) for i in kept), key  # to the last bit
    assert any(first["finger_contacts"][i] > 0 for i in kept)  # the hand touched the box
    other = [i for i in range(len(first["method"])) if i not in kept]
    assert any(first["lift_height"][i] != again["lift_height"][i] for i in other)


def test_penetration_is_judged_between_the_planners_points() -> None:
    robot, base = ArmHand(), _base()
    q = torch.zeros(23, dtype=torch.float64)
    palm = robot.forward(q[None], base)["palm_link"][0]
    dense = torch.as_tensor(link_check_points(allegro_urdf())["palm_link"]) @ palm[:3, :3].T + palm[:3, 3]
    sparse = robot.link_points(q[None], base)[0].reshape(-1, 3)
    gap = torch.cdist(dense, sparse).amin(1)  # how far each point of the palm is from the planner's points
    r = min(float(gap.max()) - 0.002, 0.01)
    assert r > 0.004  # 64 points a link leave room for a ball this size between them
    ball = trimesh.creation.icosphere(3, radius=r).apply_translation(dense[gap.argmax()].numpy())
    truth = MeshScene(ball.vertices, ball.faces)
    assert not truth.inside(sparse.numpy()).any()  # the planner's points see no contact
    planners = SimpleNamespace(robot=robot, base=base.numpy())
    assert penetration(planners, q.numpy(), truth) > 0.003  # type: ignore[arg-type]
