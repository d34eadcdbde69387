"""The typed pipeline config: one dataclass per TOML section, attribute docstrings as help text. Each field
carries its range where it has one (`bounded`), and each section its other checks (`check`), beside the
fields they are about; `pipelines/config/loader.py` reads files and overrides into these and runs them.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import partial
from typing import Any, Literal

from pipelines.errors import ConfigError
from recongen.grasps.settings import PhysicsSettings, PlannerSettings
from recongen.robots import GRASP_REGION_CENTRE
from recongen.sensors.kinect_noise import KinectNoise
from recongen.volume import Volume

PLACEMENTS = ("high", "low")
"""The camera placements beside the robot (`recongen/sensors/placements.py`)."""
TRIAL_PLANNERS = ("reconstruction", "partial-view", "heuristic")
"""The planners the trials compare (`recontrain/planning/planners.py`)."""


@dataclass(frozen=True)
class Range:
    """The values a number may take: [lo, hi], either end open or absent."""

    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False
    hi_open: bool = False

    def admits(self, value: float) -> bool:
        above = self.lo is None or (value > self.lo if self.lo_open else value >= self.lo)
        below = self.hi is None or (value < self.hi if self.hi_open else value <= self.hi)
        return above and below

    def __str__(self) -> str:
        if self.hi is None:
            return (
                "positive" if self.lo == 0 and self.lo_open else f"{'>' if self.lo_open else '>='} {self.lo}"
            )
        return f"in {'(' if self.lo_open else '['}{self.lo}, {self.hi}{')' if self.hi_open else ']'}"


def bounded(
    default: Any,
    lo: float | None = None,
    hi: float | None = None,
    lo_open: bool = False,
    hi_open: bool = False,
) -> Any:
    """A field whose values must lie in a `Range`; the loader refuses others, naming the key."""
    return field(default=default, metadata={"range": Range(lo, hi, lo_open, hi_open)})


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
    limit: int = bounded(0, lo=0)
    """Use at most this many meshes of the source, the first by id (0 = all)."""
    split: Literal["auto", "train", "val", "test"] = "auto"
    """'auto': each mesh by a hash of its id; train/val/test pins the whole source (the paper pins YCB)."""
    name: str = ""
    """Prefix of the source's mesh ids; default 'builtin', or the folder's name for dir sources."""
    unit_scale: float = bounded(1.0, lo=0, lo_open=True)
    """Metres per file unit for dir sources (YCB and the Grasp Database are in metres)."""
    resize: list[float] = field(default_factory=list)
    """[lo, hi]: each mesh is resized by a factor drawn log-uniformly from it by a hash of its id, so
    that the training shapes span the sizes of the objects to grasp (ACRONYM rescales ShapeNet likewise;
    docs/experiments.md, "Training shapes resized"); [] keeps the file's size."""

    def check(self, key: str, cfg: PipelineConfig) -> None:
        if self.kind == "dir" and not self.path:
            raise ConfigError(f"{key}.path: a dir source needs a path")
        if self.kind == "builtin" and self.path not in ("", "random_urdfs", "named"):
            raise ConfigError(f"{key}.path: builtin takes '', 'random_urdfs' or 'named', got {self.path!r}")
        if self.resize and not (len(self.resize) == 2 and 0 < self.resize[0] <= self.resize[1]):
            raise ConfigError(f"{key}.resize: give [lo, hi] with 0 < lo <= hi, got {self.resize}")


@dataclass
class SplitFractions:
    train: float = 0.8
    """Fraction of 'auto' meshes in the training split."""
    val: float = 0.1
    """Fraction of 'auto' meshes in the validation split."""
    test: float = 0.1
    """Fraction of 'auto' meshes in the test split."""

    def check(self, key: str, cfg: PipelineConfig) -> None:
        fractions = {"train": self.train, "val": self.val, "test": self.test}
        if any(v < 0 for v in fractions.values()) or abs(sum(fractions.values()) - 1.0) > 1e-6:
            raise ConfigError(f"{key}: fractions must be >= 0 and sum to 1, got {fractions}")


