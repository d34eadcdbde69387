"""The KUKA iiwa with the Allegro hand on its flange as one differentiable model: 23 joints (7 arm, then the
16 Allegro joints in recongen.robots order), the palm pose and a fixed set of surface points per link.

The mount is the grasps stage's: the Allegro palm_link frame sits FLANGE_TO_PALM along the flange's z axis,
with the flange's orientation.
"""

from __future__ import annotations

import contextlib
import functools
import logging
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
import trimesh

from recongen.robots import ALLEGRO_JOINTS, FLANGE_TO_PALM, allegro_urdf, kuka_urdf
from recongen.urdf import Geometry, link_geometry
from recontrain.planning.kinematics import Chain

ARM_FLANGE = "lbr_iiwa_link_7"
CHECK_SPACING = 0.003
"""Metres between the points a penetration check tests (`link_check_points`): finer than the 3 mm depth the
trials judge, where the planner's 64 points a link leave up to 2 cm of a link's hull between them
(docs/experiments.md, "Penetration checked on dense link points")."""


@dataclass
class Kinematics:
    """One FK pass of the arm-hand model for [B, 23] configurations."""

    poses: dict[str, torch.Tensor]
    """Link -> [B, 4, 4] world pose."""
    palm: torch.Tensor
    """[B, 4, 4] Allegro palm_link pose."""
    axes: torch.Tensor
    """[B, 23, 3] every joint's world axis, in q's columns."""
    at: torch.Tensor
    """[B, 23, 3] a point on each joint's axis."""


def _mesh_of(shape: Geometry) -> trimesh.Trimesh:
    """A link's shape as a mesh in the link frame."""
    if shape.kind == "box":
        mesh = trimesh.creation.box(shape.size)
    elif shape.kind == "sphere":
        mesh = trimesh.creation.icosphere(2, radius=shape.radius)
    elif shape.kind == "cylinder":
        mesh = trimesh.creation.cylinder(shape.radius, shape.length)
    else:
        mesh = trimesh.load(shape.mesh_file, force="mesh").apply_scale(shape.scale)
    return mesh.apply_transform(shape.origin)


@contextlib.contextmanager
def _quiet_trimesh() -> Iterator[None]:
    log = logging.getLogger("trimesh")
    before = log.level
    log.setLevel(logging.ERROR)
    try:
        yield
    finally:
        log.setLevel(before)


def _link_meshes(urdf: Path | str) -> Iterator[tuple[str, trimesh.Trimesh]]:
    """Each link with geometry, and its shape as a mesh in the link frame."""
    for link, shape in link_geometry(urdf).items():
        mesh = _mesh_of(shape)
        if mesh.area > 0:
            yield link, mesh


def link_surface_points(urdf: Path | str, per_link: int = 64, seed: int = 0) -> dict[str, np.ndarray]:
    """Link name -> [per_link, 3] points spread over its collision geometry (the visual one where a link has
    no collision element), in the link frame; links without geometry are left out."""
    out = {}
    for link, mesh in _link_meshes(urdf):
        # farthest-point subset of a dense sample: even coverage, so no face of a link is left unguarded
        with _quiet_trimesh():  # it warns when its rejection sampling keeps fewer: the points below suffice
            dense, _ = trimesh.sample.sample_surface_even(mesh, 20 * per_link, seed=seed)
        if len(dense) < per_link:
            dense, _ = trimesh.sample.sample_surface(mesh, 20 * per_link, seed=seed)
        pick = [0]
        d = np.linalg.norm(dense - dense[0], axis=1)
        for _ in range(per_link - 1):
            pick.append(int(d.argmax()))
            d = np.minimum(d, np.linalg.norm(dense - dense[pick[-1]], axis=1))
        out[link] = dense[pick]
    return out


def link_check_points(
    urdf: Path | str, spacing: float = CHECK_SPACING, seed: int = 0
) -> dict[str, np.ndarray]:
    """Link name -> [n, 3] points about `spacing` apart over its collision geometry (as in
    `link_surface_points`), its convex hull's vertices, its extremities, among them; in the link frame."""
    out = {}
    for link, mesh in _link_meshes(urdf):
        with _quiet_trimesh():  # it warns when its rejection sampling keeps fewer: the spacing still holds
            even, _ = trimesh.sample.sample_surface_even(
                mesh, int(np.ceil(mesh.area / spacing**2)), radius=spacing / 2, seed=seed
            )
        out[link] = np.concatenate([even, mesh.convex_hull.vertices])
    return out


