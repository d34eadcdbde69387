"""Grasp execution in pybullet on tiny real scenes: a graspable box, an empty table, a palm inside the box."""

from __future__ import annotations

import dataclasses

import numpy as np
import pybullet as pb
import pytest
import trimesh
from scipy.spatial.transform import Rotation

import recongen.grasps.sim as sim_module
from recongen.grasps.planner import _frame, plan_grasp
from recongen.grasps.settings import ObjectLoadError, PhysicsSettings, PlannerSettings
from recongen.grasps.sim import GraspSim, centre_of_mass
from recongen.meshes.scene import MeshScene
from recongen.robots import LOWER, UPPER, proximal_of, sample_preshape
from recongen.sensors.placements import PLACEMENTS, look_at, mesh_in_camera, to_world
from recongen.views.observe import observe
from recongen.views.settings import ViewSettings

BOX = (0.05, 0.05, 0.08)


@pytest.fixture(scope="module")
def scene():
    sim = GraspSim(PhysicsSettings(), "floating")
    box = trimesh.creation.box(BOX)
    pos, quat = sim.load_object(box.vertices, box.volume, 0.3)
    eye = PLACEMENTS["high"]
    r_wc = look_at(eye)
    rot, trans = mesh_in_camera(r_wc, eye, pos, quat)
    s = ViewSettings(views=1, points=1000)
    canonical = box.vertices / max(BOX)
    _, frames, _ = observe(
        MeshScene(canonical, box.faces), max(BOX), rot[None], trans[None], s, np.random.default_rng(0)
    )
    cloud = to_world(frames.points[0] / frames.scale[0] + frames.center[0], r_wc, eye)
    yield sim, cloud, eye
    sim.close()


def top_plans(cloud, eye, n):  # type: ignore[no-untyped-def]
    rng = np.random.default_rng(1)
    settings = PlannerSettings(top_probability=1.0)
    return [plan_grasp(cloud, eye, settings, rng) for _ in range(n)]


def test_the_cloud_sits_on_the_box(scene) -> None:
    _, cloud, _ = scene
    assert cloud[:, 2].max() == pytest.approx(BOX[2], abs=0.006) and cloud[:, 2].min() > -0.005


def test_a_box_of_graspable_size_succeeds_on_most_top_grasps(scene) -> None:
    sim, cloud, eye = scene
    plans = top_plans(cloud, eye, 12)
    assert all(p.top for p in plans)
    outcomes = [sim.attempt(p.palm_position, p.palm_quat, p.joints) for p in plans]
    assert sum(o.label for o in outcomes) >= 7, [o.reason for o in outcomes]
    for o in outcomes:
        assert o.label == (o.lift > 0.05 and o.fingers >= 2)


def test_an_attempts_outcome_does_not_depend_on_the_attempts_before_it(scene) -> None:
    sim, cloud, eye = scene
    rng = np.random.default_rng(3)
    plans = [plan_grasp(cloud, eye, PlannerSettings(), rng) for _ in range(8)]  # top and side grasps

    def outcome(plan) -> tuple[float, int, str]:  # type: ignore[no-untyped-def]
        out = sim.attempt(plan.palm_position, plan.palm_quat, plan.joints)
        return out.lift, out.fingers, out.reason  # the lift to the last bit

    first = [outcome(plan) for plan in plans]
    again = [outcome(plan) for plan in plans[::-1]][::-1]
    assert first == again
    assert sum(fingers > 0 for _, fingers, _ in first) >= 4  # the hand touches the box: attempts interact


def test_an_attempt_stopped_once_the_object_is_dropped_ends_as_the_whole_one(scene) -> None:
    _, cloud, eye = scene
    # two new worlds, alike but for the stop (the default): pybullet's saved states leave a trace of the
    # attempts before, which can tip an object balanced on an edge one way or the other
    stopping, whole = (
        GraspSim(dataclasses.replace(PhysicsSettings(), stop_when_dropped=stop), "floating")
        for stop in (True, False)
    )
    box = trimesh.creation.box(BOX)
    for sim in (stopping, whole):
        sim.load_object(box.vertices, box.volume, 0.3)
    rng = np.random.default_rng(5)
    plans = [plan_grasp(cloud, eye, PlannerSettings(), rng) for _ in range(16)]  # top and side grasps
    stopped = 0
    try:
        for plan in plans:
            before = [sim.steps for sim in (stopping, whole)]
            a = stopping.attempt(plan.palm_position, plan.palm_quat, plan.joints)
            b = whole.attempt(plan.palm_position, plan.palm_quat, plan.joints)
            ran = [sim.steps - n for sim, n in zip((stopping, whole), before, strict=True)]
            assert (a.label, a.fingers, a.reason) == (b.label, b.fingers, b.reason)
            assert a.lift == pytest.approx(b.lift, abs=0.003)
            assert ran[0] == ran[1] or (ran[0] < ran[1] and b.reason == "object not lifted")
            stopped += ran[0] < ran[1]
    finally:
        stopping.close()
        whole.close()
    assert stopped >= 1


