"""Object collision models for grasp synthesis, both as differentiable world-frame SDFs in metres:
the learned PointSDF of the observed cloud (Reconstruction-Grasping) and the partial cloud itself voxelised at
32^3 (Partial-View-Grasping)."""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F
from scipy import ndimage
from torch import nn

from recongen.volume import DEFAULT_VOLUME, Volume
from recontrain.models.voxelcnn import voxelize
from recontrain.planning.frames import ObjectFrame
from recontrain.planning.synthesis import WorldSdf


def learned_sdf(
    net: nn.Module,
    points: np.ndarray,
    frame: ObjectFrame,
    device: torch.device,
    lattice: int = 0,
    volume: Volume = DEFAULT_VOLUME,
) -> tuple[WorldSdf, WorldSdf | None]:
    """PointSDF's SDF of one cloud, in metres, and (lattice > 0) a cheap stand-in for it: the network sampled
    once on a lattice^3 grid over the reconstruction volume, which finds each link's nearest points where the
    network itself is then asked. Outside the volume the network never saw a label, so there the distance to
    the volume stands in (a lower bound wherever the object lies inside it)."""
    net.eval()
    cloud = torch.as_tensor(points, dtype=torch.float32, device=device)[None]
    with torch.no_grad():
        embedding = net.encoder(cloud)

    def sdf(world: torch.Tensor) -> torch.Tensor:
        p = frame.to_object(world)
        value = volume.distance(p)
        near = value == 0  # only points in the volume go through the network: most of the arm is far away
        if near.any():
            q = p[near].reshape(1, -1, 3).to(device=device, dtype=torch.float32)
            value = value.masked_scatter(near, net.decode(embedding, cloud, q)[0].to(world))
        return value / frame.scale

    if not lattice:
        return sdf, None
    axes = [torch.linspace(float(volume.lo[k]), float(volume.hi[k]), lattice) for k in range(3)]
    nodes = torch.stack(torch.meshgrid(*axes, indexing="ij"), -1).reshape(1, -1, 3)
    with torch.no_grad():
        values = net.decode(embedding, cloud, nodes.to(device))[0].cpu().reshape(lattice, lattice, lattice)
    return sdf, _sampled(values, volume, frame, align_corners=True)


def _sampled(grid: torch.Tensor, volume: Volume, frame: ObjectFrame, align_corners: bool) -> WorldSdf:
    """A world-frame SDF in metres from object-frame values on a grid [R, R, R] ([x, y, z] storage) that
    spans the volume: trilinear inside, plus the distance to the volume outside."""
    grid = grid.to(torch.float64)[None, None]
    center = torch.as_tensor(volume.center, dtype=torch.float64)

    def sdf(world: torch.Tensor) -> torch.Tensor:
        p = frame.to_object(world)
        # grid_sample's (x, y, z) index the last three axes from the back: [x, y, z] storage is (D, H, W)
        g = ((p - center.to(p)) / volume.half).flip(-1).reshape(1, 1, 1, -1, 3).to(grid)
        value = F.grid_sample(grid, g, mode="bilinear", padding_mode="border", align_corners=align_corners)
        return (value.reshape(p.shape[:-1]).to(world) + volume.distance(p)) / frame.scale

    return sdf


def partial_view_sdf(points: np.ndarray, frame: ObjectFrame) -> WorldSdf:
    """The SDF of the observed points alone, voxelised at 32^3 as VoxelCNN's input (the paper's baseline):
    signed Euclidean distance transform of the voxels, trilinear between voxel centres, in metres."""
    occ = voxelize(torch.as_tensor(points, dtype=torch.float32)[None])[0, 0].numpy() > 0
    grid = occ.shape[0]
    voxel = 1.0 / 26  # voxelize puts the unit box into the central 26^3
    outside = ndimage.distance_transform_edt(~occ)
    inside = ndimage.distance_transform_edt(occ)
    spans = Volume((0.0, 0.0, 0.0), grid * voxel / 2)  # the voxel grid, centred on the cloud
    return _sampled(torch.as_tensor((outside - inside) * voxel), spans, frame, align_corners=False)
