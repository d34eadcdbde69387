from pathlib import Path

import numpy as np
import pytest
import trimesh

from recongen.meshes.catalog import split_of
from recongen.meshes.sources import SourceError, discover_builtin, discover_dir
from recongen.urdf import visual_mesh
from tests.conftest import write_mesh


def test_builtin_has_random_urdfs_and_named_objects_with_urdf_scale() -> None:
    entries = discover_builtin()
    ids = [e.mesh_id for e in entries]
    assert len([i for i in ids if "/random_urdfs/" in i]) >= 1000
    assert "builtin/named/duck_vhacd" in ids and "builtin/named/mug" in ids
    assert ids == sorted(ids) and not any(e.problem for e in entries)
    blob = next(e for e in entries if e.mesh_id == "builtin/random_urdfs/000")
    np.testing.assert_allclose(np.diag(blob.file_to_physical)[:3], 0.015)  # <mesh scale="0.015 ...">
    assert Path(blob.mesh_file).name == "000.obj" and blob.source_file.endswith("000.urdf")
    assert [e.mesh_id for e in discover_builtin("named")] == [i for i in ids if "/named/" in i]


def test_urdf_origin_and_anisotropic_scale(tmp_path: Path) -> None:
    write_mesh(tmp_path / "m.obj", trimesh.creation.box())
    urdf = tmp_path / "o.urdf"
    urdf.write_text(
        '<robot name="o"><link name="l"><visual><origin xyz="0.1 0 0" rpy="0 0 1.5707963267948966"/>'
        '<geometry><mesh filename="m.obj" scale="1 2 3"/></geometry></visual></link></robot>'
    )
    mesh_file, m = visual_mesh(urdf)
    assert mesh_file == (tmp_path / "m.obj").resolve()
    np.testing.assert_allclose(
        m @ [1, 0, 0, 1], [0.1, 1, 0, 1], atol=1e-12
    )  # x scaled by 1 then turned to +y
    np.testing.assert_allclose(m @ [0, 1, 0, 1], [0.1 - 2, 0, 0, 1], atol=1e-12)


def test_ycb_layout_one_mesh_per_object_best_variant(ycb_folder: Path) -> None:
    entries = discover_dir(ycb_folder)
    assert [e.mesh_id for e in entries] == [
        "ycb/002_master_chef_can",
        "ycb/003_cracker_box",
        "ycb/011_banana",
    ]
    assert all(e.mesh_file.endswith("google_16k/textured.obj") for e in entries)
    tsdf_only = ycb_folder / "004_sugar_box" / "tsdf" / "textured.obj"
    write_mesh(tsdf_only, trimesh.creation.box((0.04, 0.09, 0.18)))
    entries = {e.mesh_id: e for e in discover_dir(ycb_folder, name="y")}
    assert entries["y/004_sugar_box"].mesh_file.endswith("tsdf/textured.obj")


def test_grasp_database_and_plain_layouts(tmp_path: Path) -> None:
    write_mesh(tmp_path / "gdb" / "mug_01" / "mug_01.obj", trimesh.creation.cylinder(0.04, 0.1))
    write_mesh(tmp_path / "gdb" / "mug_01" / "mug_01.stl", trimesh.creation.cylinder(0.04, 0.1))
    write_mesh(tmp_path / "gdb" / "mug_01" / "mug_01_vhacd.obj", trimesh.creation.cylinder(0.04, 0.1))
    write_mesh(tmp_path / "gdb" / "box.ply", trimesh.creation.box())
    entries = discover_dir(tmp_path / "gdb", unit_scale=0.001)
    assert [e.mesh_id for e in entries] == ["gdb/box", "gdb/mug_01"]
    assert entries[1].mesh_file.endswith("mug_01.obj")
    np.testing.assert_allclose(np.diag(entries[0].file_to_physical), [0.001, 0.001, 0.001, 1])


def test_bad_sources_raise(tmp_path: Path) -> None:
    with pytest.raises(SourceError, match="does not exist"):
        discover_dir(tmp_path / "missing")
    (tmp_path / "d").mkdir()
    with pytest.raises(SourceError, match="no mesh files"):
        discover_dir(tmp_path / "d")


def test_split_depends_only_on_the_id() -> None:
    ids = [f"src/object_{i}" for i in range(4000)]
    splits = [split_of(i, 0.8, 0.1) for i in ids]
    assert splits == [split_of(i, 0.8, 0.1) for i in reversed(ids)][::-1]
    fractions = {s: splits.count(s) / len(ids) for s in ("train", "val", "test")}
    assert abs(fractions["train"] - 0.8) < 0.03 and abs(fractions["val"] - 0.1) < 0.02
