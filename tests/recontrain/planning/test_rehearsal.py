"""Rehearsals: a reconstruction's lattice meshed where the camera saw it, set on the table in pybullet, and a
planned configuration closed and lifted on it before the robot runs it."""

from __future__ import annotations

import numpy as np
import pybullet as pb
import pytest
import torch
from scipy.spatial.transform import Rotation

from recongen.grasps.planner import _frame
from recongen.grasps.settings import PhysicsSettings
from recongen.grasps.sim import GraspOutcome
from recongen.volume import DEFAULT_VOLUME
from recontrain.planning.collision import SampledSdf
from recontrain.planning.frames import ObjectFrame
from recontrain.planning.rehearsal import Rehearsal, lattice_surface, shifts_of

HALF = np.array([0.025, 0.025, 0.04])  # a 5 x 5 x 8 cm box
CENTRE = np.array([0.01, -0.02, 0.04])  # resting on the table
EYE, R_WC = np.array([0.0, -0.3, 0.5]), Rotation.from_euler("x", -145, degrees=True).as_matrix()
FRAME = ObjectFrame(R_WC, EYE, (CENTRE - EYE) @ R_WC, 8.0)  # a camera looking down at the box, as the trials'


def _box_lattice(n: int = 16, centre: np.ndarray = CENTRE) -> SampledSdf:
    """The box's SDF (object units) on an n^3 lattice over the volume, in FRAME's object frame."""
    axes = [np.linspace(DEFAULT_VOLUME.lo[k], DEFAULT_VOLUME.hi[k], n) for k in range(3)]
    nodes = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    world = (nodes / FRAME.scale + FRAME.center) @ FRAME.r_wc.T + FRAME.eye
    q = np.abs(world - centre) - HALF
    box = np.linalg.norm(np.maximum(q, 0), axis=-1) + np.minimum(q.max(-1), 0)
    values = torch.tensor((box * FRAME.scale).reshape(n, n, n))
    return SampledSdf(values, DEFAULT_VOLUME, FRAME, align_corners=True)


@pytest.fixture(scope="module")
def rehearsal():
    r = Rehearsal(PhysicsSettings())
    yield r
    r.close()


def test_the_lattice_surface_lies_on_the_box_in_the_world() -> None:
    vertices = lattice_surface(_box_lattice(24))
    q = np.abs(vertices - CENTRE) - HALF
    distance = np.abs(np.linalg.norm(np.maximum(q, 0), axis=-1) + np.minimum(q.max(-1), 0))
    cell = 2 * DEFAULT_VOLUME.half / 23 / FRAME.scale  # metres between lattice points
    assert len(vertices) > 100 and distance.max() < cell  # marching cubes cuts the box's edges by < a cell
    assert np.abs(vertices.mean(0) - CENTRE).max() < 0.005


def test_a_staged_reconstruction_rests_on_the_table_where_it_was_seen(rehearsal: Rehearsal) -> None:
    assert rehearsal.stage(_box_lattice()) == ""
    position, _ = pb.getBasePositionAndOrientation(rehearsal.sim.object, physicsClientId=rehearsal.sim.cid)
    assert np.allclose(position[:2], CENTRE[:2], atol=0.005)
    assert position[2] == pytest.approx(CENTRE[2], abs=0.01)  # the hull's bottom on the table


def test_rehearsals_report_what_the_trial_would(rehearsal: Rehearsal) -> None:
    sim = rehearsal.sim
    assert rehearsal.stage(_box_lattice()) == ""
    down = Rotation.from_matrix(_frame(np.array([0, 0, -1.0]), np.array([1.0, 0, 0]))).as_quat()

    def arm_at(z: float) -> np.ndarray:
        sim._park()
        assert sim._set_palm(np.array([CENTRE[0], CENTRE[1], z]), down) == ""
        return np.array([pb.getJointState(sim.kuka, j, physicsClientId=sim.cid)[0] for j in sim.arm_joints])

    inside, above = arm_at(0.04), arm_at(0.30)
    assert rehearsal(np.concatenate([inside, np.zeros(16)])) == (
        "planned configuration: hand penetrates the object",
        0,
    )
    assert rehearsal(np.concatenate([above, np.zeros(16)])) == ("object not lifted", 0)


def test_nothing_to_rehearse_on_without_a_surface(rehearsal: Rehearsal) -> None:
    empty = SampledSdf(torch.ones(8, 8, 8), DEFAULT_VOLUME, FRAME, align_corners=True)
    assert rehearsal.stage(empty) == "no reconstructed surface above the table"
    with pytest.raises(RuntimeError, match="stage a reconstruction"):
        rehearsal(np.zeros(23))
    below = _box_lattice(centre=np.array([0.0, 0.0, -0.06]))  # all of it under the table top
    assert rehearsal.stage(below) == "no reconstructed surface above the table"


def test_shifted_rehearsals_go_evenly_around_and_turn_both_ways() -> None:
    shifts = np.array(shifts_of(5, 0.004, 0.035))
    assert shifts.shape == (5, 3) and not shifts[0].any()  # the first where the shape was seen
    assert np.allclose(np.linalg.norm(shifts[1:, :2], axis=1), 0.004)
    assert np.allclose(shifts[1:, :2].sum(0), 0.0, atol=1e-12)  # evenly around it
    assert np.allclose(shifts[1:, 2], [0.035, -0.035, 0.035, -0.035])
    assert shifts_of(1, 0.004, 0.035) == ((0.0, 0.0, 0.0),)


def test_a_held_rehearsal_stages_its_shape_unsettled(rehearsal: Rehearsal) -> None:
    assert rehearsal.stage(_box_lattice(), hold=True) == ""
    assert rehearsal.sim.held and rehearsal.sim.settling_steps == 0
    assert rehearsal.stage(_box_lattice()) == "" and not rehearsal.sim.held


def test_a_plan_passes_only_if_it_lifts_the_shape_at_every_shift(rehearsal: Rehearsal, monkeypatch) -> None:
    assert rehearsal.stage(_box_lattice(), shifts=shifts_of(3, 0.004, 0.035)) == ""
    tried, fails = [], {}

    def attempt(arm, hand, shift):  # drops the shape at the shifts in `fails`
        tried.append(shift)
        lifted = shift not in fails
        return GraspOutcome(lifted, 0.1 if lifted else 0.0, 3, "" if lifted else "object not lifted")

    monkeypatch.setattr(rehearsal.sim, "attempt_configuration", attempt)
    assert rehearsal(np.zeros(23)) == ("", 3) and tried == list(rehearsal.shifts)
    tried.clear()
    fails[rehearsal.shifts[1]] = True
    assert rehearsal(np.zeros(23)) == ("object not lifted (moved, rehearsal 2)", 1)
    assert tried == list(rehearsal.shifts[:2])  # the last is not tried
    tried.clear()
    fails[rehearsal.shifts[0]] = True
    assert rehearsal(np.zeros(23)) == ("object not lifted", 0) and len(tried) == 1
