"""Views of one mesh: random orientations, ray-cast depth, noise, the object-frame cloud, SDF labels and the
32^3 occupancy, all batched over the mesh's views against one set of acceleration structures.

Frames: P is the catalog mesh in metres (canonical * scale, centred on its bounding box); the camera sees P
rotated by R and moved to t = (0, 0, distance); the view's object frame is (camera - center) * scale with the
cloud's bounding-box centre and (1/1.03) / its longest side, axes of the camera
(docs/reference.md#paper).
"""

from __future__ import annotations

import numpy as np
import trimesh

from recongen.meshes.inside_lattice import inside_lattice
from recongen.meshes.repair import UnusableMesh
from recongen.meshes.scene import MeshScene
from recongen.timing import StepTimer
from recongen.views.depth import DepthCrop, object_translations, random_rotations
from recongen.views.labels import label_sdf, occupancy_grids, sample_sdf_queries
from recongen.views.observe import observe
from recongen.views.settings import ViewSettings


def label_views(
    vertices: np.ndarray,
    faces: np.ndarray,
    mesh_scale: float,
    s: ViewSettings,
    rng: np.random.Generator,
    timer: StepTimer | None = None,
) -> tuple[dict[str, np.ndarray], DepthCrop, np.ndarray]:
    """All views of one catalog mesh (canonical vertices, longest side 1, `mesh_scale` metres per unit).

    Returns the shard columns (without the mesh's identity columns), the depth crops for logging, and the
    canonical-to-object transforms [V, 4, 4].
    """
    timer = timer or StepTimer()
    radius = float(np.linalg.norm(vertices, axis=1).max()) * mesh_scale
    nearest = s.distance_range[0] if s.distance_range else s.distance
    if radius >= nearest - s.camera.min_depth:
        raise UnusableMesh(
            f"object too large for the camera: bounding radius {radius:.3f} m at views.distance {nearest} m"
        )
    scene = MeshScene(vertices, faces)
    tm = trimesh.Trimesh(vertices, faces, process=False)
    rotations = random_rotations(s.views, rng)
    # drawn only when asked, so that runs without a range keep their random stream (and their shards)
    distances = rng.uniform(*s.distance_range, s.views) if s.distance_range else np.full(s.views, s.distance)
    timer.lap("setup")
    translations = object_translations(distances, s.views)
    crop, frames, to_object = observe(scene, mesh_scale, rotations, translations, s, rng, timer)
    lattice = inside_lattice(scene, s.winding_grid)
    timer.lap("inside_lattice")
    queries = sample_sdf_queries(tm, to_object, s, rng)
    sdf = label_sdf(scene, queries, to_object, lattice)
    timer.lap("sdf")
    occupancy = occupancy_grids(scene, tm, to_object, lattice, rng)
    timer.lap("occupancy")
    columns = {
        "points": frames.points,
        "extent": frames.extent,
        "center": frames.center,
        "scale": frames.scale,
        "rotation": rotations,
        "distance": distances,
        "sdf_points": queries,
        "sdf": sdf,
        "occupancy": occupancy,
        "cloud_pixels": frames.cloud_pixels,
        "valid": frames.valid,
        "view_index": np.arange(s.views),
    }
    return columns, crop, to_object