def test_without_the_object_every_attempt_fails(scene) -> None:
    sim, cloud, eye = scene
    plans = top_plans(cloud, eye, 4)
    sim.remove_object()
    try:
        for plan in plans:
            out = sim.attempt(plan.palm_position, plan.palm_quat, plan.joints)
            assert not out.label and out.reason == "no object"
            # nothing stopped the fingers: every flexion joint closed to within 0.15 rad of its upper limit
            angles = [pb.getJointState(sim.hand, j, physicsClientId=sim.cid)[0] for j in sim.joint_ids]
            flexion = [1, 2, 3, 5, 6, 7, 9, 10, 11]
            assert np.all(np.abs(np.array(angles)[flexion] - UPPER[flexion]) < 0.15)
    finally:
        box = trimesh.creation.box(BOX)
        sim.load_object(box.vertices, box.volume, 0.3)


def test_a_palm_inside_the_object_is_rejected(scene) -> None:
    sim, _, _ = scene
    quat = Rotation.from_matrix(_frame(np.array([0, 0, -1.0]), np.array([1.0, 0, 0]))).as_quat()
    out = sim.attempt(np.array([0.0, 0.0, 0.04]), quat, sample_preshape(np.random.default_rng(0)))
    assert not out.label and out.reason.startswith("preshape penetrates the object")


def test_a_mesh_pybullet_cannot_load_is_refused_with_the_reason() -> None:
    sim = GraspSim(PhysicsSettings(), "floating")
    flat = np.c_[np.random.default_rng(0).random((50, 2)), np.zeros(50)]  # no volume: no body
    with pytest.raises(ObjectLoadError, match="pybullet cannot load the mesh"):
        sim.load_object(flat, 1e-4, 0.0)
    sim.close()


def test_arm_mode_carries_the_hand_on_the_flange(scene) -> None:
    _, cloud, eye = scene
    sim = GraspSim(PhysicsSettings(), "arm")
    box = trimesh.creation.box(BOX)
    sim.load_object(box.vertices, box.volume, 0.3)
    outcomes = [sim.attempt(p.palm_position, p.palm_quat, p.joints) for p in top_plans(cloud, eye, 6)]
    assert any(o.label for o in outcomes), [o.reason for o in outcomes]
    quat = Rotation.from_matrix(_frame(np.array([0, 0, -1.0]), np.array([1.0, 0, 0]))).as_quat()
    target = np.array([0.05, 0.0, 0.25])
    assert sim._set_palm(target, quat) == ""
    for _ in range(60):
        pb.stepSimulation(physicsClientId=sim.cid)
    flange = pb.getLinkState(sim.kuka, 6, computeForwardKinematics=True, physicsClientId=sim.cid)
    palm, _ = sim.palm_link_pose()
    mounted = Rotation.from_quat(flange[5]).apply([0, 0, 0.11]) + np.array(flange[4])
    assert np.linalg.norm(palm - mounted) < 0.005  # the hand rides on the flange
    assert np.linalg.norm(palm - target) < 0.01  # where IK took it
    sim.close()


def test_preshapes_follow_the_planner_ranges() -> None:
    q = np.array([sample_preshape(np.random.default_rng(i)) for i in range(500)])
    assert (q >= LOWER - 1e-12).all() and (q <= UPPER + 1e-12).all()
    assert np.allclose(q[:, [2, 3, 6, 7, 10, 11, 14, 15]], 0.0)  # the last two joints of each finger are 0
    mid = (LOWER + UPPER) / 2
    assert (q[:, 1] <= mid[1] + 1e-12).all()  # joint 1 in [mid - 50%, mid]
    assert proximal_of(q).shape == (500, 8)