@dataclass
class MeshesConfig:
    sources: list[MeshSource] = field(default_factory=lambda: [MeshSource()])
    """Mesh sources, a list of tables {kind, path, limit, split, name, unit_scale, resize}."""
    split: SplitFractions = field(default_factory=SplitFractions)
    """Object-level train/val/test fractions; a mesh's split depends only on its id."""
    max_faces: int = bounded(200_000, lo=0, lo_open=True)
    """Meshes with more faces than this (after repair) are skipped."""
    surface_samples: int = bounded(2048, lo=0, lo_open=True)
    """Surface points per mesh written to its MCAP log, to view the catalog in Foxglove."""

    def check(self, key: str, cfg: PipelineConfig) -> None:
        if not self.sources:
            raise ConfigError(f"{key}.sources: at least one source is needed")


@dataclass
class ViewsConfig:
    views_per_mesh: int = bounded(200, lo=0, lo_open=True)
    """Views per mesh at uniformly random orientations (the paper: 200)."""
    points_per_cloud: int = bounded(1000, lo=0, lo_open=True)
    """Points per back-projected cloud (the paper: 1000)."""
    sdf_points: int = bounded(3072, lo=0, lo_open=True)
    """Labelled SDF query points per view (the authors: 3072, 2/3 near the surface)."""
    noise: Literal["kinect_v1", "gaussian", "none"] = "kinect_v1"
    """Depth noise model: Kinect v1 disparity model, i.i.d. 1 mm Gaussian, or none."""
    camera: Literal["kinect_v1", "kinect_v2", "ideal"] = "kinect_v1"
    """Camera preset for intrinsics and resolution."""
    distance: float = bounded(1.5, lo=0, lo_open=True)
    """Camera to object distance in metres (the authors: 1.5 m)."""
    train_distance: list[float] = field(default_factory=list)
    """[near, far]: each view of a training-split mesh is taken from a distance drawn uniformly in this range,
    so training also sees the sparse, noisy clouds of small or far objects; validation and test views stay
    at `distance`. [] (the authors): every view at `distance`."""
    cloud_sampling: Literal["random", "farthest"] = "random"
    """How a view's pixels are drawn down to points_per_cloud (with replacement only when there are fewer)."""
    min_cloud_points: int = bounded(64, lo=0)
    """Views with fewer valid pixels are kept but marked valid = false (training skips them)."""
    sdf_near_fractions: list[float] = field(default_factory=lambda: [1 / 3, 1 / 3])
    """Fractions of SDF points near the surface, one per variance below; the rest are uniform."""
    sdf_near_variances: list[float] = field(default_factory=lambda: [0.0025, 0.00025])
    """Variances of the Gaussian offsets of the near-surface SDF points (object-frame units)."""
    volume_center: list[float] = field(default_factory=lambda: list(Volume.center))
    """Centre of the reconstruction volume (object frame): the cube where the uniform SDF points lie and
    PointSDF is later meshed, sliced and collision-checked. 0.25 behind the cloud's centre by default, where
    the unseen side is (`recongen/volume.py`)."""
    volume_half: float = bounded(Volume.half, lo=0, lo_open=True)
    """Half-side of the reconstruction volume (the authors sample +-0.6 around a mesh scaled to 1/1.03; here
    the cloud, not the mesh, is scaled, so the cube is larger)."""
    winding_grid: int = bounded(64, lo=9)
    """Points along the longest side of the per-mesh lattice of inside flags (cubic cells) that the 32^3
    occupancy is interpolated from and the SDF labels take signs from (recongen/meshes/inside_lattice.py)."""
    log_every: int = bounded(20, lo=0, lo_open=True)
    """Every k-th view's depth image, cloud and camera pose go to the shard's MCAP log."""
    kinect: KinectNoise = field(default_factory=KinectNoise)
    """Parameters of the kinect_v1 noise model."""

    def check(self, key: str, cfg: PipelineConfig) -> None:
        near = self.sdf_near_fractions + self.sdf_near_variances
        if len(self.sdf_near_fractions) != len(self.sdf_near_variances) or sum(self.sdf_near_fractions) > 1:
            raise ConfigError(
                f"{key}.sdf_near_fractions: one per {key}.sdf_near_variances, summing to at most 1"
            )
        if min(near, default=0) < 0:
            raise ConfigError(f"{key}.sdf_near_fractions, sdf_near_variances: must be >= 0, got {near}")
        if self.kinect.edge_window % 2 == 0:
            raise ConfigError(f"{key}.kinect.edge_window: must be odd, got {self.kinect.edge_window}")
        if len(self.volume_center) != 3:
            raise ConfigError(f"{key}.volume_center: three numbers, got {self.volume_center}")
        d = self.train_distance
        if d and (len(d) != 2 or not 0 < d[0] <= d[1]):
            raise ConfigError(f"{key}.train_distance: [] or [near, far] metres, 0 < near <= far, got {d}")


