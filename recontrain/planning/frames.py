"""The cloud's object frame (camera axes, the cloud's box centre, scaled to the unit box) and arm-hand
configurations seen in it: the 14-D input of the grasp classifiers and the prior."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from recongen.robots import ALLEGRO_JOINTS, PROXIMAL
from recontrain.planning.robot_model import ArmHand

PROXIMAL_COLUMNS = [7 + ALLEGRO_JOINTS.index(j) for j in PROXIMAL]
"""Where the 8 proximal Allegro joints sit in the 23-D arm-hand configuration."""


@dataclass(frozen=True)
class ObjectFrame:
    """The cloud's object frame: camera axes, the cloud's box centre, scaled to the unit box."""

    r_wc: np.ndarray
    """3x3 camera-to-world rotation (columns: the camera axes in the world)."""
    eye: np.ndarray
    center: np.ndarray
    scale: float

    def to_object(self, points: torch.Tensor) -> torch.Tensor:
        r = torch.as_tensor(self.r_wc, dtype=points.dtype)
        eye, c = (torch.as_tensor(v, dtype=points.dtype) for v in (self.eye, self.center))
        return ((points - eye) @ r - c) * self.scale


def matrix_to_rpy(r: torch.Tensor) -> torch.Tensor:
    """[B, 3, 3] -> [B, 3] roll, pitch, yaw with R = Rz(yaw) Ry(pitch) Rx(roll) (scipy's 'xyz' extrinsic),
    as the grasps stage records palm orientations."""
    roll = torch.atan2(r[:, 2, 1], r[:, 2, 2])
    pitch = torch.asin(torch.clamp(-r[:, 2, 0], -1 + 1e-9, 1 - 1e-9))
    yaw = torch.atan2(r[:, 1, 0], r[:, 0, 0])
    return torch.stack([roll, pitch, yaw], -1)


def classifier_input(
    robot: ArmHand, q: torch.Tensor, frame: ObjectFrame, base: torch.Tensor, palm: torch.Tensor | None = None
) -> torch.Tensor:
    """[B, 23] arm-hand configurations -> [B, 14] classifier inputs, differentiable; `palm` [B, 4, 4] when
    the caller's FK pass already has it."""
    palm = robot.palm(q, base) if palm is None else palm
    position = frame.to_object(palm[:, :3, 3])
    rotation = torch.as_tensor(frame.r_wc, dtype=q.dtype).T @ palm[:, :3, :3]
    return torch.cat([position, matrix_to_rpy(rotation), q[:, PROXIMAL_COLUMNS]], -1)
