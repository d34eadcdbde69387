"""Grasp execution in pybullet (DIRECT): a table, the object at physical size, the Allegro hand floating on a
constraint or on the KUKA iiwa's flange; preshape, approach, close, lift 15 cm, hold, label by the lift."""

from __future__ import annotations

import tempfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh
from scipy.spatial.transform import Rotation

from recongen.bullet import pybullet as p
from recongen.grasps.settings import ObjectLoadError, PhysicsSettings
from recongen.robots import (
    ALLEGRO_JOINTS,
    FINGER_JOINTS,
    FINGERS,
    FLANGE_TO_PALM,
    KUKA_BASE,
    LOWER,
    UPPER,
    allegro_urdf,
    kuka_urdf,
)

TABLE_HALF = (0.5, 0.5, 0.25)  # thick, so a pushed object cannot tunnel through it
PARK = (0.0, 0.0, 1.5)  # where the hand waits between attempts, clear of everything
KUKA_EE = 6
DROP_CLEARANCE = 0.02  # m between the hand and a dropped object before an attempt may stop early
DROP_CHECK_EVERY = 8  # steps between the checks (33 ms at 240 Hz)
AT_REST = (0.02, 0.2)  # m/s and rad/s under which an object lies still
SETTLE_SECONDS = (0.5, 5.0)  # a dropped object's least and most settling time
SETTLED_CHECKS = 4  # checks in a row at rest before its pose is the one every attempt starts from


def part_hulls(vertices: np.ndarray, faces: np.ndarray) -> list[trimesh.Trimesh]:
    """The convex hulls of the mesh's connected parts that have a volume (slivers and loose faces add
    nothing to hold)."""
    mesh = trimesh.Trimesh(np.asarray(vertices, dtype=np.float64), np.asarray(faces), process=False)
    hulls = []
    for part in mesh.split(only_watertight=False):
        if len(part.vertices) >= 4 and np.linalg.matrix_rank(part.vertices - part.vertices[0]) == 3:
            hull = trimesh.convex.convex_hull(part.vertices)
            if hull.volume > 0:
                hulls.append(hull)
    return hulls


def centre_of_mass(
    vertices: np.ndarray, faces: np.ndarray | None, hull: trimesh.Trimesh | None = None
) -> np.ndarray:
    """A mesh's centre of mass at uniform density (its own frame): the mesh's where it encloses a volume,
    else its convex hull's (`hull`, when the caller has it already)."""
    v = np.asarray(vertices, dtype=np.float64)
    if faces is not None:
        mesh = trimesh.Trimesh(v, np.asarray(faces), process=False)
        if mesh.is_volume:
            return np.asarray(mesh.center_mass)
    return np.asarray((hull if hull is not None else trimesh.convex.convex_hull(v)).center_mass)


@dataclass
class GraspOutcome:
    label: bool
    lift: float
    """Metres the object rose."""
    fingers: int
    """Fingers touching the object at the end."""
    reason: str
    """'' on success, else why the attempt failed."""