@dataclass
class GraspsConfig:
    grasps_per_mesh: int = bounded(20, lo=0, lo_open=True)
    """Grasp attempts per mesh by the heuristic planner."""
    mode: Literal["floating", "arm"] = "floating"
    """The hand on a floating constraint, or on the KUKA iiwa's flange reached by IK."""
    placements: list[str] = field(default_factory=lambda: ["high", "low"])
    """Camera placements the attempts cycle through ('high', 'low')."""
    orientations_per_mesh: int = bounded(2, lo=0, lo_open=True)
    """Resting yaws of the object per mesh; the attempts cycle through them."""
    max_size: float = bounded(0.3, lo=0, lo_open=True)
    """Meshes longer than this (m) are skipped: the Allegro cannot span them."""
    executions: int = bounded(1, lo=1)
    """Executions of each attempt, the first as planned, the rest with the palm nudged by `nudge`; the label
    is success in more than half of them (a robust grasp), `successes` counts them."""
    nudge: list[float] = field(default_factory=lambda: [0.002, 0.0175])
    """Standard deviations of the nudge: palm position (m) and rotation about each axis (rad)."""
    physics: PhysicsSettings = field(default_factory=PhysicsSettings)
    """Simulation and execution settings."""
    planner: PlannerSettings = field(default_factory=PlannerSettings)
    """The heuristic planner's standoffs and noise."""

    def check(self, key: str, cfg: PipelineConfig) -> None:
        if not self.placements or any(p not in PLACEMENTS for p in self.placements):
            raise ConfigError(f"{key}.placements: each one of 'high', 'low', got {self.placements}")
        if len(self.nudge) != 2 or min(self.nudge) < 0:
            raise ConfigError(f"{key}.nudge: [metres, radians], both >= 0, got {self.nudge}")


