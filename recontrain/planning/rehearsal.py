"""A plan rehearsed before the robot runs it: the planned configuration set, closed and lifted in pybullet on
the reconstructed object, placed where the camera saw it. Only a planner with a whole shape can do this:
Reconstruction-Grasping has the learned SDF's surface, back included; the partial view has one side.

The shape is the marching-cubes surface of the learned SDF's coarse lattice (`collision.SampledSdf`, which the
planner samples once a plan anyway), as one convex hull: the grasps stage simulates each connected part of
a true object as its hull, and a reconstruction is one part. The rehearsal's physics are the trials' own, so
it knows the world's friction, torques and mass density exactly; what it does not know is the object's shape
(docs/experiments.md, "Plans rehearsed on the reconstruction").
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from skimage import measure

from recongen.grasps.settings import ObjectLoadError, PhysicsSettings
from recontrain.planning.collision import SampledSdf
from recontrain.planning.synthesis import Rehearsed

if TYPE_CHECKING:
    from recongen.grasps.sim import GraspSim

Shift = tuple[float, float, float]
"""The staged shape moved on the table by dx, dy (m) and turned by dyaw (rad) (`GraspSim._renew_object`)."""

TABLE_CLEARANCE = 0.002
"""Metres: surface below this height is the learned SDF running into the table, which it never saw."""


def shifts_of(rehearsals: int, metres: float, radians: float) -> tuple[Shift, ...]:
    """Where each of a plan's rehearsals puts the staged shape: first where it was seen, then moved `metres`
    in directions evenly around it, turned by `radians` one way and the other in turn."""
    out: list[Shift] = [(0.0, 0.0, 0.0)]
    for k in range(rehearsals - 1):
        angle = 2 * np.pi * k / (rehearsals - 1)
        out.append((metres * np.cos(angle), metres * np.sin(angle), radians * (-1) ** k))
    return tuple(out)


def lattice_surface(lattice: SampledSdf) -> np.ndarray:
    """World-frame vertices [V, 3] (metres) of the zero level set of a sampled SDF; empty when it has none."""
    values = lattice.values.cpu().numpy()
    if values.min() >= 0 or values.max() <= 0:
        return np.zeros((0, 3))
    n, lo, side = values.shape[0], lattice.volume.lo, 2 * lattice.volume.half
    step = side / (n - 1) if lattice.align_corners else side / n
    vertices, _, _, _ = measure.marching_cubes(values, 0.0, spacing=(step,) * 3)
    offset = lo if lattice.align_corners else lo + step / 2
    f = lattice.frame
    camera = (vertices + offset) / f.scale + f.center  # object units -> the camera frame, metres
    return camera @ np.asarray(f.r_wc).T + np.asarray(f.eye)


class Rehearsal:
    """Rehearsals for one plan at a time: `stage` a reconstruction in a new pybullet world, then `__call__`
    each candidate configuration on it."""

    def __init__(self, physics: PhysicsSettings):
        self.physics = physics
        self.sim: GraspSim | None = None
        self.shifts: tuple[Shift, ...] = ((0.0, 0.0, 0.0),)

    def stage(
        self, lattice: SampledSdf, hold: bool = False, shifts: tuple[Shift, ...] = ((0.0, 0.0, 0.0),)
    ) -> str:
        """Place the lattice's surface on the table of a new world; '' or why there is nothing to rehearse
        on. `hold`: each rehearsal holds it there until a finger touches it (`GraspSim.load_shape_at`);
        `shifts`: a configuration passes once it lifts the shape at each of these poses (`shifts_of`). A new
        world each plan: in one kept across plans, a rehearsal's outcome could depend on the shapes staged
        before it (one of 48 quickstart plans did), and a trial shard would not repeat."""
        from recongen.grasps.sim import GraspSim  # pybullet only where plans are rehearsed

        self.close()
        self.shifts = shifts
        world = lattice_surface(lattice)
        world = world[world[:, 2] > TABLE_CLEARANCE]
        if len(world) < 4:
            return "no reconstructed surface above the table"
        self.sim = GraspSim(self.physics, "arm")
        try:
            self.sim.load_shape_at(world, hold)
        except ObjectLoadError as err:
            return str(err)
        return ""

    def __call__(self, q: np.ndarray) -> Rehearsed:
        """'' when the configuration [23] lifts the staged shape at each of its shifts, else why not at the
        first that fails (the trial's words); and how many it lifted it at before that one."""
        if self.sim is None or self.sim.object is None:
            raise RuntimeError("stage a reconstruction before rehearsing on it")
        arm, hand = np.asarray(q[:7], float), np.asarray(q[7:], float)
        for k, shift in enumerate(self.shifts):
            outcome = self.sim.attempt_configuration(arm, hand, shift)
            if not outcome.label:
                why = outcome.reason if k == 0 else f"{outcome.reason} (moved, rehearsal {k + 1})"
                return Rehearsed(why, k)
        return Rehearsed("", len(self.shifts))

    def close(self) -> None:
        if self.sim is not None:
            self.sim.close()
            self.sim = None
