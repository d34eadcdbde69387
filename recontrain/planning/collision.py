"""Object collision models for grasp synthesis, both as differentiable world-frame SDFs in metres:
the learned PointSDF of the observed cloud (Reconstruction-Grasping) and the partial cloud itself voxelised at
32^3 (Partial-View-Grasping)."""

from __future__ import annotations

import math
from collections.abc import Callable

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
    hull_slack: float | None = None,
    embedding: torch.Tensor | None = None,
) -> tuple[WorldSdf, SampledSdf | None]:
    """PointSDF's SDF of one cloud, in metres, and (lattice > 0) a cheap stand-in for it: the network sampled
    once on a lattice^3 grid over the reconstruction volume, which finds each link's nearest points where the
    network itself is then asked. Outside the volume the network never saw a label, so a point there is
    answered from its projection onto the volume (`beyond_volume`). With `hull_slack` (metres), both are
    bounded from below by the distance to the cloud's visual hull less the slack (`visual_hull_distance`).
    `embedding`: the encoder's [1, E] of the cloud (in eval mode), where the caller has it already."""
    net.eval()
    cloud = torch.as_tensor(points, dtype=torch.float32, device=device)[None]
    if embedding is None:
        with torch.no_grad():
            embedding = net.encoder(cloud)
    center = torch.as_tensor(volume.center, dtype=torch.float64)
    hull = None if hull_slack is None else visual_hull_distance(points, frame)

    def carved(p: torch.Tensor, value: torch.Tensor) -> torch.Tensor:
        """The SDF [...] (object units) at object-frame points p [..., 3], raised to the hull's bound."""
        if hull is None:
            return value
        return torch.maximum(value, (hull(p) - hull_slack) * frame.scale)

    def sdf(world: torch.Tensor) -> torch.Tensor:
        p = frame.to_object(world)
        outside = volume.distance(p)
        value = outside.clone()
        # the network only for points within a half-side of the volume: most of the arm is farther, and there
        # the distance to the volume is as good a bound
        near = outside < volume.half
        if near.any():
            c = center.to(p)
            on_cube = c + (p[near] - c).clamp(-volume.half, volume.half)
            q = on_cube.reshape(1, -1, 3).to(device=device, dtype=torch.float32)
            inner = net.decode(embedding, cloud, q)[0].to(world)
            value = value.masked_scatter(near, beyond_volume(inner, outside[near]))
        return carved(p, value) / frame.scale

    if not lattice:
        return sdf, None
    axes = [torch.linspace(float(volume.lo[k]), float(volume.hi[k]), lattice) for k in range(3)]
    nodes = torch.stack(torch.meshgrid(*axes, indexing="ij"), -1).reshape(1, -1, 3)
    with torch.no_grad():
        values = net.decode(embedding, cloud, nodes.to(device))[0].cpu().to(torch.float64)
        values = carved(nodes[0].to(torch.float64), values).reshape(lattice, lattice, lattice)
    return sdf, SampledSdf(values, volume, frame, align_corners=True)


def visual_hull_distance(
    points: np.ndarray, frame: ObjectFrame, chunk: int = 4096
) -> Callable[[torch.Tensor], torch.Tensor]:
    """Object-frame points [..., 3] -> [...] metres to the cloud's visual hull: the union of the rays from the
    camera through each cloud point. Every part of the object the camera could see lies on one of those rays,
    so this is a lower bound on the distance to it, up to the rays' spacing (a few mm at the 1,000 points of
    a cloud) and any edge the sensor missed; the object must be wholly in view and unoccluded, as it is in
    the trials. Off the silhouette it is near the true distance, where PointSDF, trained on clamped labels,
    puts false surfaces (docs/experiments.md, "Planner settings on the validation objects")."""
    center = torch.as_tensor(frame.center)
    cam = torch.as_tensor(points, dtype=torch.float64) / frame.scale + center
    rays = cam / torch.linalg.norm(cam, dim=-1, keepdim=True)  # [M, 3] unit, from the camera

    def distance(p: torch.Tensor) -> torch.Tensor:
        flat = (p.reshape(-1, 3) / frame.scale + center.to(p)).to(torch.float64)  # camera frame, metres
        out = []
        for part in flat.split(chunk):  # [chunk, M] at a time: the planner's seed pools are 10^5 points
            along = part @ rays.T
            square = (part**2).sum(-1, keepdim=True)
            # behind the camera the nearest point of a ray is the camera itself
            perp = torch.where(along > 0, square - along**2, square)
            out.append(torch.sqrt(perp.amin(-1).clamp(min=1e-18)))
        return torch.cat(out).reshape(p.shape[:-1]).to(p.dtype)

    return distance


