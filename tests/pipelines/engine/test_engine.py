"""The run engine: resume after kill -9, checksums, locks, slices, retries, executors."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from pipelines.config.schema import PipelineConfig
from pipelines.engine import driver
from pipelines.engine.driver import NoProgress, drive_stage, parse_slice
from pipelines.engine.executors import LocalExecutor
from pipelines.engine.lock import RunLock, overlaps
from pipelines.engine.rundir import RunDir
from pipelines.engine.status import stage_status
from pipelines.errors import BadInput, LockHeld
from recongen.store.records import read_record, sha256_file
from tests.conftest import REPO, arrays_of, builtin_set, recon_grasp
from tests.pipelines.engine.stages_for_tests import TOY, ToyStage


@pytest.fixture
def toy(monkeypatch: pytest.MonkeyPatch) -> ToyStage:
    for attr, value in {"shards": 12, "delay": 0.0, "skip": (), "fail_marker": "", "row_delay": 0.0}.items():
        monkeypatch.setattr(TOY, attr, value)
    return TOY


@pytest.fixture(scope="module")
def pool():
    ex = LocalExecutor(2)
    yield ex
    ex.shutdown()


def new_run(root: Path, cfg: PipelineConfig | None = None) -> tuple[RunDir, PipelineConfig]:
    cfg = cfg or PipelineConfig()
    run = RunDir(root)
    run.freeze_config(cfg)
    return run, cfg


def shard_arrays(run: RunDir, stage: str, n: int) -> list[dict]:
    return [arrays_of(run.shard_path(stage, i)) for i in range(n)]


def test_stage_makes_every_shard_with_records(tmp_path: Path, toy: ToyStage, pool: LocalExecutor) -> None:
    toy.skip = (5,)
    run, cfg = new_run(tmp_path / "run")
    report = drive_stage(run, toy, cfg, pool)
    assert (report.done, report.skipped, report.failed) == (11, 1, 0)
    assert report.samples == sum(i % 3 + 1 for i in range(12) if i != 5)
    rec = read_record(run.stage_dir("toy"), 3)
    assert rec.state == "done" and rec.sha256 == sha256_file(run.shard_path("toy", 3)) and rec.samples == 1
    skipped = read_record(run.stage_dir("toy"), 5)
    assert skipped.state == "skipped" and skipped.error == "unusable input"
    st = stage_status(run, "toy")
    assert (st.shards, st.done, st.skipped, st.pending, st.samples) == (12, 11, 1, 0, report.samples)


def test_arrays_do_not_depend_on_workers_or_attempts(
    tmp_path: Path, toy: ToyStage, pool: LocalExecutor
) -> None:
    one = LocalExecutor(1)
    a, cfg = new_run(tmp_path / "a")
    b, _ = new_run(tmp_path / "b")
    drive_stage(a, toy, cfg, one)
    one.shutdown()
    drive_stage(b, toy, cfg, pool)
    for i in range(toy.shards):
        assert sha256_file(a.shard_path("toy", i)) == sha256_file(b.shard_path("toy", i))
    other_seed = PipelineConfig()
    other_seed.run.seed = 1
    c, _ = new_run(tmp_path / "c", other_seed)
    drive_stage(c, toy, other_seed, pool)
    assert (arrays_of(c.shard_path("toy", 0))["value"] != arrays_of(a.shard_path("toy", 0))["value"]).all()


def test_kill_minus_9_then_resume_equals_an_uninterrupted_run(tmp_path: Path) -> None:
    args = ["--stage", "meshes", "--workers", "1", *[arg for s in builtin_set(30) for arg in ("--set", s)]]
    ref = recon_grasp("generate", "quickstart", "--run", str(tmp_path / "ref"), *args)
    assert ref.returncode == 0, ref.stderr

    run_dir = tmp_path / "killed"
    cmd = [
        sys.executable,
        "-c",
        "from cli import app; app()",
        "generate",
        "quickstart",
        "--run",
        str(run_dir),
        *args,
    ]
    proc = subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 120
    while time.time() < deadline and len(list((run_dir / "meshes").glob("shard-*.json"))) < 6:
        time.sleep(0.01)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    finished_before = len(list((run_dir / "meshes").glob("shard-*.json")))
    assert 6 <= finished_before < 30, "the driver was not killed in the middle of the stage"

    resumed = recon_grasp("generate", "quickstart", "--run", str(run_dir), *args)
    assert resumed.returncode == 0, resumed.stderr
    killed, reference = RunDir(run_dir), RunDir(tmp_path / "ref")
    for i in range(30):
        rec = read_record(killed.stage_dir("meshes"), i)
        assert rec is not None and rec.state == "done" and rec.samples == 1
        assert rec.sha256 == read_record(reference.stage_dir("meshes"), i).sha256
        got, want = arrays_of(killed.shard_path("meshes", i)), arrays_of(reference.shard_path("meshes", i))
        assert got.keys() == want.keys()
        for key in want:
            assert (got[key] == want[key]).all(), key
    ids = [str(arrays_of(killed.shard_path("meshes", i))["mesh_id"][0]) for i in range(30)]
    assert len(set(ids)) == 30, "a mesh was duplicated or lost"
    assert not list(run_dir.rglob("*.partial-*")), "temporary files were left behind"


def test_altered_or_truncated_done_shard_is_made_again(
    tmp_path: Path, toy: ToyStage, pool: LocalExecutor
) -> None:
    run, cfg = new_run(tmp_path / "run")
    drive_stage(run, toy, cfg, pool)
    good = {i: sha256_file(run.shard_path("toy", i)) for i in (2, 7)}
    truncated = run.shard_path("toy", 2)
    truncated.write_bytes(truncated.read_bytes()[:100])
    altered = run.shard_path("toy", 7)
    data = bytearray(altered.read_bytes())
    data[len(data) // 2] ^= 0xFF  # same size, one flipped byte: only the checksum can tell
    altered.write_bytes(bytes(data))
    report = drive_stage(run, toy, cfg, pool)
    assert report.remade == 2 and report.done == toy.shards
    for i, sha in good.items():
        assert sha256_file(run.shard_path("toy", i)) == sha
        assert read_record(run.stage_dir("toy"), i).attempts == 2


def test_failed_shard_is_retried_then_resumed(tmp_path: Path, toy: ToyStage, pool: LocalExecutor) -> None:
    marker = tmp_path / "fail"
    marker.touch()
    toy.fail_marker = str(marker)
    run, cfg = new_run(tmp_path / "run")
    report = drive_stage(run, toy, cfg, pool, retries=2)
    rec = read_record(run.stage_dir("toy"), 0)
    assert report.failed == 1 and rec.state == "failed" and rec.attempts == 3
    assert "injected failure" in rec.error and "RuntimeError" in rec.traceback
    assert stage_status(run, "toy").failed == 1
    marker.unlink()
    again = drive_stage(run, toy, cfg, pool, retries=0)
    assert again.failed == 0 and again.done == toy.shards
    assert read_record(run.stage_dir("toy"), 0).attempts == 4


def test_shard_slices_partition_the_stage(tmp_path: Path, toy: ToyStage, pool: LocalExecutor) -> None:
    whole, cfg = new_run(tmp_path / "whole")
    drive_stage(whole, toy, cfg, pool)
    sliced, _ = new_run(tmp_path / "sliced")
    first = drive_stage(sliced, toy, cfg, pool, shard_slice=parse_slice("0/2"))
    assert stage_status(sliced, "toy").pending == toy.shards - first.shards
    second = drive_stage(sliced, toy, cfg, pool, shard_slice=parse_slice("1/2"))
    assert first.shards + second.shards == toy.shards
    assert stage_status(sliced, "toy").done == toy.shards
    for i in range(toy.shards):
        assert sha256_file(whole.shard_path("toy", i)) == sha256_file(sliced.shard_path("toy", i))
    for bad in ("2/2", "a/b", "1/0"):
        with pytest.raises(BadInput):
            parse_slice(bad)


def test_lock_refuses_a_second_driver_and_names_the_holder(tmp_path: Path) -> None:
    root = tmp_path / "run"
    with RunLock(root):
        with pytest.raises(LockHeld, match=rf"locked by pid {os.getpid()} on {os.uname().nodename}"):
            RunLock(root).acquire()
        with pytest.raises(LockHeld):
            RunLock(root, (0, 2)).acquire()  # a slice driver conflicts with a whole-run driver
    with RunLock(root, (0, 2)):
        with pytest.raises(LockHeld, match="slice-0-of-2"):
            RunLock(root, (0, 2)).acquire()
        with pytest.raises(LockHeld, match="slice-0-of-2"):
            RunLock(root, (2, 4)).acquire()  # 2/4 makes shards 2, 6, ... which 0/2 makes too
        with RunLock(root, (1, 2)):  # disjoint slices run side by side
            pass
        with RunLock(root, (1, 4)), RunLock(root, (3, 4)):
            pass
        with pytest.raises(LockHeld):
            RunLock(root).acquire()
    RunLock(root).acquire().release()  # every lock released: the run is free again


def test_a_refused_slice_driver_leaves_no_lock_file_of_its_own(tmp_path: Path) -> None:
    root = tmp_path / "run"
    with RunLock(root):
        with pytest.raises(LockHeld):
            RunLock(root, (1, 2)).acquire()
        assert sorted(p.name for p in root.glob(".lock*")) == [".lock"]
    # held and released normally, a lock file (naming its last holder) stays
    with RunLock(root, (1, 2)), pytest.raises(LockHeld, match="slice-1-of-2"):
        RunLock(root).acquire()
    assert sorted(p.name for p in root.glob(".lock*")) == [".lock", ".lock.slice-1-of-2"]


def test_lock_of_a_killed_driver_does_not_block(tmp_path: Path) -> None:
    root = tmp_path / "run"
    code = (
        "import sys, time; from pathlib import Path; from pipelines.engine.lock import RunLock; "
        "RunLock(Path(sys.argv[1])).acquire(); print('held', flush=True); time.sleep(60)"
    )
    holder = subprocess.Popen(
        [sys.executable, "-c", code, str(root)], cwd=REPO, stdout=subprocess.PIPE, text=True
    )
    assert holder.stdout.readline().strip() == "held"
    with pytest.raises(LockHeld, match=f"pid {holder.pid}"):
        RunLock(root).acquire()
    holder.kill()
    holder.wait()
    RunLock(root).acquire().release()


def test_overlapping_slices() -> None:
    assert overlaps((0, 2), (2, 4)) and not overlaps((1, 2), (2, 4)) and overlaps(None, (3, 5))
    assert not overlaps((0, 3), (1, 3)) and overlaps((1, 6), (3, 4))


def test_ray_executor_on_a_local_cluster(tmp_path: Path) -> None:
    ray = pytest.importorskip("ray")
    from pipelines.jobs.generate import ExecOptions, generate

    try:
        result = generate(
            "quickstart", tmp_path / "run", builtin_set(6), "meshes", ExecOptions(executor="ray", workers=2)
        )
    finally:
        ray.shutdown()
    assert result.exit_code == 0 and result.stages[0].done == 6
    workers = {read_record(RunDir(tmp_path / "run").stage_dir("meshes"), i).worker for i in range(6)}
    assert all(w and not w.endswith(f":{os.getpid()}") for w in workers), "shards ran in the driver process"


class Recorded(NoProgress):
    def __init__(self) -> None:
        self.partials: list[int] = []
        self.advances: list[int] = []

    def partial(self, samples: int) -> None:
        self.partials.append(samples)

    def advance(self, result: object, completed: int, samples: int) -> None:
        self.advances.append(samples)


def test_a_long_shard_moves_the_bar_before_it_ends(
    tmp_path: Path, toy: ToyStage, pool: LocalExecutor, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(driver, "POLL_SECONDS", 0.05)
    toy.shards, toy.row_delay = 3, 0.4  # shard 2 makes its 3 rows over 1.2 s
    run, cfg = new_run(tmp_path / "run")
    bar = Recorded()
    drive_stage(run, toy, cfg, pool, progress=bar)
    assert bar.advances[-1] == 1 + 2 + 3
    assert any(0 < p < 6 and p not in bar.advances for p in bar.partials), (bar.partials, bar.advances)
    assert bar.partials == sorted(bar.partials)  # the bar never runs back
    assert not list(run.stage_dir("toy").glob("*.progress"))  # each shard's report goes when it is recorded


def _thread_settings() -> dict[str, str | None]:
    from pipelines.engine.worker import THREAD_VARIABLES

    return {name: os.environ.get(name) for name in THREAD_VARIABLES}


def test_pool_workers_share_the_cores_among_their_libraries(monkeypatch: pytest.MonkeyPatch) -> None:
    for name in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "IGL_NUM_THREADS"):
        monkeypatch.delenv(name, raising=False)
    monkeypatch.setenv("MKL_NUM_THREADS", "3")  # a user's own setting is kept
    pool = LocalExecutor(workers=2)._new_pool()
    try:
        got = pool.submit(_thread_settings).result(timeout=120)
    finally:
        pool.shutdown()
    share = str(max(1, (os.cpu_count() or 1) // 2))
    assert got == {
        "OMP_NUM_THREADS": share,
        "OPENBLAS_NUM_THREADS": share,
        "MKL_NUM_THREADS": "3",
        "IGL_NUM_THREADS": share,
    }
