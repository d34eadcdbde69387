"""The grasps stage end to end on tiny real data: records, frames shared with views, determinism, skips."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from pipelines.engine.rundir import RunDir
from pipelines.engine.status import problem_shards, stage_status
from pipelines.jobs.generate import ExecOptions, generate
from recongen.grasps.collect import grasp_config
from recongen.robots import proximal_of
from recongen.store.mcap_log import summarize_mcap
from recongen.store.records import read_record
from recongen.store.shards import ShardFile
from tests.conftest import write_mesh

SMALL = ["grasps.grasps_per_mesh=6", "views.points_per_cloud=256"]


@pytest.fixture(scope="module")
def grasp_run(tmp_path_factory: pytest.TempPathFactory) -> RunDir:
    root = tmp_path_factory.mktemp("grasps")
    folder = root / "objs"
    write_mesh(folder / "box.obj", trimesh.creation.box((0.05, 0.05, 0.08)))
    write_mesh(folder / "can.obj", trimesh.creation.cylinder(0.03, 0.1))
    write_mesh(folder / "shelf.obj", trimesh.creation.box((0.6, 0.3, 0.4)))  # too large for the hand
    sets = [f'meshes.sources=[{{kind="dir", path="{folder}"}}]', *SMALL]
    result = generate("quickstart", root / "run", sets, "grasps", ExecOptions(workers=2))
    assert result.exit_code == 0
    return RunDir(root / "run")


def test_records_hold_the_cloud_grasp_and_outcome(grasp_run: RunDir) -> None:
    st = stage_status(grasp_run, "grasps")
    assert (st.done, st.skipped, st.samples) == (2, 1, 12)
    ((_, what, reason),) = problem_shards(grasp_run, "grasps", ("skipped",))
    assert what == "objs/shelf" and "too large" in reason
    with ShardFile(grasp_run.shard_path("grasps", 0)) as shard:
        assert shard["points"].shape == (6, 256, 3) and shard["joints"].shape == (6, 16)
        assert shard["config"].shape == (6, 14) and shard["palm_pose"].shape == (6, 7)
        assert set(shard["label"]) <= {0, 1} and set(shard["placement"]) == {"high", "low"}
        for i in range(6):
            # the 14-D config is the palm pose and proximal joints, in the cloud's object frame
            pos, quat = shard["palm_pose"][i, :3], shard["palm_pose"][i, 3:]
            rot = Rotation.from_quat(quat).as_matrix()
            np.testing.assert_allclose(
                shard["config"][i], grasp_config(pos, rot, shard["joints"][i]), atol=1e-5
            )
            np.testing.assert_allclose(shard["config"][i, 6:], proximal_of(shard["joints"][i]), atol=1e-6)
            # roll, pitch, yaw are the extrinsic x-y-z angles of the palm_pose rotation
            rx, ry, rz = (
                Rotation.from_rotvec(np.eye(3)[k] * shard["config"][i, 3 + k]).as_matrix() for k in range(3)
            )
            np.testing.assert_allclose(rz @ ry @ rx, rot, atol=1e-5)
            ok = shard["lift_height"][i] > 0.05 and shard["finger_contacts"][i] >= 2
            assert bool(shard["label"][i]) == ok and (shard["failure"][i] == "") == ok
            assert (shard["executions"][i], shard["successes"][i]) == (1, shard["label"][i])
            assert np.abs(shard["points"][i]).max() <= 0.5 / 1.03 + 1e-6
            assert shard["cloud_pixels"][i] >= 64  # views.min_cloud_points


def test_grasp_frame_is_the_views_frame(grasp_run: RunDir) -> None:
    """The palm's world pose, mapped through the recorded camera and object frame, gives palm_pose."""
    with ShardFile(grasp_run.shard_path("grasps", 1)) as shard:
        for i in range(6):
            cam = shard["camera_pose"][i]
            r_wc = Rotation.from_quat(cam[3:]).as_matrix()
            palm_w = shard["palm_world"][i, :3]
            palm_cam = (palm_w - cam[:3]) @ r_wc
            expect = (palm_cam - shard["center"][i]) * shard["scale"][i]
            np.testing.assert_allclose(shard["palm_pose"][i, :3], expect, atol=1e-4)
            # the recorded rotation is the object's pose seen from the recorded camera, as views store it
            obj = shard["object_pose"][i]
            np.testing.assert_allclose(
                shard["rotation"][i], r_wc.T @ Rotation.from_quat(obj[3:]).as_matrix(), atol=1e-5
            )
            # mesh_to_object puts the mesh file where the cloud is: cloud points lie on the true surface
            m = shard["mesh_to_object"][i].astype(np.float64)
            mesh = trimesh.load(shard["mesh_file"][i], force="mesh", process=False)
            surface = mesh.vertices @ m[:3, :3].T + m[:3, 3]
            lo, hi = surface.min(0), surface.max(0)
            pts = shard["points"][i]
            assert (pts >= lo - 0.05).all() and (pts <= hi + 0.05).all()


