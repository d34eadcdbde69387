"""The `recon-grasp` command line: parse, load the pipeline, call `pipelines`, print with rich."""

from __future__ import annotations

import json
import signal
import sys
from pathlib import Path
from typing import Annotated, NoReturn

import typer
from rich import box
from rich.markup import escape
from rich.table import Table

from pipelines.config.loader import iter_keys
from pipelines.console import RichProgress, TrainProgress, console, out
from pipelines.engine.rundir import RunDir
from pipelines.engine.status import problem_shards, run_status
from pipelines.engine.timings import time_spent, time_summary
from pipelines.errors import BadInput, StorageError
from pipelines.inspect_file import describe_file
from pipelines.jobs.generate import (
    EXIT_BAD_INPUT,
    EXIT_FAILED_SHARDS,
    EXIT_INTERRUPTED,
    EXIT_TERMINATED,
    ExecOptions,
    JobResult,
    generate,
    resume,
)
from pipelines.stages import GENERATION_STAGES

app = typer.Typer(
    help="Learned-reconstruction and grasp datasets (PointSDF, ICRA 2020) as resumable sharded jobs.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)

Workers = Annotated[
    int | None, typer.Option(help="Local worker processes (default: all cores; 0: in this process).")
]
Executor = Annotated[str, typer.Option(help="Where shards run: 'local' (process pool) or 'ray'.")]
RayAddress = Annotated[str | None, typer.Option(help="Ray cluster address (default: start a local Ray).")]
Slice = Annotated[
    str | None, typer.Option(help="Make only shards i with i % N == I, for I/N (e.g. one Slurm array task).")
]
Retries = Annotated[int, typer.Option(help="Extra attempts for a failed shard within this invocation.")]
# a depth frame's options, as reconstruct and plan --depth take them
Intrinsics = Annotated[str | None, typer.Option(help="With --depth: fx,fy,cx,cy in pixels.")]
DepthScale = Annotated[float, typer.Option(help="Metres per unit of an integer depth image.")]
ObjectIndex = Annotated[int, typer.Option(help="Which cluster above the table, largest first.")]


def _fail(message: str, code: int = EXIT_BAD_INPUT) -> NoReturn:
    console.print(f"[red]error:[/red] {escape(message)}", highlight=False, soft_wrap=True)
    raise typer.Exit(code)


def _finish(result: JobResult) -> NoReturn:
    for note in result.notes:
        console.print(f"[yellow]{escape(note)}")
    for s in result.stages:
        colour = "red" if s.failed else "green"
        console.print(
            f"[{colour}]{s.stage}[/]: {s.done} done, {s.skipped} skipped, {s.failed} failed "
            f"of {s.shards} shards; {s.samples} samples" + (f"; {s.remade} remade" if s.remade else ""),
            highlight=False,
        )
        for index, what, reason in problem_shards(result.run, s.stage, ("failed",)):
            console.print(f"  [red]failed[/] shard {index} {escape(what)}: {escape(reason)}", highlight=False)
    raise typer.Exit(result.exit_code)


class Terminated(KeyboardInterrupt):
    """SIGTERM (a scheduler's pre-emption), unwound like Ctrl-C: workers stopped, the lock released."""


def _on_sigterm(signum: int, frame: object) -> None:
    raise Terminated


def _job(fn, *args, **kwargs) -> NoReturn:  # type: ignore[no-untyped-def]
    signal.signal(signal.SIGTERM, _on_sigterm)
    try:
        result = fn(*args, **kwargs, progress=RichProgress())
    except BadInput as err:
        _fail(str(err))
    except StorageError as err:  # finished shards are kept; the job resumes once the storage is fixed
        _fail(str(err), EXIT_FAILED_SHARDS)
    except KeyboardInterrupt as stop:
        console.print("[yellow]interrupted: finished shards are kept; run the same command to resume")
        raise typer.Exit(EXIT_TERMINATED if isinstance(stop, Terminated) else EXIT_INTERRUPTED) from None
    _finish(result)


def _guarded(call, interrupted: str, bar: TrainProgress | None = None):  # type: ignore[no-untyped-def]
    """Run a training, evaluation or planning job: bad input is one line and exit 2; Ctrl-C or SIGTERM says
    what is kept (exit 130 or 143); the progress bar is closed however it ends."""
    signal.signal(signal.SIGTERM, _on_sigterm)
    try:
        return call()
    except BadInput as err:
        _fail(str(err))
    except StorageError as err:
        _fail(str(err), EXIT_FAILED_SHARDS)
    except KeyboardInterrupt as stop:
        console.print(f"[yellow]interrupted: {interrupted}")
        raise typer.Exit(EXIT_TERMINATED if isinstance(stop, Terminated) else EXIT_INTERRUPTED) from None
    finally:
        if bar:
            bar.end()


@app.command("generate")
def generate_cmd(
    pipeline: Annotated[
        str, typer.Argument(help="Pipeline TOML file, or a preset name (quickstart, paper).")
    ],
    run: Annotated[Path, typer.Option("--run", help="Run directory (created, or continued).")],
    stage: Annotated[
        str | None, typer.Option(help="Run this stage and the stages it needs (default: all, in order).")
    ] = None,
    workers: Workers = None,
    executor: Executor = "local",
    ray_address: RayAddress = None,
    shard_slice: Slice = None,
    retries: Retries = 1,
    set_: Annotated[
        list[str] | None,
        typer.Option(
            "--set", help="Override a key, section.key=value (value in TOML); see `recon-grasp keys`."
        ),
    ] = None,
) -> None:
    """Make the generation stages of a run; running the same command again resumes it."""
    opts = ExecOptions(workers, executor, ray_address, shard_slice, retries)
    _job(generate, pipeline, run, set_ or [], stage, opts)


@app.command("resume")
def resume_cmd(
    run: Annotated[Path, typer.Argument(help="Run directory.")],
    workers: Workers = None,
    executor: Executor = "local",
    ray_address: RayAddress = None,
    shard_slice: Slice = None,
    retries: Retries = 1,
) -> None:
    """Continue a run from its directory alone (its frozen pipeline.toml)."""
    _job(resume, run, ExecOptions(workers, executor, ray_address, shard_slice, retries))


@app.command("train")
def train_cmd(
    run: Annotated[
        Path,
        typer.Option(
            "--run",
            "--run-dir",
            help="Run directory with generated shards (--run-dir under torchrun, whose "
            "own parser takes --run for its --run-path).",
        ),
    ],
    pipeline: Annotated[str | None, typer.Argument(help="Pipeline file (default: the run's own).")] = None,
    model: Annotated[
        str, typer.Option(help="pointsdf, voxelcnn, grasp-{pointsdf,voxelcnn}-{scratch,fixed}, prior or all.")
    ] = "all",
    overrides: Annotated[
        list[str] | None,
        typer.Option("--set", help="Override a train.* key (TOML value): train.pointsdf.epochs=5."),
    ] = None,
) -> None:
    """Train a model (or all, in dependency order) on the run's shards; running it again resumes."""
    from pipelines.jobs.train import is_main, train  # torch and friends only for the commands that use them

    bar = TrainProgress()
    results = _guarded(
        lambda: train(pipeline, run, model, overrides, bar.epoch, bar.step),
        "the last checkpoint is kept; run the same command to resume",
        bar,
    )
    if not is_main():
        return  # rank 0 reports for all
    for name in results:
        console.print(f"[green]{name}[/]: {escape(json.dumps(results[name]))}", highlight=False)


@app.command("evaluate")
def evaluate_cmd(
    run: Annotated[Path, typer.Option("--run", "--run-dir", help="Run directory with trained models.")],
    pipeline: Annotated[str | None, typer.Argument(help="Pipeline file (default: the run's own).")] = None,
    what: Annotated[str, typer.Option(help="recon (Table I), grasp (Fig. 4) or all.")] = "all",
    set_: Annotated[
        list[str] | None, typer.Option("--set", help="Override an evaluate.* key: evaluate.resolution=256.")
    ] = None,
) -> None:
    """Evaluate the trained models on the test split and write the report (report/report.md)."""
    from pipelines.jobs.evaluate import evaluate

    bar = TrainProgress()
    report = _guarded(
        lambda: evaluate(pipeline, run, what, set_ or [], lambda i, n: bar.step("evaluate", i, n)),
        "run the same command to evaluate again",
        bar,
    )
    out.print(f"report: {report}", highlight=False, soft_wrap=True)


@app.command("run")
def run_cmd(
    pipeline: Annotated[
        str | None, typer.Argument(help="Pipeline TOML file or preset (default: quickstart).")
    ] = None,
    run: Annotated[
        Path | None, typer.Option("--run", help="Run directory (default: runs/<run.name>).")
    ] = None,
    workers: Workers = None,
    executor: Executor = "local",
    ray_address: RayAddress = None,
    retries: Retries = 1,
    set_: Annotated[
        list[str] | None, typer.Option("--set", help="Override a key, section.key=value, as for generate.")
    ] = None,
) -> None:
    """Generate, train, evaluate and try the planners end to end, ending with the report; the same command
    resumes."""
    from pipelines.jobs.run import run_all

    opts = ExecOptions(workers, executor, ray_address, None, retries)
    bar = TrainProgress()
    result = _guarded(
        lambda: run_all(pipeline, run, set_ or [], opts, RichProgress(), bar.epoch, bar.step),
        "what is finished is kept; run the same command to resume",
        bar,
    )
    if result.report is None:
        _finish(result.generation)
    if result.trials is not None and result.trials.failed:
        console.print(f"[red]trials[/]: {result.trials.failed} objects failed", highlight=False)
    out.print(f"report: {result.report}", highlight=False, soft_wrap=True)
    out.print(
        f"time spent: {time_summary(time_spent(result.generation.run.root))}", highlight=False, soft_wrap=True
    )
    raise typer.Exit(1 if result.trials is not None and result.trials.failed else 0)


@app.command("trial")
def trial_cmd(
    run: Annotated[Path, typer.Option("--run", "--run-dir", help="Run directory with trained models.")],
    pipeline: Annotated[str | None, typer.Argument(help="Pipeline file (default: the run's own).")] = None,
    workers: Workers = None,
    executor: Executor = "local",
    ray_address: RayAddress = None,
    retries: Retries = 1,
    set_: Annotated[
        list[str] | None, typer.Option("--set", help="Override a trial.* key: trial.objects=4.")
    ] = None,
) -> None:
    """Simulated grasp trials of both planners on the held-out objects (cf. Fig. 7), one resumable shard per
    object; adds the trials' section to the report."""
    from pipelines.jobs.trial import trial

    opts = ExecOptions(workers, executor, ray_address, None, retries)
    progress = RichProgress()
    result = _guarded(
        lambda: trial(pipeline, run, set_ or [], opts, progress),
        "finished objects are kept; run the same command to resume",
    )
    s = result.stage
    console.print(
        f"[{'red' if s.failed else 'green'}]trials[/]: {s.done} done, {s.skipped} skipped, {s.failed} failed "
        f"of {s.shards} objects; {s.samples} trials",
        highlight=False,
    )
    for index, what, reason in problem_shards(RunDir(run), "trials", ("failed", "skipped")):
        console.print(f"  shard {index} {escape(what)}: {escape(reason)}", highlight=False)
    if result.report is not None:
        out.print(f"report: {result.report}", highlight=False, soft_wrap=True)
    raise typer.Exit(1 if s.failed else 0)


@app.command("plan")
def plan_cmd(
    run: Annotated[Path, typer.Option("--run", help="Run directory with trained models and grasps shards.")],
    trial_object: Annotated[
        str | None, typer.Option(help="Mesh id of an object the grasps stage observed.")
    ] = None,
    cloud: Annotated[
        Path | None,
        typer.Option(help="A point cloud of the object (.ply, .pcd) in the world frame: table top z = 0."),
    ] = None,
    camera: Annotated[str, typer.Option(help="With --cloud: the placement it was seen from.")] = "high",
    depth: Annotated[
        Path | None,
        typer.Option(help="Or a depth image of the tabletop (as reconstruct takes it), with --camera-pose."),
    ] = None,
    intrinsics: Intrinsics = None,
    depth_scale: DepthScale = 0.001,
    camera_pose: Annotated[
        Path | None,
        typer.Option(help="With --depth: 4x4 camera-to-world (text), the world the robot's (table z = 0)."),
    ] = None,
    object_index: ObjectIndex = 0,
    method: Annotated[
        str, typer.Option(help="reconstruction, partial-view, heuristic, both (the learned two) or all.")
    ] = "both",
    seed: Annotated[int, typer.Option(help="Seed of the prior samples the solver starts from.")] = 0,
) -> None:
    """Plan a grasp (arm and hand joints) for an observed object, a cloud or a depth frame; saved under
    plans/."""
    from pipelines.jobs.plan import plan, plan_cloud, plan_sensor
    from pipelines.jobs.reconstruct import SensorInput

    if sum(x is not None for x in (trial_object, cloud, depth)) != 1:
        _fail("give one of --trial-object MESH_ID, --cloud FILE or --depth FILE")
    if trial_object is not None:
        job = lambda: plan(run, trial_object, method, seed)  # noqa: E731
    elif cloud is not None:
        job = lambda: plan_cloud(run, cloud, camera, method, seed)  # noqa: E731
    else:
        inp = SensorInput(depth, intrinsics, depth_scale, None, camera_pose, object_index)
        job = lambda: plan_sensor(run, inp, method, seed)  # noqa: E731
    results = _guarded(job, "nothing was saved for this plan")
    for r in results:
        truth = r.get("penetrates_true_object")  # known only for a simulated object
        touches = "" if truth is None else f", penetrates the true object: {truth}"
        said = r.get("rehearsal", "off")
        rehearsed = "" if said == "off" else f", rehearsal: {said or 'lifted'}"
        out.print(
            f"{r['method']}: accepted {r['accepted']}, h {r['probability']:.3f}, cost {r['cost']:.3f}, "
            f"{r['seeds_tried']} seeds{rehearsed}, {r['seconds']:.1f} s, clear of the table by "
            f"{r['min_table_distance_m'] * 1000:.1f} mm{touches} -> {r['file']}",
            highlight=False,
            soft_wrap=True,
        )


@app.command("frame")
def frame_cmd(
    run: Annotated[Path, typer.Option("--run", help="Run directory (its meshes and camera model).")],
    mesh_id: Annotated[str, typer.Option("--object", help="Mesh id of the object, e.g. builtin/named/mug.")],
    png_out: Annotated[Path, typer.Option("-o", "--out", help="The depth image to write (16-bit .png, mm).")],
    camera: Annotated[str, typer.Option(help="The camera placement: high or low.")] = "high",
    yaw: Annotated[float, typer.Option(help="The object's turn about the vertical (radians).")] = 0.0,
    seed: Annotated[int, typer.Option(help="Seed of the depth noise.")] = 0,
) -> None:
    """A depth frame of one of the run's objects resting on the table, by the run's camera model and noise,
    with its camera pose beside it (FILE.pose.txt): to try reconstruct and plan --depth without a sensor."""
    from pipelines.jobs.frame import sample_frame

    r = _guarded(lambda: sample_frame(run, mesh_id, png_out, camera, yaw, seed), "nothing was written")
    out.print(escape(f"{r['pixels']} depth pixels -> {r['png']}; camera pose -> {r['pose']}; "
                     f"--intrinsics {r['intrinsics']}"), highlight=False, soft_wrap=True)  # fmt: skip


@app.command("reconstruct")
def reconstruct_cmd(
    run: Annotated[Path, typer.Option("--run", help="Run directory with a trained PointSDF.")],
    mesh_out: Annotated[Path, typer.Option("-o", "--out", help="The mesh to write (.ply, metres).")],
    depth: Annotated[
        Path | None,
        typer.Option(help="Depth image: 16-bit .png (times --depth-scale), or float .npy/.tiff in m."),
    ] = None,
    intrinsics: Intrinsics = None,
    depth_scale: DepthScale = 0.001,
    cloud: Annotated[Path | None, typer.Option(help="Or a cloud (.ply, .pcd, .npy) of the scene.")] = None,
    camera_pose: Annotated[
        Path | None,
        typer.Option(help="4x4 camera-to-world (text); the output's frame. Default: the camera's."),
    ] = None,
    object_index: ObjectIndex = 0,
    resolution: Annotated[int, typer.Option(help="MISE's final grid resolution.")] = 128,
    sdf: Annotated[Path | None, typer.Option(help="Also write the SDF grid and its bounds (.npz).")] = None,
) -> None:
    """Reconstruct the object on the table in a depth frame or cloud with the run's PointSDF: the table plane
    removed, the object the largest cluster above it; the mesh in metres in the input's frame."""
    from pipelines.jobs.reconstruct import SensorInput, reconstruct

    inp = SensorInput(depth, intrinsics, depth_scale, cloud, camera_pose, object_index)
    r = _guarded(lambda: reconstruct(run, inp, mesh_out, resolution, sdf), "nothing was written")
    out_text = f"{r['object_points']} object points (clusters above the table: {r['clusters']}); "
    out_text += f"{r['faces']} faces -> {r['mesh']}" + (f", SDF grid -> {r['sdf']}" if r["sdf"] else "")
    out.print(escape(out_text), highlight=False, soft_wrap=True)


YCB_DIR = Path("data/ycb")  # where paper.toml's ycb source looks


@app.command("fetch")
def fetch_cmd(
    dataset: Annotated[str, typer.Argument(help="ycb (the Grasp Database is not publicly hosted).")],
    objects: Annotated[
        str | None, typer.Option(help="Comma-separated object names (default: every one the archive lists).")
    ] = None,
    to: Annotated[Path, typer.Option(help="Folder to unpack into (the dir source's path).")] = YCB_DIR,
    base_url: Annotated[str | None, typer.Option(help="The archive's base URL (default: the YCB host).")] = (
        None
    ),
    registry: Annotated[
        Path | None, typer.Option(help="Known sha256 per archive: 'archive sha256' lines, checked first.")
    ] = None,
) -> None:
    """Download a public data set's meshes (YCB's google_16k archives) into the layout the dir source reads:
    cached, checked by sha256, resumed where a cut-off download stopped (docs/datasets.md)."""
    from pipelines.jobs.fetch import fetch
    from recongen.meshes.fetch import FetchError

    names = [n.strip() for n in objects.split(",") if n.strip()] if objects else None

    def say(name: str, i: int, n: int) -> None:
        out.print(escape(f"[{i + 1}/{n}] {name}"), highlight=False)

    try:
        got = _guarded(
            lambda: fetch(dataset, to, names, base_url, registry, say), "fetched archives are kept"
        )
    except FetchError as err:
        _fail(str(err), EXIT_FAILED_SHARDS)
    new = sum(f.unpacked for f in got)  # type: ignore[attr-defined]
    out.print(escape(f"{len(got)} objects in {to} ({new} unpacked now)"), highlight=False)


@app.command("status")
def status_cmd(
    run: Annotated[Path, typer.Argument(help="Run directory.")],
    as_json: Annotated[
        bool,
        typer.Option("--json", help="Print machine-readable counts and seconds spent per part on stdout."),
    ] = False,
    verify: Annotated[
        bool, typer.Option("--verify", help="Also check every done shard's checksum (reads them all).")
    ] = False,
) -> None:
    """Shards done, failed, skipped and pending per stage, with samples and rate, and the time spent on each
    part of the run; --verify also finds damaged shards (exit 1 when there are any)."""
    rd = RunDir(run)
    if not rd.exists():
        _fail(f"{run} is not a recon-grasp run (no pipeline.toml)")
    stages = run_status(rd, [*GENERATION_STAGES, "trials"], verify)  # trials once `trial` planned them
    damaged = sum(len(st.damaged) for st in stages.values())
    if as_json:
        counts = {k: v.counts() for k, v in stages.items()}
        print(json.dumps({"stages": counts, "seconds_spent": time_spent(rd.root)}, indent=1))
        raise typer.Exit(1 if verify and damaged else 0)
    table = Table(
        title=f"run {run}",
        box=box.SIMPLE_HEAD,
        pad_edge=False,
        collapse_padding=True,
        caption="rate: samples per second",
    )
    columns = [
        "stage", "shards", "done", "failed", "damaged", "skipped", "pending", "samples", "time", "rate"
    ]  # fmt: skip
    for col in columns:
        table.add_column(col, justify="left" if col == "stage" else "right")
    for name in [*GENERATION_STAGES, *(["trials"] if "trials" in stages else [])]:
        st = stages.get(name)
        if st is None:
            table.add_row(name, "[dim]not planned", *[""] * (len(columns) - 2))
            continue
        table.add_row(
            name,
            str(st.shards),
            f"[green]{st.done}",
            f"[red]{st.failed}" if st.failed else "0",
            f"[red]{len(st.damaged)}" if st.damaged else "0",
            str(st.skipped),
            str(st.pending),
            str(st.samples),
            f"{st.elapsed:.1f} s",
            f"{st.rate:.1f}",
        )
    out.print(table)
    if spent := time_summary(time_spent(rd.root)):  # the stages' time column spans their records alone
        out.print(f"time spent: {spent}", highlight=False, soft_wrap=True)
    for name in stages:
        for index, what, reason in problem_shards(rd, name, ("skipped", "failed")):
            out.print(
                f"  {name} shard {index} {escape(what)}: {escape(reason)}", highlight=False, soft_wrap=True
            )
    for name, st in stages.items():
        for index, why in st.damaged:
            out.print(f"  [red]damaged[/] {name} shard {index}: {escape(why)}; `recon-grasp resume` makes it "
                      "again", highlight=False, soft_wrap=True)  # fmt: skip
    if verify:
        out.print(f"verified: {damaged} damaged shard{'s' * (damaged != 1)}", highlight=False)
        raise typer.Exit(1 if damaged else 0)


@app.command("inspect")
def inspect_cmd(file: Annotated[Path, typer.Argument(help="An .h5 shard or .mcap log.")]) -> None:
    """Summarise a shard (schema version, attributes, datasets) or a log (topics and message counts)."""
    try:
        info = describe_file(file)
    except BadInput as err:
        _fail(str(err))
    out.print(f"[bold]{escape(str(file))}[/] ({info['kind']})")
    if info["kind"] == "hdf5 shard":
        out.print(f"rows: {info['rows']}")
        for key, value in info["attrs"].items():
            out.print(f"  @{key} = {escape(str(value))}", highlight=False)
        table = Table("dataset", "shape", "dtype", "compression")
        table.columns[0].no_wrap = True
        for name, d in info["datasets"].items():
            table.add_row(name, str(tuple(d["shape"])), d["dtype"], d["compression"])
    else:
        out.print(f"messages: {info['messages']}")
        table = Table("topic", "schema", "messages")
        for topic, t in info["topics"].items():
            table.add_row(topic, t["schema"], str(t["messages"]))
    out.print(table)


@app.command("keys")
def keys_cmd(
    section: Annotated[str | None, typer.Argument(help="Only keys under this section.")] = None,
) -> None:
    """Every pipeline key with its type, default and meaning (what --set and the TOML files take)."""
    table = Table("key", "type", "default", "meaning")
    table.columns[0].no_wrap = True
    for key, type_name, default, doc in iter_keys():
        if section is None or key.startswith(section + "."):
            table.add_row(key, type_name, json.dumps(default), doc)
    out.print(table)


def main() -> None:
    app()


if __name__ == "__main__":
    sys.exit(main())
