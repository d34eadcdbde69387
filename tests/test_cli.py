"""The CLI as a user meets it: one-line errors with exit 2 and nothing written, status, inspect, keys."""

from __future__ import annotations

import errno
import json
import os
from pathlib import Path

import numpy as np
import pytest
import torch
import trimesh
from typer.testing import CliRunner

import recontrain.evaluation.reconstruct as reconstruct_module
from cli import app
from pipelines.engine.lock import RunLock
from pipelines.engine.rundir import RunDir
from pipelines.engine.timings import time_spent
from pipelines.jobs.evaluate import evaluate, report_is_current
from pipelines.jobs.train import ORDER
from recongen.meshes.catalog import read_catalog
from recongen.meshes.fetch import ycb_archive
from recongen.sensors.camera import CAMERAS
from recongen.sensors.depth_frames import read_depth
from recongen.sensors.placements import PLACEMENTS
from recontrain.planning.frames import classifier_input
from recontrain.planning.heuristic import heuristic_plan
from recontrain.planning.observations import grasp_scenes
from recontrain.planning.planners import Planners, arm_base, single_threaded
from recontrain.planning.robot_model import ArmHand
from recontrain.planning.synthesis import PlanSettings
from tests.conftest import arrays_of, builtin_set, recon_grasp, recon_grasp_here, tiny_pipeline
from tests.faults import FaultInjector
from tests.http_host import Host, ycb_tgz
from tests.recongen.sensors.test_depth_frames import box_at, tabletop, write_png


def _sets(items: list[str]) -> list[str]:
    return [arg for s in items for arg in ("--set", s)]


def assert_one_line_error(proc, *needles: str) -> None:  # type: ignore[no-untyped-def]
    assert proc.returncode == 2, proc.stderr
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error:"), proc.stderr
    for needle in needles:
        assert needle in lines[0]


