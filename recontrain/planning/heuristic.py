"""The heuristic planner that collected the grasp data (after Lu et al.), as a third planner of the trials: a
palm pose on a face of the cloud's box with a sampled preshape, turned into arm joints by the same inverse
kinematics that seeds the learned planners. It is the reference a learned planner must beat on the same
scenes: it sees the same cloud and knows the table as they do, and learns nothing."""

from __future__ import annotations

import time

import numpy as np
import torch
from scipy.spatial.transform import Rotation

from recongen.grasps.planner import plan_grasp
from recongen.grasps.settings import PlannerSettings
from recontrain.planning.frames import ObjectFrame
from recontrain.planning.robot_model import ArmHand
from recontrain.planning.seeding import arm_ik
from recontrain.planning.synthesis import Plan, table_sdf

DRAWS = 5
"""Grasps drawn before the last is taken, when each so far puts a link into the table or out of reach."""


def cloud_in_world(points: np.ndarray, frame: ObjectFrame) -> np.ndarray:
    """An object-frame cloud [N, 3] back in the world (metres)."""
    return (points / frame.scale + frame.center) @ frame.r_wc.T + frame.eye


def heuristic_plan(
    robot: ArmHand,
    base: np.ndarray,
    points: np.ndarray,
    frame: ObjectFrame,
    settings: PlannerSettings,
    rng: np.random.Generator,
    margin: float = 0.005,
    reach: float = 0.01,
) -> Plan:
    """A heuristic grasp of the observed cloud as an arm-hand configuration [23]. Like the data collection,
    a draw whose links reach into the table, or whose palm the arm cannot bring within `reach` (m) of its
    target, is drawn again; `probability`, `cost` and `log_prior` are NaN: it scores nothing."""
    t0 = time.perf_counter()
    world = cloud_in_world(points, frame)
    b = torch.as_tensor(base, dtype=torch.float64)
    moving = torch.tensor([bool(robot.arm.ancestors.get(n, [0])) for n in robot.link_names])  # not the base
    for draws in range(1, DRAWS + 1):  # noqa: B007 - how many it took goes into the plan's record
        g = plan_grasp(world, frame.eye, settings, rng)
        target = np.eye(4)
        target[:3, :3] = Rotation.from_quat(g.palm_quat).as_matrix()
        target[:3, 3] = g.palm_position
        q = np.clip(np.concatenate([arm_ik(robot, target, base), g.joints]), robot.lower, robot.upper)
        with torch.no_grad():
            k = robot.state(torch.as_tensor(q[None]), b)
            table = float(table_sdf(robot.points_of(k)[0][moving]).min())
            off = float(np.linalg.norm(k.palm[0, :3, 3].numpy() - g.palm_position))
        if table >= margin and off <= reach:
            break
    nan = float("nan")
    diagnostics = [{"draws": draws, "palm_off_target_m": off, "face": g.face, "top": bool(g.top)}]
    return Plan(q, nan, nan, nan, nan, table, False, time.perf_counter() - t0, draws, diagnostics)