def test_grasps_shards_do_not_depend_on_the_worker(tmp_path: Path) -> None:
    folder = tmp_path / "objs"
    write_mesh(folder / "box.obj", trimesh.creation.box((0.05, 0.05, 0.08)))
    write_mesh(folder / "can.obj", trimesh.creation.cylinder(0.03, 0.1))
    sets = [f'meshes.sources=[{{kind="dir", path="{folder}"}}]', *SMALL]
    # one worker makes both shards in turn; two workers make one each
    for name, workers in (("a", 1), ("b", 2)):
        generate("quickstart", tmp_path / name, sets, "grasps", ExecOptions(workers=workers))
    for i in range(2):
        a, b = (read_record(RunDir(tmp_path / n).stage_dir("grasps"), i) for n in ("a", "b"))
        assert a.sha256 == b.sha256 and a.samples == 6


def test_robust_labels_are_the_majority_of_nudged_executions(tmp_path: Path) -> None:
    folder = tmp_path / "objs"
    write_mesh(folder / "box.obj", trimesh.creation.box((0.05, 0.05, 0.08)))
    sets = [f'meshes.sources=[{{kind="dir", path="{folder}"}}]', *SMALL, "grasps.executions=3"]
    assert generate("quickstart", tmp_path / "run", sets, "grasps", ExecOptions(workers=1)).exit_code == 0
    with ShardFile(RunDir(tmp_path / "run").shard_path("grasps", 0)) as shard:
        successes, labels, planned = shard["successes"], shard["label"], shard["failure"] == ""
        assert set(shard["executions"]) == {3} and successes.min() >= 0 and successes.max() <= 3
        np.testing.assert_array_equal(labels, successes >= 2)
        assert np.all(successes[planned] >= 1)  # the planned execution is one of the three
        assert np.all(successes[~planned] <= 2)
        assert successes.sum() > 0, successes  # a box the hand lifts


def test_a_scene_seen_by_too_few_pixels_is_not_attempted(tmp_path: Path) -> None:
    """A pose whose cloud has fewer than views.min_cloud_points pixels gives no record (its object frame,
    scaled by the cloud's extent, would blow up: a one-pixel cloud put a palm 4e7 away); a mesh with no
    other pose is skipped with the reason."""
    folder = tmp_path / "objs"
    write_mesh(folder / "box.obj", trimesh.creation.box((0.05, 0.05, 0.08)))  # a few hundred pixels
    sets = [f'meshes.sources=[{{kind="dir", path="{folder}"}}]', *SMALL, "views.min_cloud_points=5000"]
    assert generate("quickstart", tmp_path / "run", sets, "grasps", ExecOptions(workers=1)).exit_code == 0
    run = RunDir(tmp_path / "run")
    assert stage_status(run, "grasps").samples == 0
    ((_, what, reason),) = problem_shards(run, "grasps", ("skipped",))
    assert what == "objs/box" and reason.startswith("no attempt: the camera saw fewer than 5000 pixels")


def test_grasp_cloud_frame_is_what_the_views_stage_computes(grasp_run: RunDir) -> None:
    """The same observe() at the recorded pose gives the recorded frame, up to the noise of a new draw."""
    from recongen.meshes.catalog import read_catalog_shard
    from recongen.meshes.scene import MeshScene
    from recongen.views.observe import observe
    from recongen.views.settings import ViewSettings

    (mesh,) = read_catalog_shard(grasp_run.shard_path("meshes", 0))
    with ShardFile(grasp_run.shard_path("grasps", 0)) as shard:
        cam, obj = shard["camera_pose"][0].astype(np.float64), shard["object_pose"][0].astype(np.float64)
        r_wc = Rotation.from_quat(cam[3:]).as_matrix()
        t = r_wc.T @ (obj[:3] - cam[:3])
        rot = shard["rotation"][0].astype(np.float64)
        _, frames, to_object = observe(
            MeshScene(mesh.vertices, mesh.faces),
            mesh.scale,
            rot[None],
            t[None],
            ViewSettings(views=1, points=256),
            np.random.default_rng(0),
        )
        np.testing.assert_allclose(frames.center[0], shard["center"][0], atol=0.004)  # Kinect noise: mm
        assert frames.scale[0] == pytest.approx(float(shard["scale"][0]), rel=0.05)
        np.testing.assert_allclose(
            to_object[0] @ mesh.file_to_canonical, shard["mesh_to_object"][0], atol=0.05
        )


def test_mcap_log_holds_cloud_palm_and_outcomes(grasp_run: RunDir) -> None:
    topics = summarize_mcap(grasp_run.log_path("grasps", 0))["topics"]
    assert topics["/object/cloud"]["schema"] == "foxglove.PointCloud"
    assert topics["/grasp/palm"] == {"schema": "foxglove.FrameTransform", "messages": 6}
    assert topics["/grasp/result"]["messages"] == 6