def test_generate_status_inspect(tmp_path: Path) -> None:
    run = tmp_path / "run"
    proc = recon_grasp(
        "generate", "quickstart", "--run", str(run), "--stage", "meshes",
        *_sets([*builtin_set(4), "grasps.grasps_per_mesh=4", "grasps.orientations_per_mesh=1"]),
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    status = recon_grasp("status", str(run), "--json")
    counts = json.loads(status.stdout)["stages"]["meshes"]
    assert list(json.loads(status.stdout)["seconds_spent"]) == ["meshes"]  # the one part this run has had
    assert counts == {
        "shards": 4,
        "done": 4,
        "failed": 0,
        "skipped": 0,
        "pending": 0,
        "samples": 4,
        "damaged": 0,
    }
    table = recon_grasp("status", str(run))
    assert table.returncode == 0 and "meshes" in table.stdout
    shard = recon_grasp("inspect", str(run / "meshes" / "shard-00000.h5"))
    assert shard.returncode == 0 and "schema_version = 1" in shard.stdout and "vertices" in shard.stdout
    log = recon_grasp("inspect", str(run / "logs" / "meshes-00000.mcap"))
    assert log.returncode == 0 and "foxglove.PointCloud" in log.stdout and "/job/events" in log.stdout
    again = recon_grasp("resume", str(run))  # the rest of the generate job: views and grasps
    assert again.returncode == 0 and "4 done" in again.stderr and "grasps: 4 done" in again.stderr


def test_bad_key_gives_one_line_and_writes_nothing(tmp_path: Path) -> None:
    run = tmp_path / "run"
    proc = recon_grasp("generate", "quickstart", "--run", str(run), "--set", "views.view_per_mesh=2")
    assert_one_line_error(proc, "views.view_per_mesh", "views.views_per_mesh")
    assert not run.exists()


def test_wrong_type_and_missing_pipeline(tmp_path: Path) -> None:
    run = tmp_path / "run"
    assert_one_line_error(
        recon_grasp("generate", "quickstart", "--run", str(run), "--set", "run.seed=x"),
        "run.seed",
        "expected int",
    )
    assert_one_line_error(
        recon_grasp("generate", str(tmp_path / "none.toml"), "--run", str(run)), "not found"
    )
    assert_one_line_error(
        recon_grasp("generate", "quickstart", "--run", str(run), "--stage", "mesh"), "did you mean 'meshes'"
    )
    assert not run.exists()


def test_missing_or_empty_dir_source(tmp_path: Path) -> None:
    run = tmp_path / "run"
    missing = f'meshes.sources=[{{kind="dir", path="{tmp_path / "absent"}"}}]'
    assert_one_line_error(
        recon_grasp("generate", "quickstart", "--run", str(run), "--set", missing), "does not exist"
    )
    (tmp_path / "empty").mkdir()
    (tmp_path / "empty" / "readme.txt").write_text("no meshes here")
    empty = f'meshes.sources=[{{kind="dir", path="{tmp_path / "empty"}"}}]'
    assert_one_line_error(recon_grasp("generate", "quickstart", "--run", str(run), "--set", empty), "no mesh")
    assert not run.exists()


def test_locked_run_is_refused(tmp_path: Path) -> None:
    run = tmp_path / "run"
    first = recon_grasp(
        "generate", "quickstart", "--run", str(run), "--stage", "meshes", *_sets(builtin_set(2))
    )
    assert first.returncode == 0
    before = sorted(p.name for p in (run / "meshes").iterdir())
    with RunLock(run):
        proc = recon_grasp(
            "generate", "quickstart", "--run", str(run), "--stage", "meshes", *_sets(builtin_set(2))
        )
    assert_one_line_error(proc, "locked by pid", str(os.getpid()))
    assert sorted(p.name for p in (run / "meshes").iterdir()) == before


def test_a_run_path_through_a_broken_link_is_one_line(tmp_path: Path) -> None:
    (tmp_path / "runs").symlink_to(tmp_path / "gone")  # a link to a folder since removed
    proc = recon_grasp("generate", "quickstart", "--run", str(tmp_path / "runs" / "a"), "--stage", "meshes",
                       *_sets(builtin_set(2)))  # fmt: skip
    assert_one_line_error(proc, "cannot make the run folder", "is not a folder")
    assert not (tmp_path / "gone").exists()  # the link is not followed to make its folder
    (tmp_path / "file").write_text("not a folder")
    proc = recon_grasp("generate", "quickstart", "--run", str(tmp_path / "file" / "a"), "--stage", "meshes",
                       *_sets(builtin_set(2)))  # fmt: skip
    assert_one_line_error(proc, "cannot make the run folder", "is not a folder")
    assert (tmp_path / "file").read_text() == "not a folder"


def test_changed_config_on_resume_names_the_keys(tmp_path: Path) -> None:
    run = tmp_path / "run"
    recon_grasp("generate", "quickstart", "--run", str(run), "--stage", "meshes", *_sets(builtin_set(2)))
    toml_before = (run / "pipeline.toml").read_text()
    proc = recon_grasp(
        "generate",
        "quickstart",
        "--run",
        str(run),
        "--stage",
        "meshes",
        *_sets([*builtin_set(2), "views.views_per_mesh=3"]),
    )
    assert_one_line_error(proc, "changed: views.views_per_mesh")
    assert (run / "pipeline.toml").read_text() == toml_before


def test_keys_lists_every_key_with_its_doc() -> None:
    proc = recon_grasp("keys", "views")
    assert (
        proc.returncode == 0 and "views.views_per_mesh" in proc.stdout and "meshes.sources" not in proc.stdout
    )


def test_run_end_to_end_writes_a_complete_report(tmp_path: Path) -> None:
    sets = tiny_pipeline(tmp_path / "objs")
    sets += ["evaluate.resolution=32", "evaluate.views_per_object=2", "evaluate.gallery_objects=2"]
    sets += [f"train.{m}.epochs=1" for m in ("pointsdf", "voxelcnn", "grasp_pointsdf_scratch",
             "grasp_pointsdf_fixed", "grasp_voxelcnn_scratch", "grasp_voxelcnn_fixed")]  # fmt: skip
    sets += [f"train.{m}.batch_size=4" for m in ("pointsdf", "voxelcnn")]
    # one seed a plan (models this small accept none: each plan would try every seed), one scene
    sets += ["trial.max_seeds=1", "trial.objects=1", "trial.orientations=1", 'trial.placements=["high"]']
    run = tmp_path / "run"
    proc = recon_grasp("run", "--run", str(run), "--workers", "2", *_sets(sets))
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "pybullet build time" not in proc.stderr + proc.stdout  # the simulator's banner is kept off
    report = run / "report" / "report.md"
    assert f"report: {report}" in proc.stdout
    text = report.read_text()
    assert "cf. Table I" in text and "cf. Fig. 4" in text and "paper: PointSDF, Grasp DB" in text
    assert "cf. Fig. 7" in text and "geometry-blind baseline" in text  # run ends with the trials
    metrics = json.loads((run / "report" / "metrics.json").read_text())
    recon = metrics["reconstruction"]
    assert set(recon) == {"pointsdf", "voxelcnn"} and 0 <= recon["pointsdf"]["all"]["iou"]["mean"] <= 1
    grasp_nets = {"grasp-pointsdf-scratch", "grasp-pointsdf-fixed", "grasp-voxelcnn-scratch",
                  "grasp-voxelcnn-fixed", "grasp-blind"}  # fmt: skip
    assert set(metrics["grasps"]) == grasp_nets
    for s in metrics["grasps"].values():  # calibrated on the validation split, with its threshold
        assert 0 <= s["threshold"] <= 1 and 0 <= s["ece"] <= 1 and 0 <= s["f1_at_threshold"] <= 1
        assert s["objects_within"] == 0 or 0 <= s["roc_auc_within"] <= 1
    rows = (run / "report" / "reconstruction.csv").read_text().splitlines()
    assert len(rows) - 1 == 2 * metrics["run"]["test_views"] > 0  # one row per test view and model
    for figure in ("gallery.png", "sdf_slices.png", "f1.png", "calibration.png"):
        assert (run / "report" / figure).read_bytes()[:4] == b"\x89PNG", figure
    for model in ("pointsdf", "grasp-voxelcnn-fixed"):
        assert (run / "models" / model / "best.pt").is_file()
    # where the time went: every stage, every model, the evaluation and the trials, in the order they ran
    spent = time_spent(run)
    assert list(spent) == ["meshes", "views", "grasps", *ORDER, "evaluate", "trials"]
    assert all(seconds >= 0 for seconds in spent.values()) and spent["pointsdf"] > 0
    assert f"time spent: {sum(spent.values()) / 60:.1f} min: meshes" in proc.stdout
    # the rest in this process: each fresh interpreter would cost seconds and test nothing more
    again = recon_grasp_here("run", "--run", str(run), "--workers", "2", *_sets(sets))
    assert again.returncode == 0 and f"report: {report}" in again.stdout  # all done: resumes to the end
    resumed = time_spent(run)  # the resumed parts add their seconds to the same parts
    assert list(resumed) == list(spent) and resumed["trials"] > spent["trials"]
    assert "time spent: " in recon_grasp_here("status", str(run)).stdout
    test_ids = sorted(m.mesh_id for m in read_catalog(run / "meshes") if m.split == "test")
    planned = recon_grasp_here("plan", "--run", str(run), "--trial-object", test_ids[0])
    assert planned.returncode == 0, planned.stderr[-2000:]  # that planning repeats: the trials below
    for method in ("reconstruction", "partial-view"):
        saved = json.loads((run / "plans" / f"{test_ids[0].replace('/', '_')}-{method}.json").read_text())
        assert len(saved["arm_joints"]) == 7 and len(saved["hand_joints"]) == 16
        assert saved["min_table_distance_m"] >= 0.005 - 1e-4 and saved["seeds_tried"] == 1
    grasp_only = recon_grasp_here("evaluate", "--run", str(run), "--what", "grasp")
    assert grasp_only.returncode == 0
    assert json.loads((run / "report" / "metrics.json").read_text())["reconstruction"] == recon  # kept
    _evaluation_on_a_full_disk(run)
    _trials_and_a_cloud_plan(run, recon)
    _heuristic_seeds(run)
    _one_embedding_for_reconstruction_grasping(run)
    _seeds_made_ahead_in_helpers(run)
    _reconstruct_from_a_depth_frame(run)
    _a_report_made_under_two_configs_is_not_current(run)


def _a_report_made_under_two_configs_is_not_current(run: Path) -> None:
    """The reconstruction part evaluated on fewer views, then the grasp part under the run's own
    config: `run` must evaluate again, not keep a report whose parts disagree."""
    rundir = RunDir(run)
    assert report_is_current(rundir, rundir.load_config())
    evaluate(None, run, "recon", ["evaluate.views_per_object=1"])
    evaluate(None, run, "grasp")
    assert not report_is_current(rundir, rundir.load_config())
    evaluate(None, run, "recon")
    assert report_is_current(rundir, rundir.load_config())


def _evaluation_on_a_full_disk(run: Path) -> None:
    """Each write of `evaluate --what grasp` (figures, metrics.json, report.md) fails in turn: one line,
    exit 1, no partial file, and what the report had stays whole; then it completes."""
    injector, runner = FaultInjector.installed(), CliRunner()
    before = {p.name: p.read_bytes() for p in (run / "report").iterdir() if p.is_file()}
    injector.arm(run / "report")
    assert runner.invoke(app, ["evaluate", "--run", str(run), "--what", "grasp"]).exit_code == 0
    writes = injector.disarm()
    assert writes >= 4
    for at in range(1, writes + 1):
        injector.arm(run / "report", at, errno.ENOSPC)
        faulty = runner.invoke(app, ["evaluate", "--run", str(run), "--what", "grasp"])
        injector.disarm()
        assert faulty.exit_code == 1 and "Traceback" not in faulty.stderr, faulty.stderr
        assert [ln for ln in faulty.stderr.splitlines() if ln.strip()][-1].startswith("error: no space left")
        assert not list(run.rglob("*.partial*"))
        json.loads((run / "report" / "metrics.json").read_text())  # whole, old or new
    for name, data in before.items():  # the same models and data: the same report once it completes
        assert (run / "report" / name).read_bytes() == data, name


def _trials_and_a_cloud_plan(run: Path, recon: dict) -> None:  # type: ignore[type-arg]
    """The trials `run` ended with: the Fig. 7 section with the three planners, a shard made again is the
    same, changed settings are refused; and `plan --cloud` on a cloud written from a trial's observation."""
    metrics = json.loads((run / "report" / "metrics.json").read_text())
    assert metrics["reconstruction"] == recon and metrics["grasps"]  # the earlier parts are kept
    trials = metrics["trials"]
    assert set(trials) == {"reconstruction", "partial-view", "heuristic"}
    for method in trials.values():
        r = method["all"]
        assert r["trials"] == 1 and 0 <= r["success_rate"] <= 1 and r["planning_seconds_mean"] > 0
        assert 0 <= r["penetration_rate"] <= 1 and 0 <= r["path_collision_rate"] <= 1
    assert (run / "report" / "trials.png").read_bytes()[:4] == b"\x89PNG"
    shard = run / "trials" / "shard-00000.h5"
    first = arrays_of(shard)
    shard.unlink()
    (run / "trials" / "shard-00000.json").unlink()
    assert recon_grasp_here("trial", "--run", str(run), "--workers", "0").returncode == 0
    again = arrays_of(shard)
    for key in first:  # made again in this process rather than a worker's
        if key != "planning_seconds":  # the same plans and outcomes, the time aside
            floats = first[key].dtype.kind == "f"  # NaN where a trial has no such event (say, no collision)
            assert np.array_equal(first[key], again[key], equal_nan=floats), key
    assert not list((run / "trials").glob("*.progress"))  # the progress of each trial is gone once recorded
    changed = recon_grasp_here("trial", "--run", str(run), *_sets(["trial.orientations=2"]))
    assert_one_line_error(changed, "trial.orientations")
    cloud = run / "cloud.ply"
    _write_world_cloud(shard, cloud)
    planned = recon_grasp_here("plan", "--run", str(run), "--cloud", str(cloud), "--method", "partial-view")
    assert planned.returncode == 0, planned.stderr[-2000:]
    saved = json.loads((run / "plans" / "cloud-partial-view.json").read_text())
    assert saved["camera"] == "high" and len(saved["arm_joints"]) == 7
    missing = recon_grasp_here("plan", "--run", str(run), "--cloud", str(run / "none.ply"))
    assert_one_line_error(missing, "no such")


def test_train_and_evaluate_refuse_a_run_without_shards(tmp_path: Path) -> None:
    run = tmp_path / "run"
    assert recon_grasp("generate", "quickstart", "--run", str(run), "--stage", "meshes",
                       *_sets(builtin_set(2))).returncode == 0  # fmt: skip
    here = recon_grasp_here
    assert_one_line_error(here("train", "--run", str(run), "--model", "pointsdf"), "views stage")
    assert_one_line_error(here("evaluate", "--run", str(run)), "views stage")
    assert_one_line_error(here("train", "--run", str(run), "--set", "views.sdf_points=8"), "frozen")
    assert_one_line_error(here("evaluate", "--run", str(run), "--what", "both"), "--what")


def _write_world_cloud(shard: Path, path: Path) -> None:
    """The first trial's observed cloud, back in the world frame, as a .ply a user might bring."""
    import open3d as o3d
    from scipy.spatial.transform import Rotation

    a = arrays_of(shard)
    camera = a["camera_pose"][0].astype(np.float64)
    world = (a["points"][0] / a["scale"][0] + a["center"][0]) @ Rotation.from_quat(camera[3:]).as_matrix().T
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(world + camera[:3]))
    assert o3d.io.write_point_cloud(str(path), pcd)


