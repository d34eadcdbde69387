"""One mesh's acceleration structures, built once and queried for all of its views.

Embree ray casts and closest-point distances (Open3D), and signs from generalised winding numbers (libigl),
which stay right on meshes that are not watertight.
"""

from __future__ import annotations

import igl
import numpy as np
import open3d as o3d

# Exact winding numbers cost O(faces) per query; libigl's fast (Barnes-Hut) version wins above about this size
# (docs/experiments.md, "Exact winding numbers up to 1500 faces").
EXACT_WINDING_MAX_FACES = 1500


class MeshScene:
    """A triangle mesh in its own frame, ready for batched ray, distance and inside queries."""

    def __init__(self, vertices: np.ndarray, faces: np.ndarray):
        self.vertices = np.ascontiguousarray(vertices, dtype=np.float64)
        self.faces = np.ascontiguousarray(faces, dtype=np.int64)
        self.scene = o3d.t.geometry.RaycastingScene()
        self.scene.add_triangles(
            o3d.core.Tensor(self.vertices.astype(np.float32)), o3d.core.Tensor(self.faces.astype(np.uint32))
        )

    def cast(self, origins: np.ndarray, directions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Ray parameter of the first hit (inf on a miss) and the hit face's unit normal, for [..., 3] rays"""
        shape = origins.shape[:-1]
        rays = np.concatenate([origins, directions], axis=-1).reshape(-1, 6).astype(np.float32)
        hit = self.scene.cast_rays(o3d.core.Tensor(rays))
        t = hit["t_hit"].numpy().reshape(shape)
        normals = hit["primitive_normals"].numpy().reshape(*shape, 3)
        return t, normals

    def distance(self, points: np.ndarray) -> np.ndarray:
        """Unsigned distance to the surface."""
        q = o3d.core.Tensor(np.ascontiguousarray(points, dtype=np.float32).reshape(-1, 3))
        return self.scene.compute_distance(q).numpy().astype(np.float64).reshape(points.shape[:-1])

    def winding_number(self, points: np.ndarray) -> np.ndarray:
        """Generalised winding number: about 1 inside, 0 outside, 0.5 on an open mesh's missing face."""
        q = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 3)
        if len(self.faces) <= EXACT_WINDING_MAX_FACES:
            w = igl.winding_number(self.vertices, self.faces, q)
        else:
            w = igl.fast_winding_number(self.vertices, self.faces, q)
        return np.asarray(w).reshape(points.shape[:-1])

    def in_box(self, points: np.ndarray) -> np.ndarray:
        """Which points [N, 3] lie in the mesh's bounding box (closed)."""
        lo, hi = self.vertices.min(0), self.vertices.max(0)
        return ((points >= lo) & (points <= hi)).all(axis=1)

    def inside(self, points: np.ndarray) -> np.ndarray:
        """|Winding number| above 1/2. Points outside the bounding box are outside without a query: the mesh
        lies beyond a plane from them, so a single-layer surface subtends under half the sphere."""
        pts = np.asarray(points).reshape(-1, 3)
        in_box = self.in_box(pts)
        out = np.zeros(len(pts), dtype=bool)
        out[in_box] = self.inside_of_box_points(pts[in_box])
        return out.reshape(np.shape(points)[:-1])

    def inside_of_box_points(self, points: np.ndarray) -> np.ndarray:
        """`inside` for points [N, 3] already known to lie in the bounding box, without testing it again."""
        return np.abs(self.winding_number(points)) > 0.5  # |w|: inside-out meshes count too

    def signed_distance(self, points: np.ndarray) -> np.ndarray:
        """Distance to the surface, negative inside."""
        d = self.distance(points)
        return np.where(self.inside(points), -d, d)
