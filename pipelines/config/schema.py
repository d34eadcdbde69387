"""The typed pipeline config: one dataclass per TOML section, attribute docstrings as help text.

A pipeline file is read, `--set` overrides are applied to the raw tables, and the result is checked
against these dataclasses: an unknown key names the nearest valid one, a wrong type names the key, the
expected type and the value. Stages not built yet have their section here as typed defaults only.
"""

from __future__ import annotations

import ast
import dataclasses
import difflib
import hashlib
import inspect
import itertools
import json
import math
import textwrap
import tomllib
import types
import typing
from dataclasses import dataclass, field
from functools import cache, partial
from pathlib import Path
from typing import Any, Literal, get_args, get_origin

import tomli_w

from pipelines.errors import BadInput
from recongen.grasps.settings import PhysicsSettings, PlannerSettings
from recongen.sensors.kinect_noise import KinectNoise
from recongen.volume import Volume


class ConfigError(BadInput):
    """A pipeline file, key or value that cannot be used; the message is one line for the user."""


@dataclass
class RunConfig:
    name: str = "quickstart"
    """Name of the run, shown in status and reports."""
    seed: int = 0
    """Pipeline seed: each shard's seed is derived from it, the stage name and the shard index."""


@dataclass
class MeshSource:
    kind: Literal["builtin", "dir"] = "builtin"
    """'builtin' for pybullet_data's meshes, 'dir' for a folder of mesh files (YCB, Grasp Database, any)."""
    path: str = ""
    """dir: the folder to search recursively; builtin: '' for all, 'random_urdfs' or 'named'."""
    limit: int = 0
    """Use at most this many meshes of the source, the first by id (0 = all)."""
    split: Literal["auto", "train", "val", "test"] = "auto"
    """'auto': each mesh by a hash of its id; train/val/test pins the whole source (the paper pins YCB)."""
    name: str = ""
    """Prefix of the source's mesh ids; default 'builtin', or the folder's name for dir sources."""
    unit_scale: float = 1.0
    """Metres per file unit for dir sources (YCB and the Grasp Database are in metres)."""


@dataclass
class SplitFractions:
    train: float = 0.8
    """Fraction of 'auto' meshes in the training split."""
    val: float = 0.1
    """Fraction of 'auto' meshes in the validation split."""
    test: float = 0.1
    """Fraction of 'auto' meshes in the test split."""


@dataclass
class MeshesConfig:
    sources: list[MeshSource] = field(default_factory=lambda: [MeshSource()])
    """Mesh sources, a list of tables {kind, path, limit, split, name, unit_scale}."""
    split: SplitFractions = field(default_factory=SplitFractions)
    """Object-level train/val/test fractions; a mesh's split depends only on its id."""
    max_faces: int = 200_000
    """Meshes with more faces than this (after repair) are skipped."""
    surface_samples: int = 2048
    """Surface points per mesh written to its MCAP log, to view the catalog in Foxglove."""


@dataclass
class ViewsConfig:
    views_per_mesh: int = 200
    """Views per mesh at uniformly random orientations (the paper: 200)."""
    points_per_cloud: int = 1000
    """Points per back-projected cloud (the paper: 1000)."""
    sdf_points: int = 3072
    """Labelled SDF query points per view (the authors: 3072, 2/3 near the surface)."""
    noise: Literal["kinect_v1", "gaussian", "none"] = "kinect_v1"
    """Depth noise model: Kinect v1 disparity model, i.i.d. 1 mm Gaussian, or none."""
    camera: Literal["kinect_v1", "kinect_v2", "ideal"] = "kinect_v1"
    """Camera preset for intrinsics and resolution."""
    distance: float = 1.5
    """Camera to object distance in metres (the authors: 1.5 m)."""
    train_distance: list[float] = field(default_factory=list)
    """[near, far]: each view of a training-split mesh is taken from a distance drawn uniformly in this range,
    so training also sees the sparse, noisy clouds of small or far objects; validation and test views stay
    at `distance`. [] (the authors): every view at `distance`."""
    cloud_sampling: Literal["random", "farthest"] = "random"
    """How a view's pixels are drawn down to points_per_cloud (with replacement only when there are fewer)."""
    min_cloud_points: int = 64
    """Views with fewer valid pixels are kept but marked valid = false (training skips them)."""
    sdf_near_fractions: list[float] = field(default_factory=lambda: [1 / 3, 1 / 3])
    """Fractions of SDF points near the surface, one per variance below; the rest are uniform."""
    sdf_near_variances: list[float] = field(default_factory=lambda: [0.0025, 0.00025])
    """Variances of the Gaussian offsets of the near-surface SDF points (object-frame units)."""
    volume_center: list[float] = field(default_factory=lambda: list(Volume.center))
    """Centre of the reconstruction volume (object frame): the cube where the uniform SDF points lie and
    PointSDF is later meshed, sliced and collision-checked. 0.25 behind the cloud's centre by default, where
    the unseen side is (`recongen/volume.py`)."""
    volume_half: float = Volume.half
    """Half-side of the reconstruction volume (the authors sample +-0.6 around a mesh scaled to 1/1.03; here
    the cloud, not the mesh, is scaled, so the cube is larger)."""
    winding_grid: int = 64
    """Lattice size of the per-mesh winding-number grid that the 32^3 occupancy is interpolated from."""
    log_every: int = 20
    """Every k-th view's depth image, cloud and camera pose go to the shard's MCAP log."""
    kinect: KinectNoise = field(default_factory=KinectNoise)
    """Parameters of the kinect_v1 noise model."""