def _heuristic_seeds(run: Path) -> None:
    """`seed_grasps = "heuristic"`: the learned planner starts from the data collection's grasps of the cloud,
    the best by the seed score first, and plans from them."""
    planners = Planners(run / "models", ArmHand(), arm_base())
    obs = grasp_scenes(run / "grasps", {m.mesh_id: m for m in read_catalog(run / "meshes")})[0].observation
    settings = PlanSettings(seed_grasps="heuristic", max_seeds=2)
    problem = planners.problem("reconstruction", obs, settings)
    with single_threaded():
        seeds = planners.heuristic_seeds(problem, obs, settings, np.random.default_rng(3))
        rng = np.random.default_rng(3)  # the same draws, made here
        args = (planners.robot, planners.base, obs.points, obs.frame, planners.heuristic, rng)
        draws = [heuristic_plan(*args).q for _ in range(4)]
        plan = planners.plan("reconstruction", obs, np.random.default_rng(3), settings)
    assert len(seeds) == 2 and all(any(np.array_equal(s, d) for d in draws) for s in seeds)
    scores = problem.seed_score(torch.as_tensor(np.stack(seeds)))
    assert scores[0] >= scores[1]
    assert 1 <= plan.seeds_tried <= 2 and plan.min_table_distance >= settings.margin - 1e-4


