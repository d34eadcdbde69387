"""Robot models: where the Allegro hand and KUKA iiwa URDFs are, and the Allegro's joint layout."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pybullet_data

ALLEGRO_REL = "example-robot-data/robots/allegro_hand_description/urdf/allegro_right_hand.urdf"

FINGERS = ("index", "middle", "ring", "thumb")
FINGER_JOINTS = {name: [f"joint_{4 * i + k}.0" for k in range(4)] for i, name in enumerate(FINGERS)}
"""Allegro joints per finger, proximal first (joint_0.0 .. joint_15.0)."""

ALLEGRO_JOINTS = [j for name in FINGERS for j in FINGER_JOINTS[name]]
PROXIMAL = [j for name in FINGERS for j in FINGER_JOINTS[name][:2]]
"""The 8 joints of the grasp configuration: the two of each finger closest to the palm
(docs/reference.md#grasp-net)."""

# Allegro joint limits (rad), from allegro_right_hand.urdf, in ALLEGRO_JOINTS order.
_FINGER = [(-0.47, 0.47), (-0.196, 1.61), (-0.174, 1.709), (-0.227, 1.618)]
_THUMB = [(0.263, 1.396), (-0.105, 1.163), (-0.189, 1.644), (-0.162, 1.719)]
LOWER = np.array([lo for lo, _ in _FINGER * 3 + _THUMB])
UPPER = np.array([hi for _, hi in _FINGER * 3 + _THUMB])


FLANGE_TO_PALM = 0.11
"""Metres from the iiwa flange to the Allegro palm_link frame, along the flange's z (mount plus wrist)."""
KUKA_BASE = (-0.65, 0.0, 0.0)
"""Where the arm stands on the table, beside the object (world frame, metres)."""

PALM_CENTRE = np.array([0.0, 0.0, 0.0475])
"""The base's inertial origin in the palm_link frame: 4.75 cm along the fingers, at the proximal knuckles.
The planner's standoffs are measured from this point (where the fingers close), not from the palm plate."""
GRASP_REGION_CENTRE = (0.06, 0.0, 0.08)
"""Metres, palm_link frame: the centre of the 16 cm cube in front of the palm (x -2..14 cm) and along the
fingers (z 0..16 cm) where they close on an object; the grasp nets' hand probes span it."""


def example_robot_data_share() -> Path:
    """The `share` folder of the example-robot-data package (installed as a cmeel prefix)."""
    for entry in map(Path, sys.path):
        share = entry / "cmeel.prefix" / "share"
        if (share / ALLEGRO_REL).is_file():
            return share
    raise FileNotFoundError("example-robot-data is not installed (pip install example-robot-data)")


def allegro_urdf() -> Path:
    return example_robot_data_share() / ALLEGRO_REL


def kuka_urdf() -> Path:
    return Path(pybullet_data.getDataPath()) / "kuka_iiwa" / "model.urdf"


def sample_preshape(rng: np.random.Generator) -> np.ndarray:
    """16 joint angles: the heuristic planner's ranges (Lu et al.) for the two proximal joints, 0 beyond.

    Fingers: joint 0 at mid-range +- 25% of its range, joint 1 in [mid - 50% of range, mid]. Thumb: joint 0
    (rotation) at mid +- 50%, joint 1 at mid +- 25%.
    """
    mid, span = (LOWER + UPPER) / 2, UPPER - LOWER
    q = np.zeros(16)
    for f in range(3):
        a, b = 4 * f, 4 * f + 1
        q[a] = mid[a] + rng.uniform(-0.25, 0.25) * span[a]
        q[b] = rng.uniform(mid[b] - 0.5 * span[b], mid[b])
    q[12] = mid[12] + rng.uniform(-0.5, 0.5) * span[12]
    q[13] = mid[13] + rng.uniform(-0.25, 0.25) * span[13]
    return np.clip(q, LOWER, UPPER)


def proximal_of(joints: np.ndarray) -> np.ndarray:
    """The 8 proximal joint angles of a [..., 16] Allegro configuration."""
    idx = [ALLEGRO_JOINTS.index(j) for j in PROXIMAL]
    return np.asarray(joints)[..., idx]
