"""Forward kinematics in torch, read from URDFs: batched and differentiable, for grasp synthesis (the palm
pose and every link's points as functions of the joint angles).

A `Chain` holds a URDF's joint tree; `forward(q)` gives each link frame's pose in the base frame for a batch
of configurations [B, J] (the URDF's movable joints, in `joint_names` order). Revolute, continuous, prismatic
and fixed joints; link frames are the URDF's (pybullet's `worldLinkFrame`, not its inertial frame).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from recongen.urdf import MOVABLE, joints


def _skew(axes: torch.Tensor) -> torch.Tensor:
    """[J, 3, 3] cross-product matrices of unit axes [J, 3]."""
    k = torch.zeros(len(axes), 3, 3, dtype=axes.dtype)
    k[:, 0, 1], k[:, 0, 2], k[:, 1, 2] = -axes[:, 2], axes[:, 1], -axes[:, 0]
    return k - k.transpose(1, 2)


class Chain:
    """The kinematic tree of one URDF."""

    def __init__(self, path: Path | str, dtype: torch.dtype = torch.float64):
        self.root, self.joints = joints(path)
        self.dtype = dtype
        self.joint_names = [j.name for j in self.joints if j.kind in MOVABLE]
        self.lower = np.array([j.lower for j in self.joints if j.kind in MOVABLE])
        self.upper = np.array([j.upper for j in self.joints if j.kind in MOVABLE])
        self.links = [self.root, *[j.child for j in self.joints]]
        self._origins = [torch.tensor(j.origin, dtype=dtype) for j in self.joints]
        self._axes = [torch.tensor(j.axis, dtype=dtype) for j in self.joints]
        movable = [j for j in self.joints if j.kind in MOVABLE]
        axes = torch.tensor(np.array([j.axis for j in movable]).reshape(-1, 3), dtype=dtype)
        self._k = _skew(axes)  # Rodrigues for every joint at once: R = I + sin q K + (1 - cos q) K^2
        self._k2 = self._k @ self._k
        self._prismatic_axes = axes * torch.tensor([[j.kind == "prismatic"] for j in movable], dtype=dtype)
        self._revolute = torch.tensor([j.kind != "prismatic" for j in movable])
        parent_joint = {j.child: j for j in self.joints}
        self.ancestors: dict[str, list[int]] = {}
        """Link -> the columns of q (movable joints) between the root and it."""
        for link in self.links:
            cols, at = [], link
            while at in parent_joint:
                j = parent_joint[at]
                if j.kind in MOVABLE:
                    cols.append(self.joint_names.index(j.name))
                at = j.parent
            self.ancestors[link] = cols[::-1]

    def forward(self, q: torch.Tensor, base: torch.Tensor | None = None) -> dict[str, torch.Tensor]:
        """Link name -> [B, 4, 4] pose, for q [B, J] (joint_names order); `base` [B, 4, 4] or [4, 4] places
        the root link (identity when None)."""
        return self.forward_with_axes(q, base)[0]

    def _motions(self, q: torch.Tensor) -> torch.Tensor:
        """[B, J, 4, 4]: every movable joint's motion at q, built in one batched step."""
        b, j = q.shape
        s, c = torch.sin(q)[..., None, None], torch.cos(q)[..., None, None]
        rot = torch.eye(3, dtype=q.dtype, device=q.device) + s * self._k.to(q) + (1 - c) * self._k2.to(q)
        rot = torch.where(
            self._revolute.to(q.device)[None, :, None, None],
            rot,
            torch.eye(3, dtype=q.dtype, device=q.device),
        )
        shift = q[..., None] * self._prismatic_axes.to(q)  # zero for revolute joints
        top = torch.cat([rot, shift[..., None]], -1)
        bottom = torch.tensor([0.0, 0.0, 0.0, 1.0], dtype=q.dtype, device=q.device).expand(b, j, 1, 4)
        return torch.cat([top, bottom], -2)

    def forward_with_axes(
        self, q: torch.Tensor, base: torch.Tensor | None = None
    ) -> tuple[dict[str, torch.Tensor], torch.Tensor, torch.Tensor]:
        """The link poses, and each movable joint's world axis [B, J, 3] and a point on it [B, J, 3] (for
        geometric Jacobians: a revolute joint moves a point p at axis x (p - origin))."""
        b = q.shape[0]
        motions = self._motions(q)
        eye = torch.eye(4, dtype=q.dtype, device=q.device).expand(b, 4, 4)
        poses = {self.root: eye if base is None else base.to(q).expand(b, 4, 4)}
        axes, points = [], []
        col = 0
        for joint, origin, axis in zip(self.joints, self._origins, self._axes, strict=True):
            t = poses[joint.parent] @ origin.to(q)
            if joint.kind in MOVABLE:
                axes.append(t[:, :3, :3] @ axis.to(q))
                points.append(t[:, :3, 3])
                t = t @ motions[:, col]
                col += 1
            poses[joint.child] = t
        empty = q.new_zeros(b, 0, 3)
        return poses, torch.stack(axes, 1) if axes else empty, torch.stack(points, 1) if points else empty