def _seeds_made_ahead_in_helpers(run: Path) -> None:
    """Plans whose seeds are solved in 3 processes (helpers forked from this one) are the plans made in one,
    rehearsals and diagnostics included, whether a helper's part is taken or not."""
    planners = Planners(run / "models", ArmHand(), arm_base())
    scenes = grasp_scenes(run / "grasps", {m.mesh_id: m for m in read_catalog(run / "meshes")})
    for method in ("reconstruction", "partial-view"):
        for scene in scenes[:2]:
            plans = [
                planners.plan(method, scene.observation, np.random.default_rng(5),
                              PlanSettings(max_seeds=4, rehearse=True, rehearsals=2, processes=processes))
                for processes in (1, 3)
            ]  # fmt: skip
            assert np.array_equal(plans[0].q, plans[1].q) and plans[0].diagnostics == plans[1].diagnostics
            assert plans[0].rehearsal == plans[1].rehearsal
    assert len(planners._forked) == 2 and all(h.alive for h in planners._forked)
    planners.close()


def _one_embedding_for_reconstruction_grasping(run: Path) -> None:
    """PointSDF-Fixed froze PointSDF's encoder, so Reconstruction-Grasping embeds each cloud once, for both,
    and scores as the classifier's own embedding would."""
    planners = Planners(run / "models", ArmHand(), arm_base())
    assert planners.shares_encoder == {"reconstruction": True, "partial-view": False}
    obs = grasp_scenes(run / "grasps", {m.mesh_id: m for m in read_catalog(run / "meshes")})[0].observation
    calls = []
    for net in (planners.pointsdf, planners.classifiers["reconstruction"]):
        net.encoder.register_forward_hook(lambda *_, net=net: calls.append(net))  # type: ignore[misc]
    problem = planners.problem("reconstruction", obs, PlanSettings(rehearse=False))
    assert calls == [planners.pointsdf]
    q = torch.as_tensor(np.stack([planners.robot.lower, planners.robot.upper]).mean(0)[None])
    net = planners.classifiers["reconstruction"]
    cloud = torch.as_tensor(obs.points, dtype=torch.float32)[None]
    with torch.no_grad():
        own = net.embed(cloud)
        config = classifier_input(planners.robot, q, obs.frame, problem.base)
        extent = torch.as_tensor(obs.extent, dtype=torch.float32)[None]
        logit = net.from_embedding(own, extent, config.float(), torch.zeros(1, dtype=torch.long), cloud)
        expected = torch.nn.functional.logsigmoid(net.calibrated(logit))
        assert torch.equal(problem.log_h(config).float(), expected)


