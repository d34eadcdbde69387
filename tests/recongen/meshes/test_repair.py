from pathlib import Path

import numpy as np
import pytest
import trimesh

from recongen.meshes.repair import UnusableMesh, canonicalize, load_mesh_file, repair_mesh
from tests.conftest import write_mesh


def test_canonical_frame_centred_unit_longest_side_and_physical_scale(tmp_path: Path) -> None:
    box = trimesh.creation.box((2.0, 4.0, 1.0))
    box.apply_translation([10.0, -3.0, 5.0])
    path = write_mesh(tmp_path / "box.obj", box)
    mesh = canonicalize(path, np.diag([0.01, 0.01, 0.01, 1.0]), max_faces=1000)  # centimetres to metres
    lo, hi = mesh.vertices.min(0), mesh.vertices.max(0)
    np.testing.assert_allclose((lo + hi) / 2, 0, atol=1e-6)
    np.testing.assert_allclose(hi - lo, [0.5, 1.0, 0.25], atol=1e-6)
    assert mesh.scale == pytest.approx(0.04)
    np.testing.assert_allclose(mesh.extents, [0.02, 0.04, 0.01], rtol=1e-6)
    assert mesh.watertight and mesh.volume == pytest.approx(0.02 * 0.04 * 0.01) and not mesh.volume_from_hull
    file_vertices = np.c_[trimesh.load(path, process=False).vertices, np.ones(8)]
    mapped = (mesh.file_to_canonical @ file_vertices.T).T[:, :3]
    np.testing.assert_allclose(np.sort(mapped, 0), np.sort(mesh.vertices, 0), atol=1e-6)


def test_repair_merges_duplicates_and_drops_degenerate_faces() -> None:
    box = trimesh.creation.box()
    soup = trimesh.Trimesh(
        box.vertices[box.faces].reshape(-1, 3), np.arange(36).reshape(12, 3), process=False
    )
    with_junk = trimesh.Trimesh(
        np.vstack([soup.vertices, [[5, 5, 5]]]),
        np.vstack([soup.faces, soup.faces[:1], [[0, 0, 1]]]),  # a duplicate face, a degenerate one
        process=False,
    )
    fixed = repair_mesh(with_junk)
    assert len(fixed.vertices) == 8 and len(fixed.faces) == 12 and fixed.is_watertight


def test_open_mesh_gets_hull_volume(tmp_path: Path) -> None:
    box = trimesh.creation.box()
    open_box = trimesh.Trimesh(box.vertices, box.faces[:-2], process=False)
    mesh = canonicalize(write_mesh(tmp_path / "open.obj", open_box), np.eye(4), 1000)
    assert not mesh.watertight and mesh.volume_from_hull and mesh.volume == pytest.approx(1.0)


@pytest.mark.parametrize(
    ("content", "reason"),
    [
        ("", "empty file"),
        ("Just some notes, not a mesh.\n", "no triangles"),
        ("v nan 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n", "non-finite"),
        ("v 0 0 0\nv 0 0 0\nv 0 0 0\nf 1 2 3\n", "degenerate"),
        ("v 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 0\nf 1 2 3\nf 2 4 3\n", "flat"),
    ],
)
def test_unusable_meshes_give_reasons(tmp_path: Path, content: str, reason: str) -> None:
    path = tmp_path / "bad.obj"
    path.write_text(content)
    with pytest.raises(UnusableMesh, match=reason):
        canonicalize(path, np.eye(4), 1000)


def test_face_limit(tmp_path: Path) -> None:
    path = write_mesh(tmp_path / "s.obj", trimesh.creation.icosphere(3))
    with pytest.raises(UnusableMesh, match=r"exceeds meshes\.max_faces=100"):
        canonicalize(path, np.eye(4), 100)
    with pytest.raises(UnusableMesh, match="does not exist"):
        load_mesh_file(tmp_path / "none.obj")