@dataclass
class GraspsConfig:
    grasps_per_mesh: int = 20
    """Grasp attempts per mesh by the heuristic planner."""
    mode: Literal["floating", "arm"] = "floating"
    """The hand on a floating constraint, or on the KUKA iiwa's flange reached by IK."""
    placements: list[str] = field(default_factory=lambda: ["high", "low"])
    """Camera placements the attempts cycle through ('high', 'low')."""
    orientations_per_mesh: int = 2
    """Resting yaws of the object per mesh; the attempts cycle through them."""
    max_size: float = 0.3
    """Meshes longer than this (m) are skipped: the Allegro cannot span them."""
    physics: PhysicsSettings = field(default_factory=PhysicsSettings)
    """Simulation and execution settings."""
    planner: PlannerSettings = field(default_factory=PlannerSettings)
    """The heuristic planner's standoffs and noise."""


@dataclass
class ModelTrainConfig:
    epochs: int = 100
    """Training epochs."""
    batch_size: int = 16
    """Clouds per optimisation step."""
    lr: float = 1e-5
    """Adam learning rate."""
    lr_schedule: Literal["paper", "cosine"] = "paper"
    """'paper': constant for PointSDF and VoxelCNN, / 10 at epochs 30 and 60 for the grasp nets; 'cosine': a
    half cosine from lr to 0 over `epochs`."""
    ema: float = 0.0
    """Decay per step of an exponential moving average of the weights; > 0: that average is what each epoch
    validates and checkpoints (0: the last weights, as the authors)."""


@dataclass
class TrainConfig:
    pointsdf: ModelTrainConfig = field(default_factory=partial(ModelTrainConfig, 100, 16, 1e-5))
    """PointSDF (PointConv encoder + SDF decoder)."""
    voxelcnn: ModelTrainConfig = field(default_factory=partial(ModelTrainConfig, 100, 16, 1e-4))
    """VoxelCNN baseline."""
    grasp_pointsdf_scratch: ModelTrainConfig = field(default_factory=partial(ModelTrainConfig, 90, 128, 1e-3))
    """Grasp classifier, PointConv encoder trained from scratch."""
    grasp_pointsdf_fixed: ModelTrainConfig = field(default_factory=partial(ModelTrainConfig, 90, 128, 1e-3))
    """Grasp classifier on the frozen PointSDF encoder."""
    grasp_voxelcnn_scratch: ModelTrainConfig = field(default_factory=partial(ModelTrainConfig, 90, 128, 1e-3))
    """Grasp classifier, voxel encoder trained from scratch."""
    grasp_voxelcnn_fixed: ModelTrainConfig = field(default_factory=partial(ModelTrainConfig, 90, 128, 1e-3))
    """Grasp classifier on the frozen VoxelCNN encoder."""
    sdf_points_per_view: int = 256
    """SDF labels drawn at random from each view every epoch (the authors: 64-256)."""
    encoder_head: Literal["flatten", "max"] = "flatten"
    """How the PointConv encoder (PointSDF's and the PointSDF grasp nets') pools its last 36 centroids:
    'flatten' concatenates them (the authors'), 'max' takes their maximum, which learnt faster from the
    quickstart's few hundred clouds (`recontrain/pointconv.py`)."""
    query_dropout: float = 0.2
    """Dropout in PointSDF's query branch (the authors: 0.2)."""
    local_neighbours: int = 0
    """PointSDF's query branch also sees this many distinct cloud points nearest each query, and as many
    nearest its line of sight (0: the authors', only the embedding; `recontrain/pointsdf.py`)."""
    select_by: Literal["val_loss", "val_iou"] = "val_loss"
    """PointSDF's best.pt: the epoch of the lowest validation loss (the authors), or of the highest IoU of
    the SDF's sign on `val_iou_views` views of each validation object (`recontrain/selection.py`), which on
    thin objects can part ways with the loss."""
    sdf_clamp: float = 0.0
    """> 0: PointSDF trains on DeepSDF's clamped L1 loss with this clamp (object-frame units; DeepSDF: 0.1)
    rather than the authors' MSE; a prediction beyond it on the wrong side still counts
    (`recontrain.training.losses.loss_of`)."""
    val_iou_views: int = 2
    """Views of each validation object that `select_by = "val_iou"` scores after every epoch (the first
    valid ones): 10,000 network queries each."""
    bn_recalibration_batches: int = 16
    """After each epoch, batch-norm statistics are re-estimated over this many training batches with the
    epoch's final weights (0: keep the running averages, as the authors do)."""
    loader_workers: int = 0
    """DataLoader worker processes (each opens its own HDF5 handles)."""
    device: str = "auto"
    """'auto' (CUDA when present), 'cpu' or 'cuda[:N]'. Under torchrun each rank takes its LOCAL_RANK GPU."""
    amp: bool = True
    """bfloat16 mixed precision where the device has native bfloat16: CUDA, or a CPU with AVX512-BF16 or AMX
    (PointConv steps 1.4-1.7x faster on such a CPU); ignored elsewhere."""


