"""Settings of the heuristic planner and of grasp execution, apart from the planner and the simulator so that
configs load without scipy or pybullet."""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Literal


class ObjectLoadError(RuntimeError):
    """pybullet could not make a body of the mesh."""


@dataclass(frozen=True)
class PhysicsSettings:
    time_step: float = 1.0 / 240.0
    """Simulation step (s)."""
    solver_iterations: int = 30
    """Constraint solver iterations per step."""
    object_friction: float = 1.0
    """Lateral friction coefficient of the object and the table."""
    hand_friction: float = 2.0
    """... and of the hand's links (the Allegro's rubber fingertip pads); pybullet multiplies the two."""
    object_density: float = 400.0
    """kg/m^3: the object's mass is its catalog volume times this."""
    approach_distance: float = 0.05
    """The hand starts this far (m) back along its palm normal and moves in to the preshape pose."""
    approach_time: float = 0.25
    """Seconds the approach takes."""
    close_speed: float = 4.0
    """Largest finger joint speed while closing (rad/s)."""
    close_force: float = 0.6
    """Largest torque of each finger joint while closing (N m; the real Allegro gives about 0.7)."""
    close_time: float = 0.8
    """Seconds of closing (fingers stop at contact or stall, the motors keep pushing)."""
    lift_height: float = 0.15
    """How far the palm is lifted (m; the paper: 15 cm)."""
    lift_time: float = 0.6
    """Seconds the lift takes."""
    hold_time: float = 0.3
    """Seconds held at the top before the object's height is read."""
    success_height: float = 0.05
    """The object must end this far (m) above its resting height."""
    min_fingers: int = 2
    """... and touch at least this many fingers (thumb included)."""
    penetration: float = 0.003
    """A preshape deeper than this (m) into the object or table is a failure."""
    palm_force: float = 500.0
    """Largest force (N) of the floating palm's constraint."""
    joint_damping: float = 0.05
    """Allegro joint damping; the URDF's values (3-10) make pybullet's explicit joints blow up."""
    stop_when_dropped: bool = True
    """End the lift and hold early once the attempt has failed for good: the object at rest under half the
    success height with no link of the hand within 2 cm (`recongen/grasps/sim.py`); on the quickstart's
    attempts each stop ended as the full execution did (docs/experiments.md, "Grasp attempts stopped once the
    object is dropped")."""
    shake: bool = False
    """After the hold, shake the palm (+-3 cm along x and y) before reading the result."""
    collision: Literal["hull", "parts"] = "parts"
    """The object's collision shape: its convex hull, or a compound of the convex hulls of its connected
    parts (the random_urdfs objects are unions of a few convex blobs: the hull fills the gaps between them,
    which the cloud shows empty; docs/experiments.md, "Object collision: the parts' hulls")."""

    def attrs(self) -> dict[str, float | int | bool]:
        return {f"physics_{k}": v for k, v in asdict(self).items()}


@dataclass(frozen=True)
class PlannerSettings:
    top_standoff: float = 0.06
    """Metres from the nearest cloud point to the palm along the top face's normal (Lu et al.: 0.06)."""
    side_standoff: float = 0.05
    """Same for side faces (Lu et al.: 0.03, for their palm frame; the Allegro's proximal flexion reaches
    6 cm in front of this palm frame, so 3 cm penetrates most preshapes)."""
    position_noise: float = 0.001
    """Standard deviation (m) of the palm position noise."""
    angle_noise: float = 0.035
    """Standard deviation (rad) of the palm orientation noise about each axis."""
    short_object: float = 0.06
    """Objects shorter than this (m) get top grasps only (Lu et al.: 0.03; a side-on Allegro needs 6 cm)."""
    top_probability: float = 0.5
    """Chance of a top grasp when side grasps are possible."""
    palm_clearance: float = 0.085
    """Side grasps keep the palm frame at least this high (m) above the table: the lowest finger sits 4.4 cm
    below it and spreads 2.3 cm further."""