class ArmHand:
    """FK of arm and hand together; configurations are [B, 23]: 7 arm joints, then ALLEGRO_JOINTS."""

    def __init__(self, points_per_link: int = 64, dtype: torch.dtype = torch.float64):
        self.arm, self.hand = Chain(kuka_urdf(), dtype), Chain(allegro_urdf(), dtype)
        if self.hand.joint_names != ALLEGRO_JOINTS:  # the URDF's order is the one the grasps stage records
            self._hand_cols = [self.hand.joint_names.index(j) for j in ALLEGRO_JOINTS]
        else:
            self._hand_cols = list(range(16))
        self.n_arm = len(self.arm.joint_names)
        self.lower = np.concatenate([self.arm.lower, self.hand.lower[self._hand_cols]])
        self.upper = np.concatenate([self.arm.upper, self.hand.upper[self._hand_cols]])
        mount = np.eye(4)
        mount[2, 3] = FLANGE_TO_PALM
        self.mount = torch.tensor(mount, dtype=dtype)
        """The flange-to-palm_link transform."""
        points = {**link_surface_points(kuka_urdf(), points_per_link),
                  **link_surface_points(allegro_urdf(), points_per_link)}  # fmt: skip
        self.link_names = [n for n in [*self.arm.links, *self.hand.links] if n in points]
        self._points = torch.tensor(np.stack([points[n] for n in self.link_names]), dtype=dtype)

        # which of q's 23 columns move each link: the Jacobian's sparsity, fixed by the trees
        hand_to_q = [self.n_arm + self._hand_cols.index(c) for c in range(16)]
        self._moved_by = torch.zeros(len(self.link_names), 23, dtype=dtype)
        for i, n in enumerate(self.link_names):
            cols = self.arm.ancestors[n] if n in self.arm.ancestors else [*range(self.n_arm)]
            if n in self.hand.ancestors:
                cols = cols + [hand_to_q[c] for c in self.hand.ancestors[n]]
            self._moved_by[i, cols] = 1.0

    @functools.cached_property
    def _check_points(self) -> dict[str, torch.Tensor]:
        """`link_check_points` of every link with geometry, built on first use (about half a second)."""
        points = {**link_check_points(kuka_urdf()), **link_check_points(allegro_urdf())}
        return {n: torch.tensor(points[n], dtype=self._points.dtype) for n in self.link_names}

    def check_points(self, q: torch.Tensor, base: torch.Tensor | None = None) -> torch.Tensor:
        """[N, 3] every link's `link_check_points` in the world for one configuration q [23]: for judging a
        plan (how deep it reaches into an object), not for the solver's constraints."""
        poses = self.forward(q[None], base)
        parts = [p @ poses[n][0, :3, :3].T + poses[n][0, :3, 3] for n, p in self._check_points.items()]
        return torch.cat(parts)

    def state(self, q: torch.Tensor, base: torch.Tensor | None = None) -> Kinematics:
        """One FK pass for [B, 23] configurations: link poses, joint axes and points, the palm."""
        arm, arm_axes, arm_at = self.arm.forward_with_axes(q[:, : self.n_arm], base)
        palm = arm[ARM_FLANGE] @ self.mount.to(q)
        hand_q = torch.empty_like(q[:, self.n_arm :])
        hand_q[:, self._hand_cols] = q[:, self.n_arm :]
        hand, hand_axes, hand_at = self.hand.forward_with_axes(hand_q, palm)
        axes = torch.cat([arm_axes, hand_axes[:, self._hand_cols]], 1)  # hand URDF columns -> q's
        at = torch.cat([arm_at, hand_at[:, self._hand_cols]], 1)
        return Kinematics({**arm, **hand}, palm, axes, at)

    def forward(self, q: torch.Tensor, base: torch.Tensor | None = None) -> dict[str, torch.Tensor]:
        """Link -> [B, 4, 4] world pose; `base` places the arm's base link (identity when None)."""
        return self.state(q, base).poses

    def points_of(self, k: Kinematics) -> torch.Tensor:
        """[B, L, P, 3] every link's surface points in the world, L in `link_names` order."""
        t = torch.stack([k.poses[n] for n in self.link_names], 1)  # [B, L, 4, 4]
        pts = self._points.to(t)
        return torch.einsum("blij,lpj->blpi", t[..., :3, :3], pts) + t[:, :, None, :3, 3]

    def jacobian_of(
        self, k: Kinematics, links: torch.Tensor, which: torch.Tensor, row: int = 0
    ) -> torch.Tensor:
        """[M, 3, 23] geometric Jacobians d point / d q of M link points (link index [M] into link_names,
        point index [M]) of configuration `row` of `k`; revolute joints only (iiwa and Allegro)."""
        with torch.no_grad():
            t = torch.stack([k.poses[self.link_names[i]][row] for i in links.tolist()])  # [M, 4, 4]
            local = self._points.to(t)[links, which]
            world = torch.einsum("mij,mj->mi", t[:, :3, :3], local) + t[:, :3, 3]
            axes, at = k.axes[row].detach(), k.at[row].detach()
            jac = torch.linalg.cross(axes[None].expand(len(links), -1, -1), world[:, None] - at[None], dim=-1)
            return (jac * self._moved_by.to(jac)[links][..., None]).transpose(1, 2)

    def point_jacobian(
        self, q: torch.Tensor, links: torch.Tensor, which: torch.Tensor, base: torch.Tensor | None = None
    ) -> torch.Tensor:
        """For one configuration q [23]: the Jacobians [M, 3, 23] of M link points (see jacobian_of)."""
        return self.jacobian_of(self.state(q[None], base), links, which)

    def palm(self, q: torch.Tensor, base: torch.Tensor | None = None) -> torch.Tensor:
        """[B, 4, 4] pose of the Allegro palm_link frame."""
        arm = self.arm.forward(q[:, : self.n_arm], base)
        return arm[ARM_FLANGE] @ self.mount.to(q)

    def link_points(self, q: torch.Tensor, base: torch.Tensor | None = None) -> torch.Tensor:
        """[B, L, P, 3] every link's surface points in the world, L in `link_names` order."""
        return self.points_of(self.state(q, base))
