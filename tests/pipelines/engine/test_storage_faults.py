"""Storage faults (a full disk, a folder the job may not write) end a job in one line and lose nothing: the
k-th write of a stage fails, the job exits 1 with no traceback and no temporary file left, and once the fault
is gone a rerun makes the same bytes as a run that never met it."""

from __future__ import annotations

import errno
import hashlib
import json
import os
import re
import shutil
import subprocess
from pathlib import Path

import pytest
import torch
import trimesh
from typer.testing import CliRunner, Result

from cli import app
from tests.conftest import copy_run, recon_grasp, write_mesh
from tests.faults import FaultInjector

STAGE_LINE = re.compile(r"^\S+ shard \d+ (failed|not recorded): ")
BAR_LINE = re.compile(r"^\S+\s+[━╸╺ ]+\s*\d+/\d+ shards")


def tiny_views(folder: Path) -> list[str]:
    """Three boxes and the `--set` arguments of a meshes + views run small enough to make in a second."""
    for i in range(3):
        write_mesh(folder / f"box{i}.obj", trimesh.creation.box((0.04 + 0.01 * i, 0.05, 0.07)))
    sets = [f'meshes.sources=[{{kind="dir", path="{folder}"}}]', "views.views_per_mesh=2",
            "views.points_per_cloud=64", "views.sdf_points=100", "views.winding_grid=16",
            "views.log_every=1"]  # fmt: skip
    return [a for s in sets for a in ("--set", s)]


def generate_in_process(run: Path, sets: list[str]) -> Result:
    """`recon-grasp generate --stage views --workers 0`: the shards are made in this process, where the
    injector sees every write."""
    argv = ["generate", "quickstart", "--run", str(run), "--stage", "views", "--workers", "0", *sets]
    return CliRunner().invoke(app, argv)