class BallField:
    """Stands in for PointSDF: a ball of radius 0.4 about the object frame's origin (object units)."""

    def __init__(self, net: object, points: np.ndarray, device: object):
        self.points = points

    def __call__(self, queries: np.ndarray) -> np.ndarray:
        return (np.linalg.norm(queries, axis=1) - 0.4).astype(np.float32)


class EmptyField(BallField):
    """Stands in for a PointSDF that puts every query outside: no surface. (A one-epoch net draws none on
    some CPUs and a few faces on others.)"""

    def __call__(self, queries: np.ndarray) -> np.ndarray:
        return np.ones(len(queries), dtype=np.float32)


def _reconstruct_from_a_depth_frame(run: Path) -> None:
    """`reconstruct` on a depth PNG of a box on the table: the mesh in metres in the world frame of the camera
    pose, around the box; each bad input one line, exit 2, nothing written."""
    eye = PLACEMENTS["high"]
    depth, r_wc = tabletop([box_at(0.0, 0.0, (0.05, 0.05, 0.07))], eye)
    png = write_png(depth, run / "frame.png")
    pose = np.eye(4)
    pose[:3, :3], pose[:3, 3] = r_wc, eye
    np.savetxt(run / "pose.txt", pose)
    cam = CAMERAS["kinect_v1"]
    k = f"{cam.fx},{cam.fy},{cam.cx},{cam.cy}"
    out = run / "recon" / "box.ply"
    args = ["reconstruct", "--run", str(run), "--depth", str(png), "--intrinsics", k,
            "--camera-pose", str(run / "pose.txt"), "-o", str(out), "--resolution", "32"]  # fmt: skip
    with pytest.MonkeyPatch.context() as mp:  # a net that draws no surface: said, and nothing written
        mp.setattr(reconstruct_module, "PointSDFField", EmptyField)
        failed = recon_grasp_here(*args)
    assert_one_line_error(failed, "PointSDF found no surface")
    assert not out.exists()
    with pytest.MonkeyPatch.context() as mp:  # a net that draws a ball of radius 0.4 at the cloud's centre
        mp.setattr(reconstruct_module, "PointSDFField", BallField)
        done = recon_grasp_here(*args, "--sdf", str(run / "recon" / "box.npz"))
    assert done.returncode == 0, done.stderr[-2000:]
    assert f"-> {out}" in done.stdout and "clusters above the table: [" in done.stdout
    mesh = trimesh.load(out, force="mesh")
    # in metres in the world: centred in the box (on the part the camera sees), the ball's radius times the
    # cloud's size
    centre = mesh.vertices.mean(0)
    assert np.all(np.abs(centre[:2]) < 0.025 + 0.01) and 0.0 < centre[2] < 0.07 + 0.01
    radius = np.linalg.norm(mesh.vertices - mesh.vertices.mean(0), axis=1)
    assert 0.4 * 1.03 * 0.05 < radius.mean() < 0.4 * 1.03 * 0.11  # the cloud's longest side: 5-11 cm
    grid = np.load(run / "recon" / "box.npz")
    metres = np.linalg.det(grid["object_to_output"][:3, :3]) ** (1 / 3)
    assert grid["sdf"].shape == (33, 33, 33) and grid["sdf"].min() >= -0.4 * metres - 1e-6  # in metres
    pose_args = ["--camera-pose", str(run / "pose.txt"), "--method", "partial-view"]
    planned = recon_grasp_here("plan", "--run", str(run), "--depth", str(png), "--intrinsics", k, *pose_args)
    assert planned.returncode == 0, planned.stderr[-2000:]
    saved = json.loads((run / "plans" / "frame-partial-view.json").read_text())
    assert saved["object"]["object_index"] == 0 and saved["object"]["object_points"] >= 100
    assert len(saved["arm_joints"]) == 7 and saved["min_table_distance_m"] >= 0.005 - 1e-4
    no_pose = recon_grasp_here("plan", "--run", str(run), "--depth", str(png), "--intrinsics", k)
    assert_one_line_error(no_pose, "--camera-pose is needed")
    test_id = sorted(m.mesh_id for m in read_catalog(run / "meshes") if m.split == "test")[0]
    framed = recon_grasp_here("frame", "--run", str(run), "--object", test_id, "-o", str(run / "framed.png"))
    assert framed.returncode == 0 and f"--intrinsics {k}" in framed.stdout, framed.stderr[-2000:]
    seen = read_depth(run / "framed.png")
    assert np.isfinite(seen).mean() > 0.5 and np.allclose(np.loadtxt(run / "framed.pose.txt"), pose)
    assert_one_line_error(recon_grasp_here("frame", "--run", str(run), "--object", "nope", "-o",
                                           str(run / "nope.png")), "no mesh 'nope'")  # fmt: skip
    assert not (run / "nope.png").exists()
    empty, _ = tabletop([], eye)
    shell = np.random.default_rng(0).normal(size=(3000, 3))
    np.save(run / "shell.npy", shell / np.linalg.norm(shell, axis=1, keepdims=True) * 0.3)
    np.save(run / "xyzrgb.npy", np.ones((500, 6)))  # a reshape to [-1, 3] would take it for 1000 points
    table_only = write_png(empty, run / "empty.png")
    bad = run / "recon" / "bad.ply"
    base = ["reconstruct", "--run", str(run), "-o", str(bad)]
    for extra, message in (
        (["--depth", str(run / "nope.png"), "--intrinsics", k], "no such file"),
        (["--depth", str(png)], "--depth needs --intrinsics"),
        (["--depth", str(png), "--intrinsics", "580,580,900,240"], "outside the 640 x 480"),
        (["--depth", str(table_only), "--intrinsics", k], "no object above the table"),
        (["--cloud", str(run / "shell.npy")], "no table plane"),
        (["--cloud", str(run / "xyzrgb.npy")], "not [N, 3] points"),
        (["--depth", str(png), "--intrinsics", k, "--cloud", str(run / "shell.npy")], "give one of"),
        (["--depth", str(png), "--intrinsics", k, "--object-index", "4"], "--object-index 4"),
        (["--depth", str(png), "--intrinsics", k, "--resolution", "48"], "a power of two"),
    ):
        assert_one_line_error(recon_grasp_here(*base, *extra), message)
        assert not bad.exists()


def test_fetch_unpacks_ycb_from_an_archive_and_refuses_bad_names(
    ycb_host: tuple[Host, str], tmp_path: Path
) -> None:
    state, base = ycb_host
    state.files[f"/data/google/{ycb_archive('025_mug')}"] = ycb_tgz("025_mug")
    to = tmp_path / "ycb"
    proc = recon_grasp("fetch", "ycb", "--objects", "025_mug", "--base-url", base, "--to", str(to))
    assert proc.returncode == 0, proc.stderr
    assert (to / "025_mug" / "google_16k" / "textured.obj").is_file()
    missing = recon_grasp("fetch", "ycb", "--objects", "999_nothing", "--base-url", base, "--to", str(to))
    assert_one_line_error(missing, "999_nothing", "404")
    assert_one_line_error(recon_grasp("fetch", "grasp-database"), "not publicly hosted")
    assert_one_line_error(recon_grasp("fetch", "shapenet"), "unknown data set")
