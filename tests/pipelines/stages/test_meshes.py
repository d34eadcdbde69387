"""The meshes stage end to end: built-in meshes, a YCB folder, and a folder with bad files."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from pipelines.engine.rundir import RunDir
from pipelines.engine.status import problem_shards, stage_status
from pipelines.errors import ConfigError
from pipelines.jobs.generate import ExecOptions, generate
from recongen.meshes.catalog import read_catalog, resize_of
from recongen.store.mcap_log import decode_point_cloud, read_messages


def _sources(*tables: str) -> list[str]:
    return [f"meshes.sources=[{', '.join(tables)}]"]


def test_builtin_plus_folder_with_bad_files(tmp_path: Path, bad_mesh_folder: Path) -> None:
    sets = _sources(
        '{kind="builtin", path="random_urdfs", limit=20}',
        f'{{kind="dir", path="{bad_mesh_folder}", name="mixed"}}',
    )
    result = generate("quickstart", tmp_path / "run", sets, "meshes", ExecOptions(workers=2))
    run = RunDir(tmp_path / "run")
    assert result.exit_code == 0
    st = stage_status(run, "meshes")
    assert (st.shards, st.done, st.skipped, st.failed, st.pending) == (25, 21, 4, 0, 0)
    catalog = read_catalog(run.stage_dir("meshes"))
    ids = {m.mesh_id for m in catalog}
    assert len(ids) == 21 and "mixed/good_box" in ids
    assert all(f"builtin/random_urdfs/{i:03d}" in ids for i in range(20))
    reasons = {what: why for _, what, why in problem_shards(run, "meshes", ("skipped",))}
    assert reasons.keys() == {"mixed/empty", "mixed/nan_vertices", "mixed/notes", "mixed/zero_area"}
    assert "empty file" in reasons["mixed/empty"]
    assert "non-finite" in reasons["mixed/nan_vertices"]
    assert "no triangles" in reasons["mixed/notes"]
    assert "degenerate" in reasons["mixed/zero_area"]
    for mesh in catalog:  # canonical frame, physical size kept
        extent = mesh.vertices.max(0) - mesh.vertices.min(0)
        assert abs(extent.max() - 1) < 1e-5 and 0.01 < mesh.scale < 0.5
        assert mesh.split in ("train", "val", "test") and mesh.faces.max() < len(mesh.vertices)
    box = next(m for m in catalog if m.mesh_id == "mixed/good_box")
    np.testing.assert_allclose(box.extents, [0.05, 0.05, 0.08], rtol=1e-5)
    cloud = next(m for t, _, m in read_messages(run.log_path("meshes", 0)) if t == "/object/cloud")
    assert decode_point_cloud(cloud).shape == (2048, 3)


def test_ycb_folder_pinned_to_test(tmp_path: Path, ycb_folder: Path) -> None:
    sets = _sources(f'{{kind="dir", path="{ycb_folder}", split="test"}}')
    generate("quickstart", tmp_path / "run", sets, "meshes", ExecOptions(workers=1))
    catalog = read_catalog(RunDir(tmp_path / "run").stage_dir("meshes"))
    assert [m.mesh_id for m in catalog] == [
        "ycb/002_master_chef_can",
        "ycb/003_cracker_box",
        "ycb/011_banana",
    ]
    assert {m.split for m in catalog} == {"test"}
    can = catalog[0]
    np.testing.assert_allclose(can.extents, [0.1, 0.1, 0.14], rtol=0.02)
    assert can.watertight and abs(can.volume - np.pi * 0.05**2 * 0.14) / can.volume < 0.02


def test_adding_meshes_never_moves_existing_ones(tmp_path: Path) -> None:
    small = generate(
        "quickstart",
        tmp_path / "a",
        _sources('{kind="builtin", path="random_urdfs", limit=10}'),
        "meshes",
        ExecOptions(workers=1),
    )
    large = generate(
        "quickstart",
        tmp_path / "b",
        _sources('{kind="builtin", path="random_urdfs", limit=40}'),
        "meshes",
        ExecOptions(workers=2),
    )
    assert small.exit_code == large.exit_code == 0
    a = {m.mesh_id: m.split for m in read_catalog(tmp_path / "a" / "meshes")}
    b = {m.mesh_id: m.split for m in read_catalog(tmp_path / "b" / "meshes")}
    assert all(b[k] == v for k, v in a.items())
    assert {"train"} < set(b.values()), "40 meshes at 0.8/0.1/0.1 should reach more than one split"


def test_resize_scales_each_mesh_by_a_factor_from_its_id(tmp_path: Path, ycb_folder: Path) -> None:
    plain, resized = tmp_path / "plain", tmp_path / "resized"
    generate("quickstart", plain, _sources(f'{{kind="dir", path="{ycb_folder}"}}'), "meshes", ExecOptions(0))
    sets = _sources(f'{{kind="dir", path="{ycb_folder}", resize=[0.4, 1.0]}}')
    assert generate("quickstart", resized, sets, "meshes", ExecOptions(workers=0)).exit_code == 0
    before = {m.mesh_id: m for m in read_catalog(plain / "meshes")}
    after = {m.mesh_id: m for m in read_catalog(resized / "meshes")}
    assert before.keys() == after.keys()
    factors = []
    for mesh_id, m in after.items():
        f = m.scale / before[mesh_id].scale  # the canonical shape is the same, its size is not
        assert 0.4 <= f <= 1.0 and f == pytest.approx(resize_of(mesh_id, 0.4, 1.0), rel=1e-6)
        np.testing.assert_allclose(m.vertices, before[mesh_id].vertices, atol=1e-6)
        np.testing.assert_allclose(m.extents, f * before[mesh_id].extents, rtol=1e-5)
        assert m.volume == pytest.approx(f**3 * before[mesh_id].volume, rel=1e-4)
        assert m.split == before[mesh_id].split
        factors.append(f)
    assert len(set(np.round(factors, 6))) == len(factors), "each mesh draws its own factor"


def test_resize_needs_an_increasing_pair(tmp_path: Path, ycb_folder: Path) -> None:
    sets = _sources(f'{{kind="dir", path="{ycb_folder}", resize=[1.0, 0.4]}}')
    with pytest.raises(ConfigError, match="resize"):
        generate("quickstart", tmp_path / "run", sets, "meshes", ExecOptions(workers=0))