class GraspSim:
    """One pybullet world (one shard's), its contact pairs ordered deterministically; attempts restore a saved
    state rather than rebuild the world. A saved state leaves out pybullet's cached contacts, so every
    execution also starts from a new object body set at the settled pose, the parked robot's cached pairs
    cleared. Its outcome then does not depend on the executions before it (docs/experiments.md, "Trials
    isolated from one another", "Grasp attempts isolated from one another" and "Objects settled until at
    rest"), nearly: in arm mode a trial's lift still moved with the executions before it about once in 50,
    so the trials give each execution a world of its own ("Each trial in a world of its own")."""

    def __init__(self, physics: PhysicsSettings, mode: str = "floating"):
        if mode not in ("floating", "arm"):
            raise ValueError(f"unknown hand mode {mode!r}")
        self.physics, self.mode = physics, mode
        self.cid = p.connect(p.DIRECT)
        c = {"physicsClientId": self.cid}
        p.setGravity(0, 0, -9.81, **c)
        p.setPhysicsEngineParameter(
            fixedTimeStep=physics.time_step,
            numSolverIterations=physics.solver_iterations,
            deterministicOverlappingPairs=1,
            **c,
        )
        table = p.createCollisionShape(p.GEOM_BOX, halfExtents=TABLE_HALF, **c)
        self.table = p.createMultiBody(0, table, basePosition=(0, 0, -TABLE_HALF[2]), **c)
        self.hand = p.loadURDF(str(allegro_urdf()), basePosition=PARK, **c)
        names = {
            p.getJointInfo(self.hand, j, **c)[1].decode(): j for j in range(p.getNumJoints(self.hand, **c))
        }
        self.joint_ids = [names[j] for j in ALLEGRO_JOINTS]
        self.finger_of_link = {names[j]: f for f in FINGERS for j in FINGER_JOINTS[f]}
        for name, j in names.items():  # fingertips are fixed links of the last joint's finger
            if name.endswith("_tip"):
                self.finger_of_link[j] = self.finger_of_link[names[name.removesuffix("_tip")]]
        p.changeDynamics(self.table, -1, lateralFriction=physics.object_friction, **c)
        for link in range(-1, p.getNumJoints(self.hand, **c)):
            p.changeDynamics(self.hand, link, lateralFriction=physics.hand_friction, **c)
        for j in range(p.getNumJoints(self.hand, **c)):
            p.changeDynamics(self.hand, j, jointDamping=physics.joint_damping, **c)
        # pybullet keeps a base's pose, and constraint frames, at the inertial origin, not the URDF link frame
        self.hand_com = np.array(p.getDynamicsInfo(self.hand, -1, **c)[3])
        self.kuka = None
        if mode == "floating":  # the palm follows a world constraint
            self.palm = p.createConstraint(
                self.hand, -1, -1, -1, p.JOINT_FIXED, (0, 0, 0), (0, 0, 0), PARK, **c
            )
        else:  # the palm is bolted to the iiwa's flange; the arm's joint motors move it
            self.kuka = p.loadURDF(str(kuka_urdf()), basePosition=KUKA_BASE, useFixedBase=True, **c)
            self.arm_joints = list(range(p.getNumJoints(self.kuka, **c)))
            mount = np.array([0.0, 0.0, FLANGE_TO_PALM]) - np.array(
                p.getDynamicsInfo(self.kuka, KUKA_EE, **c)[3]
            )
            self.palm = p.createConstraint(
                self.kuka, KUKA_EE, self.hand, -1, p.JOINT_FIXED, (0, 0, 0), mount, -self.hand_com, **c
            )
            p.changeConstraint(self.palm, maxForce=10 * physics.palm_force, erp=0.8, **c)  # a bolted mount
            for link in range(-1, p.getNumJoints(self.hand, **c)):
                p.setCollisionFilterPair(self.kuka, self.hand, KUKA_EE, link, 0, **c)
        self.object: int | None = None
        self.rest_z = 0.0
        self.steps = 0
        """Simulation steps the attempts have run: what they cost."""
        self._state: int | None = None
        self._placed: tuple[int, float, tuple[float, ...], np.ndarray] | None = None
        """The object's collision shape, mass, drop position and orientation, to place it anew."""
        self._object_com = np.zeros(3)
        """The loaded mesh's centre of mass in its own frame: the body's origin."""
        self._rest: tuple[tuple[float, ...], tuple[float, ...]] | None = None
        """The settled object's position and orientation, where every attempt sets its new body."""
        self.unsettled = ""
        """'' when the object last placed came to rest within SETTLE_SECONDS (`_settle`), else a warning."""
        self.settling_steps = 0
        """Simulation steps its settling took."""
        self._shifted = False
        """Whether the saved world holds the object moved off its settled pose (`_renew_object`)."""
        self.held = False
        """Whether attempts hold the object where placed until a finger touches it (`load_shape_at`)."""

    def close(self) -> None:
        p.disconnect(self.cid)

    # ------------------------------------------------------------------ scene

    def load_object(
        self,
        vertices: np.ndarray,
        volume: float | None,
        yaw: float,
        faces: np.ndarray | None = None,
        at: tuple[float, float] = (0.0, 0.0),
        hold: bool = False,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Place the mesh (metres, its own frame) on the table at a yaw, its origin over `at`, let it settle;
        returns the pose of the mesh's frame. With `faces` and `physics.collision = "parts"`, its collision
        shape is the compound of its connected parts' hulls; else the hull of all its vertices. Its mass is
        `volume` (None: the hull's) times the density, about its centre of mass (`centre_of_mass`); `hold`:
        see `load_shape_at`."""
        if hold and self.kuka is None:  # a floating attempt's approach would run with the shape unsettled
            raise ValueError("a held shape needs the arm (mode 'arm'): it is held from the fingers' closing")
        c = {"physicsClientId": self.cid}
        self.held = hold
        shape = -1
        try:  # pybullet makes dynamic mesh bodies convex; give it hulls, which it cannot get wrong
            hull = trimesh.convex.convex_hull(np.asarray(vertices, dtype=np.float64))
            if hull.volume > 0:  # else no centre of mass, and no body
                # pybullet puts a body's centre of mass at its origin: the shape goes in about the mesh's
                com = centre_of_mass(vertices, faces, hull)
                vertices = np.asarray(vertices, dtype=np.float64) - com
                hull.apply_translation(-com)
                parts = (
                    part_hulls(vertices, faces)
                    if faces is not None and self.physics.collision == "parts"
                    else []
                )
                if len(parts) > 1:
                    shape = self._compound(parts)
                else:
                    shape = p.createCollisionShape(p.GEOM_MESH, vertices=hull.vertices.tolist(), **c)
        except Exception as err:  # qhull and pybullet raise their own types
            raise ObjectLoadError(
                f"pybullet cannot load the mesh: {type(err).__name__}: {err}".splitlines()[0]
            ) from None
        if shape < 0:
            raise ObjectLoadError("pybullet cannot load the mesh: no collision shape of positive volume")
        turn = Rotation.from_euler("z", yaw)
        lowest, over = turn.apply(hull.vertices)[:, 2].min(), turn.apply(com)  # the mesh origin over `at`
        mass = max((hull.volume if volume is None else volume) * self.physics.object_density, 0.01)
        self._placed = (shape, mass, (at[0] + over[0], at[1] + over[1], -lowest + 0.001), turn.as_quat())
        self._object_com = com
        return self._place()

    def load_shape_at(self, world_vertices: np.ndarray, hold: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """Place a shape known by its vertices in the world (metres) where they are, as their convex hull,
        lowered or raised to rest on the table, and let it settle: a reconstruction, whose pose is where it
        was seen. Its mass is the hull's volume times the density, about the hull's centre of mass.

        `hold` (arm mode): no settling; each attempt holds the shape where it was placed (1 mm above the
        table, as every body is put down) until a finger touches it, then lets it shift in the closing hand.
        The object it stands for lay still there, which the hull of a reconstruction, rounder or thinner at
        its base, may not (docs/experiments.md, "Reconstructions held where they were seen, and rehearsals
        on a moved shape": not the quickstart's)."""
        return self.load_object(np.asarray(world_vertices, dtype=np.float64), None, 0.0, hold=hold)

    def _place(self) -> tuple[np.ndarray, np.ndarray]:
        """Drop a new body of the loaded object on the table, the robot parked, and let it settle; the
        settled world is the state every attempt restores."""
        c = {"physicsClientId": self.cid}
        assert self._placed is not None
        _, _, drop, quat = self._placed
        self._new_body(drop, quat)
        self._park()
        settled, self.settling_steps = (True, 0) if self.held else self._settle()
        late = f"still moving {SETTLE_SECONDS[1]:g} s after it was put down; its attempts start from there"
        self.unsettled = "" if settled else late
        pos, orn = p.getBasePositionAndOrientation(self.object, **c)
        self.rest_z, self._rest = pos[2], (pos, orn)
        self._save()
        mesh_origin = np.array(pos) - Rotation.from_quat(orn).apply(self._object_com)
        return mesh_origin, np.array(orn)

    def _settle(self) -> tuple[bool, int]:
        """Step until the object has lain still for SETTLED_CHECKS checks in a row, within SETTLE_SECONDS: a
        pose taken while it still topples is one a new body at rest leaves during the attempt, away from
        the cloud seen of it (docs/experiments.md, "Objects settled until at rest"). Whether it came to rest,
        and the steps it took."""
        c = {"physicsClientId": self.cid}
        least, most = (round(t / self.physics.time_step) for t in SETTLE_SECONDS)
        still = 0
        for k in range(1, most + 1):
            p.stepSimulation(**c)
            if k >= least and k % DROP_CHECK_EVERY == 0:
                still = still + 1 if self._at_rest() else 0
                if still == SETTLED_CHECKS:
                    return True, k
        return False, most

    def _save(self) -> None:
        """The world now is the state every attempt restores."""
        c = {"physicsClientId": self.cid}
        if self._state is not None:
            p.removeState(self._state, **c)
        self._state = p.saveState(**c)

    def _new_body(self, position: tuple[float, ...], orientation: tuple[float, ...] | np.ndarray) -> None:
        """A new body of the loaded object at this pose, in place of the old one (and its cached contacts)."""
        c = {"physicsClientId": self.cid}
        assert self._placed is not None
        shape, mass, _, _ = self._placed
        if self.object is not None:
            p.removeBody(self.object, **c)
        self.object = p.createMultiBody(mass, shape, basePosition=position, baseOrientation=orientation, **c)
        p.changeDynamics(self.object, -1, lateralFriction=self.physics.object_friction, **c)

    def _renew_object(self, shift: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> None:
        """The saved world with a new body of the object at its settled pose, at rest, and no contact pairs
        cached by an attempt before: collision detection with the robot parked drops the robot's. `shift`:
        (dx, dy, dyaw), the pose moved on the table by dx, dy (m) and turned by dyaw (rad) about the vertical
        through its centre of mass; the saved world then holds the moved body until the next renewal."""
        c = {"physicsClientId": self.cid}
        p.restoreState(self._state, **c)
        if self._rest is None:  # no object loaded (remove_object clears both)
            return
        self._shifted = any(shift)
        if self._shifted:
            (x, y, z), orn = self._rest
            turn = Rotation.from_euler("z", shift[2]) * Rotation.from_quat(orn)
            self._new_body((x + shift[0], y + shift[1], z), turn.as_quat())
        else:
            self._new_body(*self._rest)
        p.performCollisionDetection(**c)
        self._save()

    def _compound(self, parts: list[trimesh.Trimesh]) -> int:
        """One collision shape of several convex hulls: pybullet makes an OBJ file's objects the children of
        a compound (its API takes one vertex list per shape only), so the hulls go through a file."""
        lines, first = [], 1
        for i, part in enumerate(parts):
            lines += [f"o part{i}", *(f"v {x:.9g} {y:.9g} {z:.9g}" for x, y, z in part.vertices)]
            lines += [f"f {a + first} {b + first} {c + first}" for a, b, c in part.faces]
            first += len(part.vertices)
        with tempfile.TemporaryDirectory() as tmp:
            path = Path(tmp) / "parts.obj"
            path.write_text("\n".join(lines) + "\n")
            return p.createCollisionShape(p.GEOM_MESH, fileName=str(path), physicsClientId=self.cid)

    def remove_object(self) -> None:
        c = {"physicsClientId": self.cid}
        if self.object is not None:
            p.removeBody(self.object, **c)
            self.object = None
        self._placed = self._rest = None
        self._park()
        self._save()

    def _com(self, position: np.ndarray, quat: np.ndarray) -> np.ndarray:
        """The hand base's inertial origin for a palm_link pose."""
        return np.asarray(position) + Rotation.from_quat(quat).apply(self.hand_com)

    def palm_link_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """The palm_link frame's world pose now."""
        com, quat = p.getBasePositionAndOrientation(self.hand, physicsClientId=self.cid)
        return np.array(com) - Rotation.from_quat(quat).apply(self.hand_com), np.array(quat)

    def _park(self) -> None:
        c = {"physicsClientId": self.cid}
        if self.kuka is not None:  # arm upright, hand on its flange
            for j in self.arm_joints:
                p.resetJointState(self.kuka, j, 0.0, **c)
                p.setJointMotorControl2(self.kuka, j, p.POSITION_CONTROL, 0.0, force=300, **c)
            self._hand_to_flange()
            return
        p.resetBasePositionAndOrientation(self.hand, PARK, (0, 0, 0, 1), **c)
        p.changeConstraint(self.palm, PARK, (0, 0, 0, 1), maxForce=self.physics.palm_force, **c)

    def _hand_to_flange(self) -> None:
        c = {"physicsClientId": self.cid}
        flange = p.getLinkState(self.kuka, KUKA_EE, computeForwardKinematics=True, **c)
        palm = Rotation.from_quat(flange[5]).apply([0, 0, FLANGE_TO_PALM]) + np.array(flange[4])
        p.resetBasePositionAndOrientation(self.hand, self._com(palm, flange[5]), flange[5], **c)

    # ------------------------------------------------------------------ attempts

    def _set_palm(self, position: np.ndarray, quat: np.ndarray) -> str:
        """Move the palm_link there at once; '' or the reason it cannot (arm mode: IK)."""
        c = {"physicsClientId": self.cid}
        if self.kuka is not None:
            flange = np.asarray(position) - Rotation.from_quat(quat).apply([0, 0, FLANGE_TO_PALM])
            q = p.calculateInverseKinematics(self.kuka, KUKA_EE, flange, quat, maxNumIterations=200, **c)
            for j, angle in zip(self.arm_joints, q, strict=False):
                p.resetJointState(self.kuka, j, angle, **c)
                p.setJointMotorControl2(self.kuka, j, p.POSITION_CONTROL, angle, force=300, **c)
            self._hand_to_flange()  # where the flange holds it, reachable or not
            state = p.getLinkState(self.kuka, KUKA_EE, computeForwardKinematics=True, **c)
            return (
                "palm pose unreachable by the arm"
                if np.linalg.norm(np.array(state[4]) - flange) > 0.01
                else ""
            )
        com = self._com(position, quat)
        p.resetBasePositionAndOrientation(self.hand, com, quat, **c)
        p.changeConstraint(self.palm, com, quat, maxForce=self.physics.palm_force, **c)
        return ""

    def _deep_contacts(self, robot: int, body: int, links: range | None = None) -> list[tuple[object, ...]]:
        """pybullet's contact points of `robot` (its `links`, or all) deeper into `body` than the tolerance;
        collision detection must have run."""
        return [
            pt
            for pt in p.getClosestPoints(robot, body, 0.0, physicsClientId=self.cid)
            if pt[8] < -self.physics.penetration and (links is None or pt[3] in links)
        ]

    def _penetration(self) -> str:
        c = {"physicsClientId": self.cid}
        p.performCollisionDetection(**c)
        for body, what in ((self.object, "object"), (self.table, "table")):
            if body is None:
                continue
            deep = self._deep_contacts(self.hand, body)
            if deep:
                link = min(deep, key=lambda pt: pt[8])[3]
                part = "palm" if link < 0 else p.getJointInfo(self.hand, link, **c)[12].decode()
                return f"preshape penetrates the {what} ({part})"
        return ""

    def _step(
        self,
        seconds: float,
        palm_path: np.ndarray | None = None,
        quat: np.ndarray | None = None,
        until: Callable[[], bool] | None = None,
    ) -> bool:
        """Step `seconds`, the palm along `palm_path`; True where `until()`, checked every few steps, ended it
        early."""
        c = {"physicsClientId": self.cid}
        steps = max(1, round(seconds / self.physics.time_step))
        floating = palm_path is not None and self.kuka is None
        # the palm keeps its orientation along the path: its inertial offset is rotated once, not every step
        offset = self._com(np.zeros(3), quat) if floating else None
        for k in range(steps):
            if palm_path is not None:
                target = palm_path[min(k * len(palm_path) // steps, len(palm_path) - 1)]
                if floating:
                    com = np.asarray(target) + offset
                    p.changeConstraint(self.palm, com, quat, maxForce=self.physics.palm_force, **c)
                elif k % 8 == 0:  # the arm's motors follow the palm path by IK
                    self._track_arm(target, quat)
            p.stepSimulation(**c)
            self.steps += 1
            if until is not None and k % DROP_CHECK_EVERY == DROP_CHECK_EVERY - 1 and until():
                return True
        return False

    def _hold(self) -> int:
        """A constraint fixing the object where it now is, in the world."""
        c = {"physicsClientId": self.cid}
        assert self.object is not None
        pos, orn = p.getBasePositionAndOrientation(self.object, **c)
        return p.createConstraint(
            self.object, -1, -1, -1, p.JOINT_FIXED, (0, 0, 0), (0, 0, 0), pos, childFrameOrientation=orn, **c
        )

    def _dropped(self) -> bool:
        """Whether the attempt can no longer lift the object: it lies still under half the success height,
        too slow to rise past it on its own, and no link of the hand is within DROP_CLEARANCE of it."""
        c = {"physicsClientId": self.cid}
        if self.object is None:
            return True
        if (
            p.getBasePositionAndOrientation(self.object, **c)[0][2] - self.rest_z
            > self.physics.success_height / 2
        ):
            return False
        if not self._at_rest():
            return False
        return not p.getClosestPoints(self.hand, self.object, DROP_CLEARANCE, **c)

    def _at_rest(self) -> bool:
        """Whether the object moves slower than AT_REST."""
        linear, angular = p.getBaseVelocity(self.object, physicsClientId=self.cid)
        return bool(np.linalg.norm(linear) < AT_REST[0] and np.linalg.norm(angular) < AT_REST[1])

    def _track_arm(self, palm: np.ndarray, quat: np.ndarray) -> None:
        c = {"physicsClientId": self.cid}
        flange = palm - Rotation.from_quat(quat).apply([0, 0, FLANGE_TO_PALM])
        q = p.calculateInverseKinematics(self.kuka, KUKA_EE, flange, quat, maxNumIterations=20, **c)
        for j, angle in zip(self.arm_joints, q, strict=False):
            p.setJointMotorControl2(self.kuka, j, p.POSITION_CONTROL, angle, force=300, **c)

    def fingers_touching(self) -> int:
        if self.object is None:
            return 0
        links = {pt[3] for pt in p.getContactPoints(self.hand, self.object, physicsClientId=self.cid)}
        return len({self.finger_of_link[link] for link in links if link in self.finger_of_link})

    def attempt(self, position: np.ndarray, quat: np.ndarray, joints: np.ndarray) -> GraspOutcome:
        """Preshape at the palm pose, close, lift, hold; the label is the object's rise and finger contact."""
        c = {"physicsClientId": self.cid}
        ph = self.physics
        self._renew_object()
        for j, angle in zip(self.joint_ids, joints, strict=True):
            p.resetJointState(self.hand, j, angle, **c)
        why = self._set_palm(np.asarray(position), np.asarray(quat))
        if why:
            return GraspOutcome(False, 0.0, 0, why)
        why = self._penetration()
        if why:
            return GraspOutcome(False, 0.0, 0, why)
        # approach: from a standoff back along the palm normal (palm +x faces the object) in to the preshape
        normal = Rotation.from_quat(quat).apply([1.0, 0.0, 0.0])
        start = np.asarray(position) - normal * ph.approach_distance
        for j, angle in zip(self.joint_ids, joints, strict=True):  # hold the preshape on the way in
            p.setJointMotorControl2(self.hand, j, p.POSITION_CONTROL, angle, force=ph.close_force, **c)
        if self._set_palm(start, np.asarray(quat)):
            return GraspOutcome(False, 0.0, 0, "approach start unreachable by the arm")
        self._step(
            ph.approach_time, start + np.linspace(0, 1, 32)[:, None] * (np.asarray(position) - start), quat
        )
        return self._close_and_lift(np.asarray(position), np.asarray(quat), joints)

    def _close_and_lift(self, position: np.ndarray, quat: np.ndarray, joints: np.ndarray) -> GraspOutcome:
        """From the preshape at the palm pose: close, lift the palm 15 cm, hold; label by rise and contact."""
        c = {"physicsClientId": self.cid}
        ph = self.physics
        closed = np.where(
            np.isin(np.arange(16), [0, 4, 8, 12]), joints, UPPER
        )  # spread joints keep the preshape
        for j, target in zip(self.joint_ids, closed, strict=True):
            p.setJointMotorControl2(
                self.hand,
                j,
                p.POSITION_CONTROL,
                target,
                force=ph.close_force,
                maxVelocity=ph.close_speed,
                **c,
            )
        if self.held:  # held until a finger touches it, then free to shift into the closing hand
            hold, before = self._hold(), self.steps
            self._step(ph.close_time, until=lambda: self.fingers_touching() > 0)
            p.removeConstraint(hold, **c)
            left = ph.close_time - (self.steps - before) * ph.time_step
            if left > ph.time_step / 2:
                self._step(left)
        else:
            self._step(ph.close_time)
        path = position + np.linspace(0, 1, 64)[:, None] * np.array([0.0, 0.0, ph.lift_height])
        until = self._dropped if ph.stop_when_dropped else None
        dropped = self._step(ph.lift_time, path, quat, until) or self._step(
            ph.hold_time, path[-1:], quat, until
        )
        if ph.shake and not dropped:
            shake = path[-1] + 0.03 * np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 0]])
            self._step(1.0, shake, quat)
        if self.object is None:
            return GraspOutcome(False, 0.0, 0, "no object")
        lift = p.getBasePositionAndOrientation(self.object, **c)[0][2] - self.rest_z
        fingers = self.fingers_touching()
        if lift <= ph.success_height:
            return GraspOutcome(False, lift, fingers, "object not lifted")
        if fingers < ph.min_fingers:
            return GraspOutcome(False, lift, fingers, f"only {fingers} finger(s) touching")
        return GraspOutcome(True, lift, fingers, "")

    # ------------------------------------------------------------------ planned configurations (arm mode)

    def _set_configuration(self, arm: np.ndarray, hand: np.ndarray) -> None:
        """Put arm and hand at these joints at once, their motors holding them there."""
        c = {"physicsClientId": self.cid}
        for j, angle in zip(self.arm_joints, arm, strict=True):
            p.resetJointState(self.kuka, j, angle, **c)
            p.setJointMotorControl2(self.kuka, j, p.POSITION_CONTROL, angle, force=300, **c)
        self._hand_to_flange()
        for j, angle in zip(self.joint_ids, hand, strict=True):
            p.resetJointState(self.hand, j, angle, **c)
            p.setJointMotorControl2(
                self.hand, j, p.POSITION_CONTROL, angle, force=self.physics.close_force, **c
            )

    def _robot_collides(self) -> str:
        """'' or what the arm or hand penetrates (object or table) deeper than the physics tolerance."""
        c = {"physicsClientId": self.cid}
        p.performCollisionDetection(**c)
        for body, what in ((self.object, "object"), (self.table, "table")):
            if body is None:
                continue
            for robot, links in ((self.hand, None), (self.kuka, range(len(self.arm_joints)))):
                if self._deep_contacts(robot, body, links):
                    return f"{'hand' if robot == self.hand else 'arm'} penetrates the {what}"
        return ""

    def path_collision(self, arm: np.ndarray, hand: np.ndarray, steps: int = 32) -> tuple[float, str]:
        """The straight joint-space path from the parked arm (joints 0, the hand open: 0 within its limits)
        to a configuration, checked at `steps` points: the first fraction of the path where arm or hand
        collides, and with what (nan and '' when clear). No motion planner: the paper sets the planned
        configuration."""
        if self.kuka is None:
            raise ValueError("path checks need the arm (mode 'arm')")
        if self._shifted:  # the path is checked against the object where it settled
            self._renew_object()
        p.restoreState(self._state, physicsClientId=self.cid)
        start = np.concatenate([np.zeros(len(arm)), np.clip(np.zeros(16), LOWER, UPPER)])
        target = np.concatenate([arm, hand])
        for t in np.linspace(0.0, 1.0, steps + 1)[1:]:
            q = start + t * (target - start)
            self._set_configuration(q[: len(arm)], q[len(arm) :])
            why = self._robot_collides()
            if why:
                return float(t), why
        return float("nan"), ""

    def attempt_configuration(
        self, arm: np.ndarray, hand: np.ndarray, shift: tuple[float, float, float] = (0.0, 0.0, 0.0)
    ) -> GraspOutcome:
        """Set the planned arm-hand configuration, close, lift 15 cm, hold. A configuration that penetrates
        the object or the table fails as it is: a real arm would have struck it on the way. `shift`: the
        object where it settled, moved and turned on the table (`_renew_object`)."""
        if self.kuka is None:
            raise ValueError("planned configurations need the arm (mode 'arm')")
        self._renew_object(shift)  # a new body at rest: no contacts cached from the attempts before this one
        self._set_configuration(arm, hand)
        why = self._robot_collides()
        if why:
            return GraspOutcome(False, 0.0, 0, f"planned configuration: {why}")
        position, quat = self.palm_link_pose()
        return self._close_and_lift(position, quat, hand)