def shard_digests(run: Path) -> dict[str, str]:
    """sha256 of every shard file of the run, by its path within the run."""
    return {
        str(p.relative_to(run)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(run.glob("*/shard-*.h5"))
    }


def leftovers(run: Path) -> list[str]:
    return [str(p) for p in run.rglob("*.partial*")]


def assert_one_line_per_failed_shard(stderr: str) -> None:
    """Output: progress bars, one line per failed shard, and last the summary naming the cause and folder."""
    assert "Traceback" not in stderr, stderr
    lines = [ln for ln in stderr.splitlines() if ln.strip() and not BAR_LINE.match(ln)]
    *shards, summary = lines
    assert summary.startswith("error: ") and " under " in summary, stderr
    assert all(STAGE_LINE.match(ln) for ln in shards), stderr
    failed = re.search(r": (\d+) shards? failed", summary)
    assert len(shards) == (int(failed.group(1)) if failed else 0), stderr


@pytest.fixture(scope="module")
def clean_views(tmp_path_factory: pytest.TempPathFactory) -> tuple[list[str], Path, int]:
    """The tiny run made once without faults: its `--set` arguments, its directory and its write count."""
    root = tmp_path_factory.mktemp("faults")
    sets = tiny_views(root / "objs")
    injector = FaultInjector.installed()
    injector.arm(root / "clean")
    result = generate_in_process(root / "clean", sets)
    writes = injector.disarm()
    assert result.exit_code == 0, result.stderr
    return sets, root / "clean", writes


@pytest.mark.parametrize("code", [errno.ENOSPC, errno.EACCES], ids=["ENOSPC", "EACCES"])
def test_a_storage_fault_at_any_write_ends_cleanly_and_a_rerun_matches(
    code: int, clean_views: tuple[list[str], Path, int], tmp_path: Path
) -> None:
    sets, clean, writes = clean_views
    assert writes >= 40  # lock, config, plans, shard files, logs and records of two stages
    injector = FaultInjector.installed()
    positions = sorted({1, 2, writes, *range(3, writes, max(1, writes // 12))})  # first, last and between
    assert len(positions) >= 12
    expected = shard_digests(clean)
    for at in positions:
        run = tmp_path / f"fault-at-{at}"
        injector.arm(run, at, code)
        faulty = generate_in_process(run, sets)
        injector.disarm()
        assert injector.fired, f"write {at} of {writes} was never reached"
        assert faulty.exit_code == 1, (at, injector.fired, faulty.stderr)
        assert os.strerror(code).lower() in faulty.stderr.lower(), faulty.stderr
        assert_one_line_per_failed_shard(faulty.stderr)
        assert not leftovers(run), (at, injector.fired)
        again = generate_in_process(run, sets)
        assert again.exit_code == 0, (at, injector.fired, again.stderr)
        assert shard_digests(run) == expected, (at, injector.fired)


def test_status_verify_flags_a_truncated_and_an_altered_shard(
    clean_views: tuple[list[str], Path, int], tmp_path: Path
) -> None:
    run = shutil.copytree(clean_views[1], tmp_path / "run")
    truncated, altered = run / "views" / "shard-00000.h5", run / "views" / "shard-00002.h5"
    truncated.write_bytes(truncated.read_bytes()[:1000])
    data = bytearray(altered.read_bytes())
    data[len(data) // 2] ^= 0x01
    altered.write_bytes(bytes(data))
    runner = CliRunner()
    plain = runner.invoke(app, ["status", str(run)])
    assert plain.exit_code == 0 and "damaged views shard 0" in plain.stdout  # a size check costs a stat
    assert "shard 2" not in plain.stdout  # only a checksum tells; plain status stays fast
    verified = runner.invoke(app, ["status", str(run), "--verify"])
    assert verified.exit_code == 1
    assert "damaged views shard 0" in verified.stdout and "damaged views shard 2" in verified.stdout
    assert "verified: 2 damaged shards" in verified.stdout
    assert runner.invoke(app, ["status", str(clean_views[1]), "--verify"]).exit_code == 0


@pytest.mark.skipif(os.geteuid() != 0 or not shutil.which("mount"), reason="mounting a tmpfs needs root")
def test_a_real_full_disk_with_worker_processes(
    clean_views: tuple[list[str], Path, int], tmp_path: Path
) -> None:
    """A stage on a 400 KiB tmpfs, two worker processes: the disk fills mid-stage."""
    disk = tmp_path / "disk"
    disk.mkdir()
    if subprocess.run(["mount", "-t", "tmpfs", "-o", "size=400k", "tmpfs", str(disk)]).returncode != 0:
        pytest.skip("this machine does not let us mount a tmpfs")
    try:
        sets, clean, _ = clean_views
        argv = ["generate", "quickstart", "--run", str(disk / "run"), "--stage", "views", "--workers", "2"]
        full = recon_grasp(*argv, *sets)
        assert full.returncode == 1, full.stderr
        assert "no space left on device under" in full.stderr
        assert_one_line_per_failed_shard(full.stderr)
        assert not leftovers(disk / "run")
        subprocess.run(["mount", "-o", "remount,size=16m", str(disk)], check=True)  # space freed
        again = recon_grasp(*argv, *sets)
        assert again.returncode == 0, again.stderr
        assert shard_digests(disk / "run") == shard_digests(clean)
    finally:
        subprocess.run(["umount", "-l", str(disk)])


def test_training_on_a_full_disk_keeps_its_last_checkpoint_and_resumes(
    tiny_run: Path, tmp_path: Path
) -> None:
    """Every write of a training epoch (metrics, best.pt, last.pt) fails in turn: one line, exit 1, last.pt
    still the previous epoch's, metrics.jsonl whole; the rerun trains that epoch and its line, once."""
    base = copy_run(tiny_run, tmp_path / "base")
    one = ["--set", "train.voxelcnn.epochs=1", "--set", "train.voxelcnn.batch_size=4"]
    runner, injector = CliRunner(), FaultInjector.installed()
    assert runner.invoke(app, ["train", "--run", str(base), "--model", "voxelcnn", *one]).exit_code == 0
    two = ["train", "--run", "RUN", "--model", "voxelcnn", "--set", "train.voxelcnn.epochs=2",
           "--set", "train.voxelcnn.batch_size=4"]  # fmt: skip
    counted = shutil.copytree(base, tmp_path / "counted")
    injector.arm(counted / "models")
    assert runner.invoke(app, [str(counted) if a == "RUN" else a for a in two]).exit_code == 0
    writes = injector.disarm()
    assert writes >= 3  # the epoch's metrics line, best.pt or not, last.pt
    for at in range(1, writes + 1):
        run = shutil.copytree(base, tmp_path / f"fault-at-{at}")
        before = (run / "models" / "voxelcnn" / "last.pt").read_bytes()
        injector.arm(run / "models", at, errno.ENOSPC)
        faulty = runner.invoke(app, [str(run) if a == "RUN" else a for a in two])
        injector.disarm()
        assert faulty.exit_code == 1, (at, injector.fired, faulty.stderr)
        errors = [ln for ln in faulty.stderr.splitlines() if ln.startswith("error:")]
        assert errors == [ln for ln in faulty.stderr.splitlines() if "rror" in ln], faulty.stderr
        assert len(errors) == 1 and "no space left on device under" in errors[0], faulty.stderr
        assert "Traceback" not in faulty.stderr
        model = run / "models" / "voxelcnn"
        assert not leftovers(run)
        epochs = [json.loads(x)["epoch"] for x in (model / "metrics.jsonl").read_text().splitlines()]
        if injector.fired and injector.fired[1].startswith(str(model / "last.pt")):
            assert (model / "last.pt").read_bytes() == before  # the last good checkpoint, intact
        assert torch.load(model / "last.pt", weights_only=False)["epoch"] in (0, 1)
        assert epochs in ([0], [0, 1])
        again = runner.invoke(app, [str(run) if a == "RUN" else a for a in two])
        assert again.exit_code == 0, again.stderr
        epochs = [json.loads(x)["epoch"] for x in (model / "metrics.jsonl").read_text().splitlines()]
        assert epochs == [0, 1]  # each epoch's line once, however the first attempt ended