@dataclass
class ModelTrainConfig:
    epochs: int = bounded(100, lo=0, lo_open=True)
    """Training epochs."""
    batch_size: int = bounded(16, lo=0, lo_open=True)
    """Clouds per optimisation step (a grasp net's batch holds every attempt on each of its clouds)."""
    lr: float = bounded(1e-5, lo=0, lo_open=True)
    """Adam learning rate."""
    lr_schedule: Literal["paper", "cosine"] = "paper"
    """'paper': constant for PointSDF and VoxelCNN, / 10 at epochs 30 and 60 for the grasp nets; 'cosine': a
    half cosine from lr to 0 over `epochs`."""
    ema: float = bounded(0.0, lo=0, hi=1, hi_open=True)
    """Decay per step of an exponential moving average of the weights; > 0: that average is what each epoch
    validates and checkpoints (0: the last weights, as the authors)."""
    validate_from: int = bounded(0, lo=0)
    """Epochs trained before the first validation (batch-norm re-estimate, loss and score: a quarter of a
    float32 PointSDF epoch): where no early epoch is ever the best, their time is saved. The last epoch is
    always validated, and the weights are the same as validating every epoch."""
    members: int = bounded(1, lo=1)
    """A grasp net as an ensemble of this many heads, trained side by side on the same batches and their
    logits averaged (1: one net, the authors'; `GraspNet`): a Scratch net's members with encoders of their
    own, a Fixed or the blind net's on the one embedding. Members err apart where one net's training seed
    moves its score (docs/experiments.md, "An ensemble of three VoxelCNN-Scratch nets", "The frozen
    encoders' nets and the blind net as ensembles of five")."""
    cloud_copies: int = bounded(1, lo=1)
    """A grasp net with an encoder trains on this many copies of each training cloud: the cloud itself and
    copies thinned and jittered by `train.cloud_keep` and `train.cloud_jitter`, one drawn per cloud each epoch
    (1: the clouds as seen, the authors'; `recontrain/data/cloud_copies.py`). Ignored by the other nets."""