@pytest.mark.parametrize("collision", ["hull", "parts"])
def test_parts_collision_leaves_the_gap_between_an_objects_parts_empty(collision: str) -> None:
    # two 2 x 2 x 6 cm posts 4 cm apart, one mesh of two parts: the hull fills the gap, the parts do not
    posts = [trimesh.creation.box((0.02, 0.02, 0.06)) for _ in range(2)]
    posts[0].apply_translation((-0.03, 0, 0))
    posts[1].apply_translation((0.03, 0, 0))
    mesh = trimesh.util.concatenate(posts)
    sim = GraspSim(PhysicsSettings(collision=collision), "floating")
    try:
        pos, _ = sim.load_object(mesh.vertices, mesh.volume, 0.0, mesh.faces)
        c = {"physicsClientId": sim.cid}
        probe = pb.createMultiBody(0, pb.createCollisionShape(pb.GEOM_SPHERE, radius=0.005, **c),
                                   basePosition=pos.tolist(), **c)  # fmt: skip
        pb.performCollisionDetection(**c)
        gap = min(pt[8] for pt in pb.getClosestPoints(sim.object, probe, 0.05, **c))
        assert pos[2] == pytest.approx(0.03, abs=0.003)  # standing on the table either way
        if collision == "parts":
            assert gap == pytest.approx(0.015, abs=0.0015)  # 2 cm to either post, less the probe radius
        else:
            assert gap < -0.004
    finally:
        sim.close()


def _gamma() -> trimesh.Trimesh:
    """A 15 cm post with a thin 8 cm arm at its top, in its bounding box's frame: its centre of mass stays
    over the post's 2 cm foot, the box's centre lies off it."""
    post = trimesh.creation.box((0.02, 0.02, 0.15)).apply_translation((0.01, 0.0, 0.075))
    arm = trimesh.creation.box((0.08, 0.02, 0.005)).apply_translation((0.06, 0.0, 0.1475))
    both = trimesh.util.concatenate([post, arm])
    return both.apply_translation(-both.bounds.mean(0))


@pytest.mark.parametrize("collision", ["hull", "parts"])
def test_an_object_rests_on_its_own_centre_of_mass(collision: str) -> None:
    gamma = _gamma()
    com = centre_of_mass(gamma.vertices, gamma.faces)
    assert 0.0 < com[0] + 0.05 < 0.02  # over the foot, which spans x -0.05..-0.03 of the box
    sim = GraspSim(PhysicsSettings(collision=collision), "floating")
    try:
        pos, quat = sim.load_object(gamma.vertices, gamma.volume, 0.0, gamma.faces)
    finally:
        sim.close()
    assert np.degrees(Rotation.from_quat(quat).magnitude()) < 2  # it stands (on the box's centre: 61 deg)
    assert abs(pos[2] - 0.075) < 0.003 and np.allclose(
        pos[:2], 0.0, atol=0.003
    )  # the mesh's frame, where put


def test_an_object_still_toppling_is_recorded_where_it_comes_to_rest() -> None:
    # a 20 cm post leaning 6.5 deg lands on one edge, its centre of mass just past it: it tips over slowly
    post = trimesh.creation.box((0.02, 0.02, 0.2))
    post.apply_transform(trimesh.transformations.rotation_matrix(np.radians(6.5), (0, 1, 0)))
    sim = GraspSim(PhysicsSettings(), "floating")
    try:
        _, quat = sim.load_object(post.vertices, post.volume, 0.0, post.faces)
    finally:
        sim.close()
    height = np.ptp(Rotation.from_quat(quat).apply(post.vertices)[:, 2])
    assert height < 0.025  # lying on its side (after a fixed half second: 0.18 m, still falling)


def test_settling_ends_once_the_object_lies_still_and_gives_up_after_five_seconds(monkeypatch) -> None:
    box = trimesh.creation.box(BOX)
    sim = GraspSim(PhysicsSettings(), "floating")
    try:
        sim.load_object(box.vertices, box.volume, 0.0)
        assert sim.unsettled == "" and sim.settling_steps == 144  # 0.5 s, then 4 checks 8 steps apart
        monkeypatch.setattr(sim_module, "AT_REST", (0.0, 0.0))  # nothing is ever still enough
        sim.load_object(box.vertices, box.volume, 0.0)
        assert sim.settling_steps == 1200 and sim.unsettled.startswith("still moving 5 s")
    finally:
        sim.close()