@dataclass
class EvaluateConfig:
    resolution: int = 128
    """Final MISE grid resolution for mesh extraction, 32 times a power of two (the paper: 512)."""
    views_per_object: int = 4
    """Test views reconstructed per held-out object (the first valid ones)."""
    gallery_objects: int = 4
    """Test objects shown in the report's gallery and SDF slices."""


@dataclass
class TrialConfig:
    objects: int = 0
    """Held-out (test-split) objects to try, taken in turn from each collection; 0: every one."""
    orientations: int = 3
    """Resting yaws per object (the paper: 3); each is seen by every camera placement."""
    placements: list[str] = field(default_factory=lambda: ["high", "low"])
    """Camera placements ('high', 'low')."""
    methods: list[str] = field(default_factory=lambda: ["reconstruction", "partial-view"])
    """Planners: 'reconstruction' (learned SDF, Fixed net) and 'partial-view' (the cloud, Scratch net)."""
    max_seeds: int = 5
    """Prior seeds per plan before the best unaccepted solution is taken."""
    path_steps: int = 32
    """Configurations checked along the straight joint-space path from the parked arm to the plan."""


@dataclass
class PipelineConfig:
    run: RunConfig = field(default_factory=RunConfig)
    """Run identity and seed."""
    meshes: MeshesConfig = field(default_factory=MeshesConfig)
    """The meshes stage: sources, repair limits and the object-level split."""
    views: ViewsConfig = field(default_factory=ViewsConfig)
    """The views stage: rendered, noised clouds and SDF labels."""
    grasps: GraspsConfig = field(default_factory=GraspsConfig)
    """The grasps stage: heuristic Allegro grasps in pybullet."""
    train: TrainConfig = field(default_factory=TrainConfig)
    """Training of each model."""
    evaluate: EvaluateConfig = field(default_factory=EvaluateConfig)
    """Reconstruction and grasp evaluation."""
    trial: TrialConfig = field(default_factory=TrialConfig)
    """Simulated grasp trials of the two planners on held-out objects."""


# ---------------------------------------------------------------- docs


@cache
def field_docs(cls: type) -> dict[str, str]:
    """The attribute docstrings of a dataclass (the string literal under each field)."""
    tree = ast.parse(textwrap.dedent(inspect.getsource(cls)))
    body = tree.body[0].body  # type: ignore[attr-defined]
    docs: dict[str, str] = {}
    for node, nxt in itertools.pairwise(body):
        is_field = isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name)
        if is_field and isinstance(nxt, ast.Expr) and isinstance(nxt.value, ast.Constant):
            docs[node.target.id] = str(nxt.value.value).strip()
    return docs


def _hints(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls)


def type_name(tp: Any) -> str:
    origin = get_origin(tp)
    if origin is Literal:
        return " | ".join(repr(a) for a in get_args(tp))
    if origin is list:
        return f"list of {type_name(get_args(tp)[0])}"
    if dataclasses.is_dataclass(tp):
        return "table"
    return getattr(tp, "__name__", str(tp))


