"""The project's one URDF reader, on yourdfpy: the joints of a robot (for forward kinematics), the geometry of
its links (for their surface points) and the visual mesh of a one-link object (pybullet_data's built-ins).
Only the XML is parsed here; meshes are loaded by the callers that need them, with trimesh."""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from functools import cache
from pathlib import Path

import numpy as np
import yourdfpy

# lxml refuses pybullet_data's named URDFs (their XML declaration says version "0.0"); yourdfpy logs that as
# an error and parses them in recovery mode, which reads them whole. A URDF it cannot read raises.
logging.getLogger("yourdfpy").setLevel(logging.CRITICAL)

MOVABLE = ("revolute", "continuous", "prismatic")


@dataclass(frozen=True)
class Joint:
    name: str
    kind: str
    parent: str
    child: str
    origin: np.ndarray
    """4x4 from the parent link frame to the joint frame at q = 0."""
    axis: np.ndarray
    """Unit axis in the joint frame."""
    lower: float
    upper: float


@dataclass(frozen=True)
class Geometry:
    """One link's collision (or visual) shape, in the link frame."""

    kind: str
    """'mesh', 'box', 'sphere' or 'cylinder'."""
    origin: np.ndarray
    """4x4 from the shape's own frame to the link frame."""
    mesh_file: Path | None = None
    scale: np.ndarray | None = None
    """Per-axis scale of the mesh file's coordinates."""
    size: np.ndarray | None = None
    """A box's sides."""
    radius: float = 0.0
    length: float = 0.0


@cache
def read(path: Path | str) -> yourdfpy.URDF:
    """A URDF's model, without its meshes or scene graph."""
    return yourdfpy.URDF.load(
        str(path), build_scene_graph=False, load_meshes=False, build_collision_scene_graph=False,
        load_collision_meshes=False,
    )  # fmt: skip


def resolve(urdf: Path | str, filename: str) -> Path:
    """A mesh file named in a URDF, as this project's URDFs name them: beside the URDF, with or without a
    package:// prefix."""
    return (Path(urdf).parent / filename.removeprefix("package://")).resolve()


def joints(path: Path | str) -> tuple[str, list[Joint]]:
    """The root link and the joints of a URDF, parents before children."""
    robot = read(path).robot
    out = []
    for j in robot.joints:
        axis = np.asarray(j.axis if j.axis is not None else (1.0, 0.0, 0.0), dtype=np.float64)
        lower, upper = -math.inf, math.inf
        if j.limit is not None and j.type != "continuous":
            lower = -math.inf if j.limit.lower is None else float(j.limit.lower)
            upper = math.inf if j.limit.upper is None else float(j.limit.upper)
        origin = np.eye(4) if j.origin is None else np.asarray(j.origin, dtype=np.float64)
        out.append(
            Joint(j.name, j.type, j.parent, j.child, origin, axis / np.linalg.norm(axis), lower, upper)
        )
    children = {j.child for j in out}
    roots = [link.name for link in robot.links if link.name not in children]
    if len(roots) != 1:
        raise ValueError(f"{path}: expected one root link, found {roots}")
    ordered, frontier = [], [roots[0]]
    while frontier:  # breadth first from the root, so every parent's pose is known before its children's
        link = frontier.pop(0)
        for j in out:
            if j.parent == link:
                ordered.append(j)
                frontier.append(j.child)
    return roots[0], ordered


def _geometry(element: yourdfpy.Visual | yourdfpy.Collision, urdf: Path | str) -> Geometry | None:
    g = element.geometry
    origin = np.eye(4) if element.origin is None else np.asarray(element.origin, dtype=np.float64)
    if g.box is not None:
        return Geometry("box", origin, size=np.asarray(g.box.size, dtype=np.float64))
    if g.sphere is not None:
        return Geometry("sphere", origin, radius=float(g.sphere.radius))
    if g.cylinder is not None:
        return Geometry("cylinder", origin, radius=float(g.cylinder.radius), length=float(g.cylinder.length))
    if g.mesh is not None:
        scale = np.broadcast_to(np.asarray(1.0 if g.mesh.scale is None else g.mesh.scale, float), (3,))
        return Geometry("mesh", origin, mesh_file=resolve(urdf, g.mesh.filename), scale=scale.copy())
    return None


def link_geometry(path: Path | str) -> dict[str, Geometry]:
    """Link name -> its first collision shape, or its first visual one where it has no collision element;
    links with neither are left out."""
    out = {}
    for link in read(path).robot.links:
        element = (link.collisions or link.visuals or [None])[0]
        shape = _geometry(element, path) if element is not None else None
        if shape is not None:
            out[link.name] = shape
    return out


def visual_mesh(path: Path | str) -> tuple[Path, np.ndarray]:
    """The single visual mesh of a one-link URDF and its 4x4 from the mesh file to the link frame (the
    visual's origin and the mesh's scale)."""
    visuals = [v for link in read(path).robot.links for v in link.visuals]
    shapes = [_geometry(v, path) for v in visuals]
    meshes = [s for s in shapes if s is not None and s.kind == "mesh"]
    if len(meshes) != 1:
        raise ValueError(f"expected one visual mesh, found {len(meshes)}")
    (mesh,) = meshes
    m = mesh.origin.copy()
    m[:3, :3] = m[:3, :3] @ np.diag(mesh.scale)  # type: ignore[arg-type]
    return mesh.mesh_file, m  # type: ignore[return-value]
