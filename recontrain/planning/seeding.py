"""Seeds for grasp synthesis: grasp configs drawn from the prior's side-grasp component, turned into whole
arm-hand configurations by inverse kinematics of the arm (damped least squares on the torch FK), the palm kept
above the table."""

from __future__ import annotations

from collections.abc import Callable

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
    """7 arm joints putting the palm at `target` (4x4, or [B, 4, 4] for a batch solved at once: [B, 7]) as
    nearly as the arm reaches, within joint limits."""
    targets = np.asarray(target, dtype=np.float64).reshape(-1, 4, 4)
    q = np.repeat(q0.astype(np.float64)[None], len(targets), 0)
    b = torch.as_tensor(base, dtype=torch.float64)
    lo, hi = robot.arm.lower, robot.arm.upper
    active = np.ones(len(targets), bool)  # a solved pose stops moving, as the one-target solve would
    for _ in range(iterations):
        poses, axes, at = robot.arm.forward_with_axes(torch.from_numpy(q[active]), b)
        palm = (poses[ARM_FLANGE] @ robot.mount).numpy()
        t = targets[active]
        err_p = t[:, :3, 3] - palm[:, :3, 3]
        err_r = Rotation.from_matrix(t[:, :3, :3] @ palm[:, :3, :3].transpose(0, 2, 1)).as_rotvec()
        err = np.concatenate([err_p, 0.3 * err_r], 1)  # 0.3 m per radian: position first
        done = (np.linalg.norm(err_p, axis=1) < 1e-4) & (np.linalg.norm(err_r, axis=1) < 1e-3)
        a, o = axes.numpy(), at.numpy()  # [B, 7, 3]; the Jacobian is [B, 6, 7]
        jac = np.concatenate([np.cross(a, palm[:, None, :3, 3] - o), 0.3 * a], 2).transpose(0, 2, 1)
        jjt = jac @ jac.transpose(0, 2, 1) + 1e-3 * np.eye(6)
        dq = (jac.transpose(0, 2, 1) @ np.linalg.solve(jjt, err[..., None]))[..., 0]
        rows = np.flatnonzero(active)
        q[rows[~done]] = np.clip(q[rows[~done]] + dq[~done], lo, hi)
        active[rows[done]] = False
        if not active.any():
            break
    return q[0] if np.ndim(target) == 2 else q


def prior_seeds(
    prior: TorchPrior,
    robot: ArmHand,
    frame: ObjectFrame,
    base: np.ndarray,
    n: int,
    rng: np.random.Generator,
    table_top: float = 0.0,
    clearance: float = 0.05,
    score: Callable[[torch.Tensor], torch.Tensor] | None = None,
    pool: int = 1,
    component: int | None = -1,
) -> list[np.ndarray]:
    """n arm-hand configurations [23] from grasp configs drawn from the prior: its side-grasp component (-1,
    the paper's), another component, or the whole mixture (None). A palm below the table plus the clearance
    is lifted to it before the IK. With `score` ([B, 23] reached configurations -> [B], higher better),
    `pool` * n configs are drawn, all solved by one batched IK, and the n best scored are kept, best first:
    the optimiser starts where the arm reaches, clear of the table, and the classifier and the prior already
    agree, rather than wherever a draw fell."""
    side = prior.side_component if component == -1 else component
    configs = prior.sample(side, n * max(pool, 1) if score is not None else n, rng)
    targets = np.stack([palm_target(c, frame) for c in configs])
    targets[:, 2, 3] = np.maximum(targets[:, 2, 3], table_top + clearance)
    q = np.zeros((len(configs), 23))
    q[:, :7] = arm_ik(robot, targets, base)
    q[:, PROXIMAL_COLUMNS] = configs[:, 6:]
    q = np.clip(q, robot.lower, robot.upper)
    if score is not None and len(q) > n:
        with torch.no_grad():
            values = score(torch.as_tensor(q, dtype=torch.float64)).numpy()
        q = q[np.argsort(-values, kind="stable")]
    return list(q[:n])