def iter_keys(cls: type = PipelineConfig, prefix: str = "") -> list[tuple[str, str, Any, str]]:
    """Every leaf key as (dotted key, type name, default, doc), for `recon-grasp keys` and suggestions."""
    rows = []
    defaults = cls()
    docs = field_docs(cls)
    for f in dataclasses.fields(cls):
        tp = _hints(cls)[f.name]
        key = f"{prefix}{f.name}"
        value = getattr(defaults, f.name)
        if dataclasses.is_dataclass(tp):
            rows += iter_keys(tp, key + ".")
        else:
            shown = (
                [dataclasses.asdict(v) if dataclasses.is_dataclass(v) else v for v in value]
                if get_origin(tp) is list
                else value
            )
            rows.append((key, type_name(tp), shown, docs.get(f.name, "")))
    return rows


# ---------------------------------------------------------------- building


def _nearest(prefix: str, key: str, valid: list[str]) -> str:
    match = difflib.get_close_matches(key, valid, n=1, cutoff=0.5)
    if match:
        return f"; did you mean '{prefix}{match[0]}'?"
    return f"; valid keys under '{prefix or '(top level)'}': {', '.join(valid)}"


def _coerce(value: Any, tp: Any, key: str, default: Any = None) -> Any:
    origin = get_origin(tp)
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, dict):
            raise ConfigError(f"{key}: expected a table, got {value!r}")
        return build(tp, value, key + ".", default)
    if origin is Literal:
        if value not in get_args(tp):
            raise ConfigError(f"{key}: expected one of {type_name(tp)}, got {value!r}")
        return value
    if origin is list:
        if not isinstance(value, list):
            raise ConfigError(f"{key}: expected {type_name(tp)}, got {value!r} ({type(value).__name__})")
        (item,) = get_args(tp)
        return [_coerce(v, item, f"{key}[{i}]") for i, v in enumerate(value)]
    if origin in (types.UnionType, typing.Union):
        raise TypeError(f"unions are not supported in config fields ({key})")
    ok = {
        bool: isinstance(value, bool),
        int: isinstance(value, int) and not isinstance(value, bool),
        float: isinstance(value, int | float) and not isinstance(value, bool),
        str: isinstance(value, str),
    }[tp]
    if not ok:
        raise ConfigError(f"{key}: expected {type_name(tp)}, got {value!r} ({type(value).__name__})")
    if tp is float and not math.isfinite(value):
        raise ConfigError(f"{key}: expected a finite float, got {value!r}")
    return float(value) if tp is float else value


def build(cls: type, raw: dict[str, Any], prefix: str = "", base: Any = None) -> Any:
    """Build dataclass `cls` from a raw TOML table over `base` (default: cls()), rejecting unknown keys and
    wrong types. A partial table keeps the rest of its section's defaults (train.voxelcnn = {epochs = 3}
    keeps VoxelCNN's own learning rate)."""
    hints = _hints(cls)
    names = [f.name for f in dataclasses.fields(cls)]
    for key in raw:
        if key not in hints:
            raise ConfigError(f"unknown key '{prefix}{key}'{_nearest(prefix, key, names)}")
    base = base if base is not None else cls()
    values = {n: getattr(base, n) for n in names}
    values.update({k: _coerce(v, hints[k], prefix + k, values[k]) for k, v in raw.items()})
    return cls(**values)


def volume_of(cfg: PipelineConfig) -> Volume:
    """The run's reconstruction volume, from its views settings."""
    return Volume(tuple(cfg.views.volume_center), cfg.views.volume_half)  # type: ignore[arg-type]


