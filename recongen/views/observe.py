"""What the depth camera sees of a mesh at given poses: noisy depth, the object-frame clouds and the
transforms from the mesh into each view's object frame. The views and grasps stages both observe by it."""

from __future__ import annotations

import numpy as np

from recongen.meshes.scene import MeshScene
from recongen.sensors.kinect_noise import apply_noise
from recongen.timing import StepTimer
from recongen.views.clouds import ViewFrames, canonical_to_object, make_clouds
from recongen.views.depth import DepthCrop, render_depth
from recongen.views.settings import UNIT_BOX_MARGIN, ViewSettings


def observe(
    scene: MeshScene,
    mesh_scale: float,
    rotations: np.ndarray,
    translations: np.ndarray,
    s: ViewSettings,
    rng: np.random.Generator,
    timer: StepTimer | None = None,
) -> tuple[DepthCrop, ViewFrames, np.ndarray]:
    """What the depth camera sees of the mesh at these poses: noisy depth crops, the object-frame clouds and
    the canonical-to-object transforms. The grasps stage observes its scenes through this same function."""
    timer = timer or StepTimer()
    shadows = s.noise == "kinect_v1" and s.kinect.projector_shadows  # part of the Kinect model only
    crop = render_depth(scene, s.camera, rotations, translations, mesh_scale, shadows)
    timer.lap("ray_cast")
    crop.depth = apply_noise(crop.depth, crop.theta, s.camera, s.noise, s.kinect, rng)
    timer.lap("noise")
    frames = make_clouds(crop, s.camera, s, 1.0 / UNIT_BOX_MARGIN / mesh_scale, translations, rng)
    to_object = canonical_to_object(rotations, mesh_scale, translations, frames)
    timer.lap("cloud")
    return crop, frames, to_object
