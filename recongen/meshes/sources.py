"""Finding meshes: pybullet_data's built-in objects (URDF scale applied) and folders (YCB, Grasp Database)."""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pybullet_data

from recongen.urdf import visual_mesh

MESH_SUFFIXES = (".obj", ".ply", ".stl", ".off", ".glb")
"""Readable mesh formats, in order of preference when one object has several files."""

YCB_VARIANTS = ("google_16k", "tsdf", "poisson")
"""YCB's mesh folders, best first: one mesh per object is taken from the best one present."""

YCB_FILES = ("textured.obj", "nontextured.ply", "nontextured.stl")

# Suffixes of helper meshes that sit beside real ones in robot-asset folders (convex decompositions).
HELPER_STEMS = ("_vhacd", "_coll", "_col", "_collision")

NAMED_URDFS = (
    "duck_vhacd.urdf",
    "teddy_vhacd.urdf",
    "cube_small.urdf",
    "sphere_small.urdf",
    "lego/lego.urdf",
    "jenga/jenga.urdf",
    "domino/domino.urdf",
    "objects/mug.urdf",
)
"""pybullet_data's named objects of graspable size, each with a single visual mesh."""


class SourceError(ValueError):
    """A mesh source that cannot be used at all (missing folder, no mesh in it)."""


@dataclass(frozen=True)
class MeshEntry:
    mesh_id: str
    """Stable id: '<source name>/<object>'; the split is a function of it."""
    source: str
    mesh_file: str
    """Absolute path of the mesh file, as trimesh loads it."""
    source_file: str
    """The file the entry came from: the URDF for built-ins, else the mesh file."""
    file_to_physical: tuple[tuple[float, ...], ...]
    """4x4 from the mesh file's coordinates to metres (URDF origin and scale, or the source's unit scale)."""
    split: str = "auto"
    problem: str = ""
    """Why the entry cannot be used, found while discovering it (it is skipped, not fatal)."""

    def to_json(self) -> dict[str, Any]:
        return asdict(self)

    @staticmethod
    def from_json(raw: dict[str, Any]) -> MeshEntry:
        raw = dict(raw)
        raw["file_to_physical"] = tuple(tuple(r) for r in raw["file_to_physical"])
        return MeshEntry(**raw)


def _matrix(m: np.ndarray) -> tuple[tuple[float, ...], ...]:
    return tuple(tuple(float(x) for x in row) for row in m)


def _builtin_entry(urdf: Path, mesh_id: str) -> MeshEntry:
    try:
        mesh_file, transform = visual_mesh(urdf)
        problem = "" if mesh_file.is_file() else f"mesh file {mesh_file.name} named by the URDF is missing"
    except Exception as err:  # yourdfpy and lxml raise their own types for a malformed URDF
        mesh_file, transform, problem = urdf, np.eye(4), f"unusable URDF: {str(err).splitlines()[0]}"
    return MeshEntry(mesh_id, "builtin", str(mesh_file), str(urdf), _matrix(transform), problem=problem)


def discover_builtin(subset: str = "", name: str = "builtin") -> list[MeshEntry]:
    """pybullet_data's random_urdfs objects and its named objects ('' for both), sorted by id."""
    root = Path(pybullet_data.getDataPath())
    entries = []
    if subset in ("", "random_urdfs"):
        for urdf in sorted((root / "random_urdfs").glob("*/*.urdf")):
            entries.append(_builtin_entry(urdf, f"{name}/random_urdfs/{urdf.stem}"))
    if subset in ("", "named"):
        for rel in NAMED_URDFS:
            urdf = root / rel
            if urdf.is_file():
                entries.append(_builtin_entry(urdf, f"{name}/named/{Path(rel).stem}"))
    return sorted(entries, key=lambda e: e.mesh_id)


def _object_key(rel: Path) -> tuple[str, tuple[int, int]]:
    """Which object a file belongs to, and its rank among that object's files (lower is better)."""
    parts = rel.parts
    if len(parts) >= 3 and parts[-2] in YCB_VARIANTS:
        name = parts[-1].lower()
        file_rank = YCB_FILES.index(name) if name in YCB_FILES else len(YCB_FILES)
        return "/".join(parts[:-2]), (YCB_VARIANTS.index(parts[-2]), file_rank)
    key = rel.with_suffix("")
    if len(parts) >= 2 and rel.parent.name == rel.stem:
        key = rel.parent  # Grasp Database style: <object>/<object>.obj is one object
    return key.as_posix(), (len(YCB_VARIANTS), MESH_SUFFIXES.index(rel.suffix.lower()))


def discover_dir(root: Path | str, name: str = "", unit_scale: float = 1.0) -> list[MeshEntry]:
    """One entry per object in a folder: YCB layout, Grasp Database layout, or plain mesh files."""
    root = Path(root).expanduser()
    if not root.is_dir():
        raise SourceError(f"mesh folder does not exist: {root}")
    name = name or root.resolve().name
    best: dict[str, tuple[tuple[int, int], Path]] = {}
    for path in root.rglob("*"):
        if path.suffix.lower() not in MESH_SUFFIXES or path.name.startswith(".") or not path.is_file():
            continue
        if path.stem.lower().endswith(HELPER_STEMS):
            continue
        key, rank = _object_key(path.relative_to(root))
        if key not in best or rank < best[key][0]:
            best[key] = (rank, path)
    if not best:
        raise SourceError(f"no mesh files ({', '.join(MESH_SUFFIXES)}) under {root}")
    transform = _matrix(np.diag([unit_scale, unit_scale, unit_scale, 1.0]))
    entries = [
        MeshEntry(f"{name}/{key}", name, str(path.resolve()), str(path.resolve()), transform)
        for key, (_, path) in best.items()
    ]
    return sorted(entries, key=lambda e: e.mesh_id)