@dataclass
class TrainConfig:
    pointsdf: ModelTrainConfig = field(default_factory=partial(ModelTrainConfig, 100, 16, 1e-5))
    """PointSDF (PointConv encoder + SDF decoder)."""
    voxelcnn: ModelTrainConfig = field(default_factory=partial(ModelTrainConfig, 100, 16, 1e-4))
    """VoxelCNN baseline."""
    grasp_pointsdf_scratch: ModelTrainConfig = field(default_factory=partial(ModelTrainConfig, 90, 32, 1e-3))
    """Grasp classifier, PointConv encoder trained from scratch."""
    grasp_pointsdf_fixed: ModelTrainConfig = field(default_factory=partial(ModelTrainConfig, 90, 32, 1e-3))
    """Grasp classifier on the frozen PointSDF encoder."""
    grasp_voxelcnn_scratch: ModelTrainConfig = field(default_factory=partial(ModelTrainConfig, 90, 32, 1e-3))
    """Grasp classifier, voxel encoder trained from scratch."""
    grasp_voxelcnn_fixed: ModelTrainConfig = field(default_factory=partial(ModelTrainConfig, 90, 32, 1e-3))
    """Grasp classifier on the frozen VoxelCNN encoder."""
    grasp_blind: ModelTrainConfig = field(default_factory=partial(ModelTrainConfig, 90, 32, 1e-3))
    """The geometry-blind baseline: the grasp head on the grasp configuration and the cloud's extent alone,
    no encoder; what the cloud adds is what the other classifiers score above it."""
    sdf_points_per_view: int = bounded(256, lo=0, lo_open=True)
    """SDF labels drawn at random from each view every epoch (the authors: 64-256)."""
    encoder_head: Literal["flatten", "max"] = "flatten"
    """How the PointConv encoder (PointSDF's and the PointSDF grasp nets') pools its last 36 centroids:
    'flatten' concatenates them in farthest-point order (the authors'), 'max' takes their maximum, which
    does not depend on that order and so learns from fewer clouds (`recontrain/models/pointconv.py`)."""
    query_dropout: float = bounded(0.2, lo=0, hi=1, hi_open=True)
    """Dropout in PointSDF's query branch (the authors: 0.2)."""
    local_neighbours: int = bounded(0, lo=0)
    """PointSDF's query branch also sees this many distinct cloud points nearest each query, and as many
    nearest its line of sight (0: the authors', only the embedding; `recontrain/models/pointsdf.py`)."""
    hand_probes: int = bounded(0, lo=0)
    """The grasp nets with an encoder also see the cloud from the hand: the distance from each point of a
    hand_probes^3 lattice over +-8 cm about `probe_centre` to the nearest cloud point (0: the authors' nets,
    the embedding and the configuration alone; `recontrain/models/grasp_net.py`). The blind net never does."""
    probe_centre: list[float] = field(default_factory=lambda: list(GRASP_REGION_CENTRE))
    """The probe lattice's centre in the palm frame, metres (+x out of the palm, +z along the fingers): by
    default in front of the palm and along the fingers, where they close; [0, 0, 0] centres it on the palm
    as the nets of before 2026-12-22 did (docs/experiments.md, "Hand-frame probes where the fingers
    close")."""
    grasp_head: Literal["branched", "flat"] = "branched"
    """The grasp nets' head, the blind baseline's too: 'branched', the authors' (the configuration squeezed
    to 8 numbers before it meets the cloud), or 'flat', one MLP on the embedding, extent, configuration and
    probes side by side (`recontrain/models/grasp_net.py`)."""
    select_by: Literal["val_loss", "val_iou"] = "val_loss"
    """PointSDF's best.pt: the epoch of the lowest validation loss (the authors), or of the highest IoU of
    the SDF's sign on `val_iou_views` views of each validation object (`recontrain/training/selection.py`),
    which on thin objects can part ways with the loss."""
    sdf_clamp: float = bounded(0.0, lo=0)
    """> 0: PointSDF trains on DeepSDF's clamped L1 loss with this clamp (object-frame units; DeepSDF: 0.1)
    rather than the authors' MSE; a prediction beyond it on the wrong side still counts
    (`recontrain.training.losses.loss_of`)."""
    val_iou_views: int = bounded(2, lo=1)
    """Views of each validation object that `select_by = "val_iou"` scores after every validated epoch (the
    first valid ones): 10,000 network queries each."""
    bn_recalibration_batches: int = bounded(16, lo=0)
    """Before each validation, batch-norm statistics are re-estimated over this many training batches with
    the epoch's final weights (0: keep the running averages, as the authors do)."""
    loader_workers: int = bounded(0, lo=0)
    """DataLoader worker processes (each opens its own HDF5 handles)."""
    geometry_cache: Literal["auto", "memory", "disk", "off"] = "auto"
    """Where the PointConv encoder's geometry of each cloud (farthest points, neighbours, densities) is kept
    once computed: in memory, in files beside the shards (`<stage>/geometry/`, reused by every epoch and
    resume), or nowhere (computed every step); 'auto': memory where it fits 2 GiB, else disk."""
    device: str = "auto"
    """'auto' (CUDA when present), 'cpu' or 'cuda[:N]'. Under torchrun each rank takes its LOCAL_RANK GPU."""
    amp: bool = True
    """bfloat16 mixed precision where the device has native bfloat16: CUDA, or a CPU with AVX512-BF16 or AMX,
    where training steps run faster; ignored elsewhere, where bfloat16 would be emulated and slower."""

    cloud_keep: float = bounded(0.5, lo=0, lo_open=True, hi=1)
    """Each thinned copy of a training cloud (`cloud_copies`) keeps a share of its points drawn uniformly
    from [cloud_keep, 1], refilled to the cloud's size by repeats."""
    cloud_jitter: float = bounded(0.002, lo=0)
    """Metres: the standard deviation of the Gaussian noise each point of a thinned copy is moved by."""

    def check(self, key: str, cfg: PipelineConfig) -> None:
        for name in ("pointsdf", "voxelcnn"):
            if getattr(self, name).members != 1:
                raise ConfigError(f"{key}.{name}.members: only the grasp nets can be ensembles")
        if len(self.probe_centre) != 3:
            raise ConfigError(f"{key}.probe_centre: give [x, y, z] in metres, got {self.probe_centre}")
        if self.local_neighbours > cfg.views.points_per_cloud:
            raise ConfigError(f"{key}.local_neighbours: from 0 to views.points_per_cloud "
                              f"({cfg.views.points_per_cloud}), got {self.local_neighbours}")  # fmt: skip