def beyond_volume(inner: torch.Tensor, outside: torch.Tensor) -> torch.Tensor:
    """The SDF at points `outside` (>= 0) the cube, from its values `inner` at their projections onto the
    cube. For an object inside the (convex) cube, the projection makes an obtuse angle with every object
    point, so the true distance is at least sqrt(outside^2 + inner^2): a lower bound equal to `inner` on the
    cube. The distance to the cube alone would put a false surface on its faces, which held the hand
    centimetres off the object (docs/experiments.md, "Learned SDF beyond the volume")."""
    # clamped away from 0: torch.where would carry the unused branch's NaN gradient of sqrt(0)
    lifted = torch.sqrt((outside**2 + inner.clamp(min=0) ** 2).clamp(min=1e-18))
    return torch.where(inner > 0, lifted, inner + outside)


class SampledSdf:
    """A world-frame SDF in metres from object-frame values on a grid [R, R, R] ([x, y, z] storage) that
    spans the volume: trilinear inside, outside from the value on the volume's face (`beyond_volume`). The
    grid stays readable (`values`, object units), so the planner can mesh what it stands in for."""

    def __init__(self, values: torch.Tensor, volume: Volume, frame: ObjectFrame, align_corners: bool):
        self.values, self.volume, self.frame, self.align_corners = (
            values.to(torch.float64),
            volume,
            frame,
            align_corners,
        )
        self._grid = self.values[None, None]
        self._center = torch.as_tensor(volume.center, dtype=torch.float64)
        n = self.values.shape[0]
        spacing = 2 * volume.half / (n - 1 if align_corners else n) / frame.scale  # metres between nodes
        self.error = math.sqrt(3) * spacing
        """Metres this can read above an SDF of slope at most 1 that it samples: a trilinear value is a mean
        of the 8 nodes of a cell, each within a cell's diagonal of the point, so at most that much above."""

    def __call__(self, world: torch.Tensor) -> torch.Tensor:
        p = self.frame.to_object(world)
        # grid_sample's (x, y, z) index the last three axes from the back: [x, y, z] storage is (D, H, W)
        g = ((p - self._center.to(p)) / self.volume.half).flip(-1).reshape(1, 1, 1, -1, 3).to(self._grid)
        value = F.grid_sample(
            self._grid, g, mode="bilinear", padding_mode="border", align_corners=self.align_corners
        )
        return (
            beyond_volume(value.reshape(p.shape[:-1]).to(world), self.volume.distance(p)) / self.frame.scale
        )


def partial_view_sdf(points: np.ndarray, frame: ObjectFrame) -> WorldSdf:
    """The SDF of the observed points alone, voxelised at 32^3 as VoxelCNN's input (the paper's baseline):
    signed Euclidean distance transform of the voxels, trilinear between voxel centres, in metres."""
    occ = voxelize(torch.as_tensor(points, dtype=torch.float32)[None])[0, 0].numpy() > 0
    grid = occ.shape[0]
    voxel = 1.0 / 26  # voxelize puts the unit box into the central 26^3
    outside = ndimage.distance_transform_edt(~occ)
    inside = ndimage.distance_transform_edt(occ)
    spans = Volume((0.0, 0.0, 0.0), grid * voxel / 2)  # the voxel grid, centred on the cloud
    return SampledSdf(torch.as_tensor((outside - inside) * voxel), spans, frame, align_corners=False)
