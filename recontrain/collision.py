"""Object collision models for grasp synthesis, both as differentiable world-frame SDFs in metres:
the learned PointSDF of the observed cloud (Reconstruction-Grasping) and the partial cloud itself voxelised at
32^3 (Partial-View-Grasping)."""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F
from scipy import ndimage
from torch import nn

from recontrain.mise import BOX
from recontrain.synthesis import ObjectFrame, PointSdf
from recontrain.voxelcnn import voxelize


def _box_distance(p: torch.Tensor, half: float) -> torch.Tensor:
    """Distance from object-frame points to the cube [-half, half]^3 (0 inside)."""
    return torch.linalg.norm(torch.relu(p.abs() - half), dim=-1)


def learned_sdf(
    net: nn.Module, points: np.ndarray, frame: ObjectFrame, device: torch.device, lattice: int = 0
) -> tuple[PointSdf, PointSdf | None]:
    """PointSDF's SDF of one cloud, in metres, and (lattice > 0) a cheap stand-in for it: the network sampled
    once on a lattice^3 grid over the +-0.6 box, which finds each link's nearest points where the network
    itself is then asked. Outside the box the network never saw a label, so there the distance to the box
    stands in (a lower bound wherever the object lies inside the box)."""
    net.eval()
    with torch.no_grad():
        embedding = net.encoder(torch.as_tensor(points, dtype=torch.float32, device=device)[None])

    def sdf(world: torch.Tensor) -> torch.Tensor:
        p = frame.to_object(world)
        value = _box_distance(p, BOX)
        near = value == 0  # only points in the box go through the network: most of the arm is far away
        if near.any():
            q = p[near].reshape(1, -1, 3).to(device=device, dtype=torch.float32)
            value = value.masked_scatter(near, net.decode(embedding, q)[0].to(world))
        return value / frame.scale

    if not lattice:
        return sdf, None
    axis = torch.linspace(-BOX, BOX, lattice)
    nodes = torch.stack(torch.meshgrid(axis, axis, axis, indexing="ij"), -1).reshape(1, -1, 3)
    with torch.no_grad():
        values = net.decode(embedding, nodes.to(device))[0].cpu().reshape(lattice, lattice, lattice)
    return sdf, _sampled(values, BOX, frame, align_corners=True)


def _sampled(grid: torch.Tensor, half: float, frame: ObjectFrame, align_corners: bool) -> PointSdf:
    """A world-frame SDF in metres from object-frame values on a grid [R, R, R] ([x, y, z] storage) that
    spans +-half: trilinear inside, plus the distance to the grid's box outside."""
    grid = grid.to(torch.float64)[None, None]

    def sdf(world: torch.Tensor) -> torch.Tensor:
        p = frame.to_object(world)
        # grid_sample's (x, y, z) index the last three axes from the back: [x, y, z] storage is (D, H, W)
        g = (p / half).flip(-1).reshape(1, 1, 1, -1, 3).to(grid)
        value = F.grid_sample(grid, g, mode="bilinear", padding_mode="border", align_corners=align_corners)
        return (value.reshape(p.shape[:-1]).to(world) + _box_distance(p, half)) / frame.scale

    return sdf


def partial_view_sdf(points: np.ndarray, frame: ObjectFrame) -> PointSdf:
    """The SDF of the observed points alone, voxelised at 32^3 as VoxelCNN's input (the paper's baseline):
    signed Euclidean distance transform of the voxels, trilinear between voxel centres, in metres."""
    occ = voxelize(torch.as_tensor(points, dtype=torch.float32)[None])[0, 0].numpy() > 0
    grid = occ.shape[0]
    voxel = 1.0 / 26  # voxelize puts the unit box into the central 26^3
    outside = ndimage.distance_transform_edt(~occ)
    inside = ndimage.distance_transform_edt(occ)
    half = grid * voxel / 2  # the grid spans +-half in the object frame
    return _sampled(torch.as_tensor((outside - inside) * voxel), half, frame, align_corners=False)