@dataclass
class EvaluateConfig:
    resolution: int = 128
    """Final MISE grid resolution for mesh extraction, `mise_start` times a power of two (the paper: 512)."""
    mise_start: int = bounded(32, lo=4)
    """MISE's first grid, evaluated everywhere; each finer one only near the surface (Occupancy Networks: 32
    for 128). A coarser start costs fewer queries and can miss a part thinner than its cells."""
    views_per_object: int = bounded(4, lo=0, lo_open=True)
    """Test views reconstructed per held-out object (the first valid ones)."""
    gallery_objects: int = bounded(4, lo=0, lo_open=True)
    """Test objects shown in the report's gallery and SDF slices."""

    def check(self, key: str, cfg: PipelineConfig) -> None:
        r, s = self.resolution, self.mise_start
        if r < s or r % s or (r // s) & (r // s - 1):
            raise ConfigError(f"{key}.resolution: MISE starts at {s}^3 (evaluate.mise_start) and doubles: "
                              f"{s}, {2 * s}, {4 * s}, ..., got {r}")  # fmt: skip


@dataclass
class TrialConfig:
    objects: int = bounded(0, lo=0)
    """Held-out objects to try, taken in turn from each collection; 0: every one."""
    split: Literal["test", "val"] = "test"
    """Which held-out split the objects come from: 'val' to choose planner settings, 'test' to report."""
    orientations: int = bounded(3, lo=0, lo_open=True)
    """Resting yaws per object (the paper: 3); each is seen by every camera placement."""
    placements: list[str] = field(default_factory=lambda: ["high", "low"])
    """Camera placements ('high', 'low')."""
    methods: list[str] = field(default_factory=lambda: list(TRIAL_PLANNERS))
    """Planners: 'reconstruction' (learned SDF, Fixed net), 'partial-view' (the cloud, Scratch net) and
    'heuristic' (the data collection's planner, the reference the learned ones must beat)."""
    max_seeds: int = bounded(5, lo=0, lo_open=True)
    """Prior seeds per plan before the best unaccepted solution is taken."""
    seed_grasps: Literal["side", "all", "heuristic"] = "side"
    """What seeds the learned planners: the prior's side-grasp component (the paper's), the whole mixture
    (top grasps too), or the data collection's heuristic grasps of the cloud."""
    path_steps: int = bounded(32, lo=0, lo_open=True)
    """Configurations checked along the straight joint-space path from the parked arm to the plan."""
    alpha: float = bounded(1.0, lo=0)
    """Weight of the prior's log-density in the synthesis score s = log h + alpha log g (the paper names no
    value)."""
    carve_hull: bool = False
    """Reconstruction-Grasping's learned SDF bounded from below by the distance to the cloud's visual hull
    (the rays from the camera through its points), less `hull_slack`: no false surface off the silhouette."""
    hull_slack: float = bounded(0.005, lo=0)
    """Metres taken off the visual hull's distance: the rays' spacing and the edges the sensor misses."""
    solve_beta: float = -2.0
    """Where the solver's hinge max(solve_beta - s, 0)^2 stops raising s; the acceptance rule's cost keeps
    Eq. 4's beta = -2 (the paper's, and the default: the solver minimises Eq. 4 itself)."""
    solve_ftol: float = bounded(1e-6, lo=0, lo_open=True)
    """SLSQP's tolerance: a seed's solve ends once an iteration lowers the minimised hinge by less (or at the
    solver's iteration cap, `PlanSettings.max_iterations`)."""
    link_candidates: int = bounded(4, lo=0, lo_open=True)
    """Reconstruction-Grasping: points per link where the learned SDF itself is asked at each solver step,
    those its coarse lattice puts nearest the object."""
    sdf_lattice: int = bounded(16, lo=2)
    """Reconstruction-Grasping: points a side of the lattice the learned SDF is sampled on once a plan, the
    stand-in that picks each link's nearest points, the links within `exact_within`, and the rehearsal's
    surface (`PlanSettings.sdf_grid`)."""
    exact_within: float = bounded(0.03, lo=0)
    """Reconstruction-Grasping: metres by the lattice within which a link asks the learned SDF itself at each
    solver step; a link farther keeps the lattice's value (`PlanSettings.exact_within`)."""
    seeds_together: list[str] = field(default_factory=list)
    """The learned planners that, when a plan's first seed is not taken, solve all its other seeds at once,
    their SLSQP runs in lockstep and each evaluation batched over them, then take them in turn as if solved
    one by one: the plans that try every seed take about a quarter less time. Off in the quickstart: the
    median plan gains 7% and two-seed plans lose (docs/experiments.md, "The first seed alone, the others
    together")."""
    plan_processes: int = bounded(0, lo=0)
    """Processes each learned plan solves its seeds in, ahead of their turn: the same plans, faster where a
    core is free. 0: one per thread a trial worker is given (cores / `--workers`): 1 in each of the 2
    workers on 2 cores, 2 with `--workers 1` there (`PlanSettings.processes`)."""
    rehearse: bool = False
    """Reconstruction-Grasping sets each plan that meets the acceptance rule, closes and lifts it in pybullet
    on the reconstructed object (the learned SDF's surface, placed where it was seen) and goes on to the next
    seed if that fails; if none passes, the plan meeting the rule that passed the most `rehearsals` is kept
    (the paper's: False)."""
    rehearsal_hold: bool = False
    """The rehearsal holds the reconstruction where it was seen until a finger touches it, then lets it shift
    in the closing hand; False: it settles on the table first, and may topple where its hull's base is
    rounder than the object's (docs/experiments.md, "Reconstructions held where they were seen, and
    rehearsals on a moved shape")."""
    rehearsals: int = bounded(1, lo=1)
    """Rehearsals a plan must all pass: the first on the reconstruction where it was seen, each other on it
    moved `rehearsal_shift[0]` m on the table (in directions evenly around) and turned `rehearsal_shift[1]`
    rad: a grasp that holds only the shape exactly where the reconstruction put it is likely to miss the
    object, which is not exactly there (the same entry; the quickstart's 3: "Three rehearsals a plan, again
    on the validation objects, on the Zen 4 EPYC")."""
    rehearsal_shift: list[float] = field(default_factory=lambda: [0.004, 0.035])
    """Metres and radians of the rehearsals after the first (see `rehearsals`)."""

    def check(self, key: str, cfg: PipelineConfig) -> None:
        if not self.placements or any(p not in PLACEMENTS for p in self.placements):
            raise ConfigError(f"{key}.placements: each one of 'high', 'low', got {self.placements}")
        m = self.methods
        if not m or any(x not in TRIAL_PLANNERS for x in m) or len(set(m)) < len(m):
            names = ", ".join(map(repr, TRIAL_PLANNERS))
            raise ConfigError(f"{key}.methods: distinct ones of {names}, got {m}")
        learned = TRIAL_PLANNERS[:2]  # the heuristic planner solves nothing
        if any(x not in learned for x in self.seeds_together):
            names = ", ".join(map(repr, learned))
            raise ConfigError(f"{key}.seeds_together: some of {names}, got {self.seeds_together}")
        if len(self.rehearsal_shift) != 2 or min(self.rehearsal_shift) < 0:
            raise ConfigError(
                f"{key}.rehearsal_shift: [metres, radians], neither negative, got {self.rehearsal_shift}"
            )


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
    """Simulated grasp trials of the planners on held-out objects."""


def volume_of(cfg: PipelineConfig) -> Volume:
    """The run's reconstruction volume, from its views settings."""
    return Volume(tuple(cfg.views.volume_center), cfg.views.volume_half)  # type: ignore[arg-type]
