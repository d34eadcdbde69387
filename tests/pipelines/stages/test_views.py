"""The views stage end to end on tiny real data: shards, signs on open YCB-style meshes, skips, logs."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import trimesh

from pipelines.engine.rundir import RunDir
from pipelines.engine.status import problem_shards, stage_status
from pipelines.jobs.generate import ExecOptions, generate
from recongen.store.mcap_log import read_messages, summarize_mcap
from recongen.store.records import read_record
from recongen.store.shards import ShardFile, StageReader
from tests.conftest import write_mesh

SMALL = [
    "views.views_per_mesh=6",
    "views.points_per_cloud=256",
    "views.sdf_points=900",
    "views.log_every=3",
    "views.winding_grid=40",
]


def open_box(size: tuple[float, float, float]) -> trimesh.Trimesh:
    """A box without its top face, as a scan or a UV-seam split leaves a mesh."""
    box = trimesh.creation.box(size)
    return trimesh.Trimesh(box.vertices, box.faces[box.face_normals[:, 2] < 0.9], process=False)


def box_sdf(q: np.ndarray, half: np.ndarray) -> np.ndarray:
    d = np.abs(q) - half
    return np.linalg.norm(np.maximum(d, 0), axis=-1) + np.minimum(d.max(-1), 0)


def run_views(tmp_path: Path, folder: Path, name: str = "run", extra: list[str] | None = None):  # type: ignore[no-untyped-def]
    sets = [f'meshes.sources=[{{kind="dir", path="{folder}", split="test"}}]', *SMALL, *(extra or [])]
    return generate("quickstart", tmp_path / name, sets, None, ExecOptions(workers=2))


@pytest.fixture
def ycb_open(tmp_path: Path) -> Path:
    root = tmp_path / "ycb_open"
    write_mesh(root / "003_cracker_box" / "google_16k" / "textured.obj", open_box((0.06, 0.16, 0.21)))
    write_mesh(root / "061_foam_brick" / "google_16k" / "textured.obj", open_box((0.05, 0.075, 0.05)))
    return root


def test_views_of_open_ycb_meshes_have_right_signs(tmp_path: Path, ycb_open: Path) -> None:
    result = run_views(tmp_path, ycb_open)
    assert result.exit_code == 0
    run = RunDir(tmp_path / "run")
    assert stage_status(run, "views").done == 2
    sizes = {"003_cracker_box": (0.06, 0.16, 0.21), "061_foam_brick": (0.05, 0.075, 0.05)}
    for shard in StageReader(run.stage_dir("views")):
        assert shard["points"].shape == (6, 256, 3) and shard["sdf"].shape == (6, 900)
        assert shard["occupancy"].shape == (6, 4096) and shard.attrs["camera_name"] == "kinect_v1"
        half = np.array(sizes[shard["mesh_id"][0].split("/")[1]]) / 2
        for i in range(6):
            # sdf_points back in the mesh file's frame, where the open box is analytic
            m = shard["mesh_to_object"][i].astype(np.float64)
            file_pts = (shard["sdf_points"][i] - m[:3, 3]) @ np.linalg.inv(m[:3, :3]).T
            scale = np.cbrt(np.linalg.det(m[:3, :3]))
            truth = box_sdf(file_pts, half) * scale
            far = np.abs(truth) > 0.01
            assert np.mean((shard["sdf"][i][far] < 0) == (truth[far] < 0)) >= 0.995
            # the cloud lies on the true surface: |sdf| of the cloud points is a few Kinect mm
            cloud_file = (shard["points"][i] - m[:3, 3]) @ np.linalg.inv(m[:3, :3]).T
            assert np.median(np.abs(box_sdf(cloud_file, half))) < 0.005


def test_bad_mesh_is_skipped_and_the_rest_complete(tmp_path: Path) -> None:
    folder = tmp_path / "objs"
    write_mesh(folder / "mug.obj", trimesh.creation.cylinder(0.04, 0.1))
    write_mesh(folder / "bar.obj", trimesh.creation.box((0.02, 0.2, 0.03)))
    write_mesh(folder / "wardrobe.obj", trimesh.creation.box((2.0, 1.0, 3.0)))  # reaches the camera
    result = run_views(tmp_path, folder)
    run = RunDir(tmp_path / "run")
    assert result.exit_code == 0
    st = stage_status(run, "views")
    assert (st.done, st.skipped, st.failed, st.samples) == (2, 1, 0, 12)
    ((_, what, reason),) = problem_shards(run, "views", ("skipped",))
    assert what == "objs/wardrobe" and "too large" in reason


def test_a_views_shard_made_twice_is_identical(tmp_path: Path) -> None:
    folder = tmp_path / "objs"
    write_mesh(folder / "mug.obj", trimesh.creation.cylinder(0.04, 0.1))
    run_views(tmp_path, folder, "a")
    run_views(tmp_path, folder, "b")
    a, b = RunDir(tmp_path / "a"), RunDir(tmp_path / "b")
    assert read_record(a.stage_dir("views"), 0).sha256 == read_record(b.stage_dir("views"), 0).sha256
    with ShardFile(a.shard_path("views", 0)) as x, ShardFile(b.shard_path("views", 0)) as y:
        for key in x.keys():  # noqa: SIM118 - ShardFile is not a dict
            np.testing.assert_array_equal(x[key], y[key])


def test_mcap_log_holds_depth_images_clouds_and_poses(tmp_path: Path) -> None:
    folder = tmp_path / "objs"
    write_mesh(folder / "mug.obj", trimesh.creation.cylinder(0.04, 0.1))
    run_views(tmp_path, folder)
    log = RunDir(tmp_path / "run").log_path("views", 0)
    topics = summarize_mcap(log)["topics"]
    assert topics["/camera/depth"] == {"schema": "foxglove.RawImage", "messages": 2}
    assert topics["/object/cloud"]["schema"] == "foxglove.PointCloud"
    assert topics["/camera/pose"]["schema"] == "foxglove.FrameTransform"
    depth = next(m for t, _, m in read_messages(log) if t == "/camera/depth")
    assert (depth.width, depth.height, depth.encoding) == (640, 480, "16UC1")
    mm = np.frombuffer(depth.data, "<u2")
    assert mm.max() > 1000 and (mm == 0).mean() > 0.5  # the object at about 1.5 m; no return elsewhere


def test_views_stage_makes_its_meshes_first_and_waits_for_other_slices(tmp_path: Path) -> None:
    folder = tmp_path / "objs"
    for i in range(3):
        write_mesh(folder / f"box{i}.obj", trimesh.creation.box((0.05, 0.06 + 0.01 * i, 0.07)))
    sets = [f'meshes.sources=[{{kind="dir", path="{folder}"}}]', *SMALL]
    half = generate("quickstart", tmp_path / "run", sets, "views", ExecOptions(workers=1, shard_slice="0/2"))
    assert [s.stage for s in half.stages] == ["meshes"] and half.blocked and half.exit_code == 1
    assert "views waits for meshes (1 shards pending, 0 failed)" in half.notes[0]
    run = RunDir(tmp_path / "run")
    assert run.read_plan("views") is None
    generate("quickstart", tmp_path / "run", sets, "views", ExecOptions(workers=1, shard_slice="1/2"))
    whole = generate("quickstart", tmp_path / "run", sets, "views", ExecOptions(workers=2))
    assert whole.exit_code == 0 and stage_status(run, "views").done == 3


def test_train_distance_puts_training_views_farther_and_keeps_test_views_at_distance(tmp_path: Path) -> None:
    box = trimesh.creation.box((0.05, 0.05, 0.08))
    write_mesh(tmp_path / "seen" / "box.obj", box)
    write_mesh(tmp_path / "held_out" / "box.obj", box)
    sources = (
        f'meshes.sources=[{{kind="dir", path="{tmp_path / "seen"}", split="train"}}, '
        f'{{kind="dir", path="{tmp_path / "held_out"}", split="test"}}]'
    )
    sets = [sources, *SMALL, "views.train_distance=[2.5, 3.5]"]
    assert generate("quickstart", tmp_path / "run", sets, None, ExecOptions(workers=2)).exit_code == 0
    by_split = {}
    for shard in StageReader(RunDir(tmp_path / "run").stage_dir("views")):
        split = "train" if "seen" in str(shard["mesh_id"][0]) else "test"
        by_split[split] = {k: shard[k] for k in ("distance", "points", "scale", "center", "cloud_pixels")}
    train, test = by_split["train"], by_split["test"]
    assert ((train["distance"] >= 2.5) & (train["distance"] <= 3.5)).all() and np.ptp(train["distance"]) > 0
    np.testing.assert_array_equal(test["distance"], 1.5)
    for cols in (train, test):  # the cloud lies where its view's camera put the box (noise: cm at 3.5 m)
        depth = (cols["points"] / cols["scale"][:, None, None] + cols["center"][:, None])[..., 2]
        assert (np.abs(np.median(depth, axis=1) - cols["distance"]) < 0.06).all()
    # twice as far or more: a quarter of the pixels or fewer
    assert train["cloud_pixels"].mean() < 0.35 * test["cloud_pixels"].mean()