def test_a_held_shape_stays_where_it_was_seen_until_let_go() -> None:
    # the post of the test above, staged as a reconstruction is: where it was seen, held, not settled
    post = trimesh.creation.box((0.02, 0.02, 0.2))
    post.apply_transform(trimesh.transformations.rotation_matrix(np.radians(6.5), (0, 1, 0)))
    sim = GraspSim(PhysicsSettings(), "arm")
    c = {"physicsClientId": sim.cid}
    try:
        _, quat = sim.load_shape_at(post.vertices + np.array([0.0, 0.0, 0.1]), hold=True)
        assert sim.settling_steps == 0 and sim.held
        assert np.ptp(Rotation.from_quat(quat).apply(post.vertices)[:, 2]) > 0.19  # upright, as placed
        start = pb.getBasePositionAndOrientation(sim.object, **c)
        hold = sim._hold()
        sim._step(0.8)  # as long as the fingers take to close
        held = pb.getBasePositionAndOrientation(sim.object, **c)
        assert np.allclose(held[0], start[0], atol=1e-3) and abs(np.dot(held[1], start[1])) > 0.9999
        pb.removeConstraint(hold, **c)
        sim._step(2.0)
        fallen = pb.getBasePositionAndOrientation(sim.object, **c)[0]
        assert fallen[2] < start[0][2] - 0.05  # let go, it topples
        # an attempt lets go of what it held: only the palm's mount is left
        outcome = sim.attempt_configuration(np.zeros(7), np.zeros(16))
        assert outcome.reason == "object not lifted" and pb.getNumConstraints(**c) == 1
    finally:
        sim.close()
    with pytest.raises(ValueError, match="needs the arm"):
        GraspSim(PhysicsSettings(), "floating").load_shape_at(post.vertices, hold=True)


def test_a_held_shape_is_let_go_once_a_finger_touches_it(monkeypatch) -> None:
    box = trimesh.creation.box(BOX)
    sim = GraspSim(PhysicsSettings(), "arm")
    released, checks = [], iter(range(100))
    remove = pb.removeConstraint

    def let_go(constraint: int, **kw) -> None:
        released.append(sim.steps)
        remove(constraint, **kw)

    monkeypatch.setattr(sim_module.p, "removeConstraint", let_go)
    monkeypatch.setattr(sim, "fingers_touching", lambda: int(next(checks) >= 2))  # from the third check on
    try:
        sim.load_shape_at(box.vertices + np.array([0.0, 0.0, 0.1]), hold=True)
        start = sim.steps
        sim.attempt_configuration(np.zeros(7), np.zeros(16))
        # released at the third check, 8 steps apart; the close still runs its 0.8 s (192 steps)
        assert released == [start + 24] and sim.steps - start >= 192
    finally:
        sim.close()


def test_an_attempt_can_start_from_the_object_moved_and_turned_on_the_table() -> None:
    box = trimesh.creation.box(BOX)
    sim = GraspSim(PhysicsSettings(), "arm")
    c = {"physicsClientId": sim.cid}
    try:
        sim.load_object(box.vertices, box.volume, 0.3)
        (x, y, z), orn = sim._rest
        shift = (0.01, -0.02, 0.3)
        # the arm straight up, the hand open and far above: the box is left where the attempt put it
        assert sim.attempt_configuration(np.zeros(7), np.zeros(16), shift).reason == "object not lifted"
        position, moved = pb.getBasePositionAndOrientation(sim.object, **c)
        assert np.allclose(position, (x + 0.01, y - 0.02, z), atol=1e-3)
        turn = Rotation.from_quat(moved) * Rotation.from_quat(orn).inv()
        assert np.allclose(turn.as_rotvec(), (0.0, 0.0, 0.3), atol=1e-3)
        sim.path_collision(np.zeros(7), np.zeros(16))  # a path is checked against the object where it settled
        assert np.allclose(pb.getBasePositionAndOrientation(sim.object, **c)[0], (x, y, z), atol=1e-6)
        sim.attempt_configuration(np.zeros(7), np.zeros(16), shift)
        sim.attempt_configuration(np.zeros(7), np.zeros(16))  # the next attempt: back where it settled
        assert np.allclose(pb.getBasePositionAndOrientation(sim.object, **c)[0], (x, y, z), atol=1e-3)
    finally:
        sim.close()