def _check_positive(cfg: PipelineConfig) -> None:
    """Counts and sizes that must be positive, checked first: other checks are stated in terms of them."""
    if (bn := cfg.train.bn_recalibration_batches) < 0:
        raise ConfigError(f"train.bn_recalibration_batches: must be >= 0 (0: off), got {bn}")
    t = cfg.trial
    positive = {
        "trial.orientations": t.orientations,
        "trial.max_seeds": t.max_seeds,
        "trial.path_steps": t.path_steps,
        "train.sdf_points_per_view": cfg.train.sdf_points_per_view,
        "grasps.orientations_per_mesh": cfg.grasps.orientations_per_mesh,
        "grasps.max_size": cfg.grasps.max_size,
        "views.distance": cfg.views.distance,
        "views.log_every": cfg.views.log_every,
        "meshes.max_faces": cfg.meshes.max_faces,
        "views.views_per_mesh": cfg.views.views_per_mesh,
        "views.points_per_cloud": cfg.views.points_per_cloud,
        "views.sdf_points": cfg.views.sdf_points,
        "grasps.grasps_per_mesh": cfg.grasps.grasps_per_mesh,
        "evaluate.views_per_object": cfg.evaluate.views_per_object,
        "evaluate.gallery_objects": cfg.evaluate.gallery_objects,
    }
    r = cfg.evaluate.resolution
    if r < 32 or r % 32 or (r // 32) & (r // 32 - 1):
        raise ConfigError(f"evaluate.resolution: MISE starts at 32^3 and doubles: 32, 64, 128, ..., got {r}")
    for name in (f.name for f in dataclasses.fields(TrainConfig)):
        model = getattr(cfg.train, name)
        if not isinstance(model, ModelTrainConfig):
            continue
        positive.update({f"train.{name}.epochs": model.epochs, f"train.{name}.batch_size": model.batch_size})
        positive[f"train.{name}.lr"] = model.lr
        if not 0 <= model.ema < 1:
            raise ConfigError(f"train.{name}.ema: must be in [0, 1), got {model.ema}")
    for key, value in positive.items():
        if value <= 0:
            raise ConfigError(f"{key}: must be positive, got {value}")


def _check_values(cfg: PipelineConfig) -> None:
    """Range checks that types alone cannot express."""
    _check_positive(cfg)
    s = cfg.meshes.split
    fractions = {"train": s.train, "val": s.val, "test": s.test}
    if any(v < 0 for v in fractions.values()) or abs(sum(fractions.values()) - 1.0) > 1e-6:
        raise ConfigError(f"meshes.split: fractions must be >= 0 and sum to 1, got {fractions}")
    if not cfg.meshes.sources:
        raise ConfigError("meshes.sources: at least one source is needed")
    for i, src in enumerate(cfg.meshes.sources):
        if src.kind == "dir" and not src.path:
            raise ConfigError(f"meshes.sources[{i}].path: a dir source needs a path")
        if src.kind == "builtin" and src.path not in ("", "random_urdfs", "named"):
            raise ConfigError(
                f"meshes.sources[{i}].path: builtin takes '', 'random_urdfs' or 'named', got {src.path!r}"
            )
        if src.limit < 0 or src.unit_scale <= 0:
            raise ConfigError(f"meshes.sources[{i}]: limit must be >= 0 and unit_scale > 0")
    v = cfg.views
    if len(v.sdf_near_fractions) != len(v.sdf_near_variances) or sum(v.sdf_near_fractions) > 1:
        raise ConfigError("views.sdf_near_fractions: one per views.sdf_near_variances, summing to at most 1")
    if min(v.sdf_near_fractions + v.sdf_near_variances, default=0) < 0 or v.kinect.edge_window % 2 == 0:
        raise ConfigError("views: fractions and variances must be >= 0 and kinect.edge_window odd")
    if len(v.volume_center) != 3 or v.volume_half <= 0:
        raise ConfigError(f"views.volume_center: three numbers and volume_half > 0, got {v.volume_center}, "
                          f"{v.volume_half}")  # fmt: skip
    if v.train_distance and (
        len(v.train_distance) != 2 or not 0 < v.train_distance[0] <= v.train_distance[1]
    ):
        raise ConfigError(
            f"views.train_distance: [] or [near, far] metres, 0 < near <= far, got {v.train_distance}"
        )
    if v.winding_grid < 9:
        raise ConfigError(f"views.winding_grid: needs at least 9 lattice points a side, got {v.winding_grid}")
    if not 0 <= cfg.train.query_dropout < 1:
        raise ConfigError(f"train.query_dropout: must be in [0, 1), got {cfg.train.query_dropout}")
    if cfg.train.sdf_clamp < 0:
        raise ConfigError(f"train.sdf_clamp: >= 0 (0: the authors' MSE), got {cfg.train.sdf_clamp}")
    if cfg.train.val_iou_views < 1:
        raise ConfigError(f"train.val_iou_views: at least 1, got {cfg.train.val_iou_views}")
    if not 0 <= cfg.train.local_neighbours <= cfg.views.points_per_cloud:
        raise ConfigError(f"train.local_neighbours: from 0 to views.points_per_cloud "
                          f"({cfg.views.points_per_cloud}), got {cfg.train.local_neighbours}")  # fmt: skip
    bad = [p for p in cfg.grasps.placements if p not in ("high", "low")]
    if bad or not cfg.grasps.placements:
        raise ConfigError(f"grasps.placements: each one of 'high', 'low', got {cfg.grasps.placements}")
    t = cfg.trial
    bad = [p for p in t.placements if p not in ("high", "low")]
    if bad or not t.placements:
        raise ConfigError(f"trial.placements: each one of 'high', 'low', got {t.placements}")
    methods = ("reconstruction", "partial-view")
    if not t.methods or any(m not in methods for m in t.methods) or len(set(t.methods)) < len(t.methods):
        raise ConfigError(f"trial.methods: distinct ones of {', '.join(map(repr, methods))}, got {t.methods}")
    if t.objects < 0:
        raise ConfigError(f"trial.objects: must be >= 0 (0: every test object), got {t.objects}")


# ---------------------------------------------------------------- files and overrides


def parse_override(text: str) -> tuple[list[str], Any]:
    """`section.key=value`, the value parsed as TOML, or taken as a bare string when it is not TOML."""
    if "=" not in text:
        raise ConfigError(f"--set {text!r}: expected section.key=value")
    key, value = text.split("=", 1)
    parts = key.strip().split(".")
    if not all(parts):
        raise ConfigError(f"--set {text!r}: empty key segment")
    try:
        parsed = tomllib.loads(f"v = {value.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        parsed = value.strip()
    return parts, parsed


def apply_overrides(raw: dict[str, Any], overrides: list[str]) -> dict[str, Any]:
    for text in overrides:
        parts, value = parse_override(text)
        table = raw
        for i, part in enumerate(parts[:-1]):
            nxt = table.setdefault(part, {})
            if not isinstance(nxt, dict):
                raise ConfigError(f"--set {text!r}: '{'.'.join(parts[: i + 1])}' is not a table")
            table = nxt
        table[parts[-1]] = value
    return raw


PRESET_DIR = Path(__file__).parents[1]  # the presets live in pipelines/


def resolve_pipeline_path(path: str | Path | None) -> Path:
    """A pipeline file path, or a preset name ('quickstart', 'paper') found in the installed package."""
    if path is None:
        return PRESET_DIR / "quickstart.toml"
    p = Path(path)
    if p.is_file():
        return p
    preset = PRESET_DIR / f"{p.stem}.toml"
    if p.parent == Path(".") and preset.is_file():
        return preset
    raise ConfigError(f"pipeline file not found: {p}")


def load_pipeline(path: str | Path | None, overrides: list[str] | None = None) -> PipelineConfig:
    """Read a pipeline file (or preset name), apply `--set` overrides and check every key and type."""
    file = resolve_pipeline_path(path)
    try:
        raw = tomllib.loads(file.read_text())
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(f"pipeline file {file} is not valid TOML: {err}") from None
    except (OSError, UnicodeDecodeError) as err:
        raise ConfigError(f"pipeline file {file} cannot be read: {err}") from None
    return from_dict(apply_overrides(raw, overrides or []))


def from_dict(raw: dict[str, Any]) -> PipelineConfig:
    cfg = build(PipelineConfig, raw)
    _check_values(cfg)
    return cfg


def to_dict(cfg: PipelineConfig) -> dict[str, Any]:
    return dataclasses.asdict(cfg)


def to_toml(cfg: PipelineConfig) -> str:
    return tomli_w.dumps(to_dict(cfg))


def config_hash(cfg: PipelineConfig) -> str:
    """16 hex digits naming the resolved config: equal configs, equal hashes."""
    blob = json.dumps(to_dict(cfg), sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def flatten(d: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out.update(flatten(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def changed_keys(old: PipelineConfig, new: PipelineConfig) -> list[str]:
    a, b = flatten(to_dict(old)), flatten(to_dict(new))
    return sorted(k for k in a.keys() | b.keys() if a.get(k) != b.get(k))


def with_overrides(cfg: PipelineConfig, overrides: list[str], sections: tuple[str, ...]) -> PipelineConfig:
    """A run's frozen config with `--set` overrides of the given sections only (say, `train`): the data
    sections stay as the run's shards were made."""
    for text in overrides:
        parts, _ = parse_override(text)
        if parts[0] not in sections:
            raise ConfigError(
                f"--set {text!r}: only {', '.join(s + '.*' for s in sections)} keys can change here; "
                f"the data keys are frozen in the run"
            )
    return from_dict(apply_overrides(to_dict(cfg), overrides))
