"""Seeds for grasp synthesis: grasp configs drawn from the prior's side-grasp component, turned into whole
arm-hand configurations by inverse kinematics of the arm (damped least squares on the torch FK), the palm kept
above the table."""

from __future__ import annotations

import numpy as np
import torch
from scipy.spatial.transform import Rotation

from recontrain.models.prior import TorchPrior
from recontrain.planning.frames import PROXIMAL_COLUMNS, ObjectFrame
from recontrain.planning.robot_model import ARM_FLANGE, ArmHand

ARM_HOME = np.array([0.0, 0.6, 0.0, -1.4, 0.0, 1.1, 0.0])
"""A reaching posture of the iiwa, the start of every IK solve."""


def palm_target(config: np.ndarray, frame: ObjectFrame) -> np.ndarray:
    """The world 4x4 palm pose of a 14-D config (palm xyz and rpy in the object frame)."""
    t = np.eye(4)
    t[:3, :3] = frame.r_wc @ Rotation.from_euler("xyz", config[3:6]).as_matrix()
    t[:3, 3] = frame.r_wc @ (config[:3] / frame.scale + frame.center) + frame.eye
    return t


def arm_ik(
    robot: ArmHand, target: np.ndarray, base: np.ndarray, q0: np.ndarray = ARM_HOME, iterations: int = 100
) -> np.ndarray:
    """7 arm joints putting the palm at `target` (4x4) as nearly as the arm reaches, within joint limits."""
    q = q0.astype(np.float64).copy()
    b = torch.as_tensor(base, dtype=torch.float64)
    lo, hi = robot.arm.lower, robot.arm.upper
    for _ in range(iterations):
        poses, axes, at = robot.arm.forward_with_axes(torch.tensor(q[None]), b)
        palm = (poses[ARM_FLANGE] @ robot.mount)[0].numpy()
        err_p = target[:3, 3] - palm[:3, 3]
        err_r = Rotation.from_matrix(target[:3, :3] @ palm[:3, :3].T).as_rotvec()
        err = np.concatenate([err_p, 0.3 * err_r])  # 0.3 m per radian: position first
        if np.linalg.norm(err_p) < 1e-4 and np.linalg.norm(err_r) < 1e-3:
            break
        a, o = axes[0].numpy(), at[0].numpy()
        jac = np.concatenate([np.cross(a, palm[:3, 3] - o).T, 0.3 * a.T])  # [6, 7]
        dq = jac.T @ np.linalg.solve(jac @ jac.T + 1e-3 * np.eye(6), err)
        q = np.clip(q + dq, lo, hi)
    return q


def prior_seeds(
    prior: TorchPrior,
    robot: ArmHand,
    frame: ObjectFrame,
    base: np.ndarray,
    n: int,
    rng: np.random.Generator,
    table_top: float = 0.0,
    clearance: float = 0.05,
) -> list[np.ndarray]:
    """n arm-hand configurations [23] from side-grasp configs of the prior; a palm below the table plus the
    clearance is lifted to it before the IK."""
    seeds = []
    for config in prior.sample(prior.side_component, n, rng):
        target = palm_target(config, frame)
        target[2, 3] = max(target[2, 3], table_top + clearance)
        q = np.zeros(23)
        q[:7] = arm_ik(robot, target, base)
        q[PROXIMAL_COLUMNS] = config[6:]
        seeds.append(np.clip(q, robot.lower, robot.upper))
    return seeds
