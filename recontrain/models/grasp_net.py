"""The grasp-success classifier on either encoder, or on none (sizes: docs/reference.md#grasp-net).

[embedding + cloud size] -> 128 -> 64, config (14) -> 14 -> 8, concat -> 64 -> 32 -> 1 logit. `fixed` freezes
a trained encoder; `scratch` trains it with the grasp loss; without an encoder the net sees the grasp
configuration and the cloud's extent alone: the geometry-blind baseline that shows what the cloud adds.

With `probes` > 0 (not the authors'), a third branch sees the cloud from the hand: the distance from each
point of a probes^3 lattice fixed to the palm to its nearest cloud point (`probe_distances`) -> 64 -> 32,
into the head beside the other two. The embedding says what the object is; whether this palm pose puts the
fingers round it is a question of where its points lie in the palm's frame, which a global embedding and a
14-D pose leave the head to work out from a few thousand attempts (docs/experiments.md, "Hand-frame probes").
The pipelines centre the lattice where the fingers close (`recongen.robots.GRASP_REGION_CENTRE`); on the
palm, half of it lay behind the palm and below the hand (docs/experiments.md, "Hand-frame probes where the
fingers close").

With `head = "flat"` (not the authors') there are no branches: one MLP, 128 -> 64 -> 1 with dropout 0.1,
takes the embedding (through dropout 0.5 and 16 units), the standardised extent and configuration and the
probes' features side by side. The authors' configuration branch squeezes the 14-D pose to 8 numbers before
it meets the cloud; from a few thousand attempts that costs about 0.07 of test ROC-AUC, and the whole
256-wide embedding lets the head learn the few training objects by heart (docs/experiments.md, "Grasp-head
layout", "A flat grasp head in the nets").

With `members` > 1 (not the authors') a net is an ensemble: as many heads, trained side by side on the same
batches, each on its own loss, and scored by the mean of their logits. A Scratch net's members have encoders
of their own; a Fixed net's share the one frozen embedding, and the blind net's have none, so theirs cost a
head each. One net's training seed alone moves VoxelCNN-Scratch's test ROC-AUC by up to 0.008; members that
start apart err apart, and their mean ranks better than any of them (docs/experiments.md, "An ensemble of
three VoxelCNN-Scratch nets", "VoxelCNN-Scratch as an ensemble of three", "The frozen encoders' nets and the
blind net as ensembles of five").

The net carries what training learnt about its data beside its weights, as buffers: the input statistics,
the positive-class weight of its loss, and the Platt scaling and decision threshold fitted on the
validation split after training (`calibrate`), so a loaded model's probabilities mean what they say.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable
from typing import Literal

import torch
import torch.nn.functional as F
from torch import nn

from recongen.robots import GRASP_REGION_CENTRE
from recontrain.models.pointconv import LayerGeometry

CONFIG_SIZE = 14
GraspHead = Literal["branched", "flat"]
"""'branched': the authors' cloud, configuration (and hand) branches into a head; 'flat': one MLP on all."""
PROBE_HALF = 0.08
"""Metres: the probe lattice spans the cube +-PROBE_HALF about its centre, about the Allegro hand's reach."""
PROBE_FAR = 0.1
"""Metres: probe distances are clipped here; a probe farther from every point only says 'nothing near'."""


def rpy_matrix(rpy: torch.Tensor) -> torch.Tensor:
    """[..., 3] roll, pitch, yaw -> [..., 3, 3] R = Rz(yaw) Ry(pitch) Rx(roll), as configs record palm
    orientations (`planning.frames.matrix_to_rpy` inverts it); differentiable."""
    (cr, cp, cy), (sr, sp, sy) = rpy.cos().unbind(-1), rpy.sin().unbind(-1)
    rows = [
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ]
    return torch.stack([torch.stack(r, -1) for r in rows], -2)


def probe_lattice(side: int, centre: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> torch.Tensor:
    """[side^3, 3] palm-frame probe points (metres), a regular lattice over +-PROBE_HALF about `centre`."""
    axis = torch.linspace(-PROBE_HALF, PROBE_HALF, side)
    cube = torch.stack(torch.meshgrid(axis, axis, axis, indexing="ij"), -1).reshape(-1, 3)
    return cube + torch.tensor(centre, dtype=cube.dtype)


def probe_points(
    extent: torch.Tensor, config: torch.Tensor, probes: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """The palm-frame probes [K, 3] (metres) of each attempt in its cloud's object frame [M, K, 3], and each
    cloud's scale [M] (object-frame units per metre; the object frame scales the cloud's longest extent to
    1/1.03); differentiable in the configs [M, 14]."""
    scale = 1.0 / (1.03 * extent.amax(-1))
    rotation = rpy_matrix(config[:, 3:6])  # palm axes in the object frame
    return config[:, None, :3] + (probes.to(config) @ rotation.transpose(1, 2)) * scale[:, None, None], scale


def probe_distances(
    points: torch.Tensor, extent: torch.Tensor, config: torch.Tensor, probes: torch.Tensor
) -> torch.Tensor:
    """Metres from each palm-frame probe [K, 3] of each attempt to its cloud's nearest point: clouds [M, N, 3]
    and extents [M, 3], one per attempt, configs [M, 14] -> [M, K]; differentiable in the config."""
    at, scale = probe_points(extent, config, probes)
    points = points.to(config)
    if not at.requires_grad:  # no gradient asked (or none allowed, under no_grad)
        return torch.cdist(at, points).amin(-1) / scale[:, None]
    # The same minimum, differentiated through the nearest point alone: amin's backward over the [M, K, N]
    # distances (the planner's every evaluation) cost twice the forward (docs/experiments.md, "Probe
    # distances differentiated through the nearest point")
    with torch.no_grad():
        nearest = torch.cdist(at, points).argmin(-1)
    on = torch.gather(points, 1, nearest[..., None].expand(-1, -1, 3))
    return torch.linalg.vector_norm(at - on, dim=-1) / scale[:, None]


def attempts_probe_distances(
    points: torch.Tensor,
    extent: torch.Tensor,
    config: torch.Tensor,
    side: int,
    chunk: int = 256,
    centre: tuple[float, float, float] = GRASP_REGION_CENTRE,
) -> torch.Tensor:
    """`probe_distances` of many attempts [M, ...] on a side^3 lattice about `centre`, without gradients,
    `chunk` attempts at a time so that the [chunk, K, N] distances stay small: for analyses over a whole
    stage's attempts."""
    lattice = probe_lattice(side, centre)
    with torch.no_grad():
        parts = [
            probe_distances(points[a : a + chunk], extent[a : a + chunk], config[a : a + chunk], lattice)
            for a in range(0, len(config), chunk)
        ]
    return torch.cat(parts) if parts else torch.zeros(0, side**3)


def probe_features(near: torch.Tensor) -> torch.Tensor:
    """The hand branch's inputs from probe distances (metres): clipped at PROBE_FAR, scaled to [-1, 1]."""
    return near.clamp(max=PROBE_FAR) / (PROBE_FAR / 2) - 1


def _fc(c_in: int, c_out: int) -> nn.Sequential:
    return nn.Sequential(nn.Linear(c_in, c_out), nn.ReLU(inplace=True))


def _head_parts(e: int, probes: int, head: GraspHead) -> dict[str, nn.Module | None]:
    """The trainable parts after the encoder, for an embedding of `e` numbers (`GraspNet`'s layouts)."""
    if head == "flat":
        width = (16 if e else 0) + 3 + CONFIG_SIZE + probes**3
        return {
            "squeeze": nn.Sequential(nn.Dropout(0.5), _fc(e, 16)) if e else None,
            "head": nn.Sequential(_fc(width, 128), nn.Dropout(0.1), _fc(128, 64), nn.Linear(64, 1)),
        }
    return {
        "cloud": nn.Sequential(_fc(e + 3, 128), _fc(128, 64)),
        "config": nn.Sequential(_fc(CONFIG_SIZE, 14), _fc(14, 8)),
        "hand": nn.Sequential(_fc(probes**3, 64), _fc(64, 32)) if probes else None,
        "head": nn.Sequential(_fc(64 + 8 + (32 if probes else 0), 64), _fc(64, 32), nn.Linear(32, 1)),
    }


class _Member(nn.Module):
    """A further member of an ensemble `GraspNet`: its own head and, in a Scratch net, its own encoder (None
    where the members share the net's embedding of `e` numbers); the net's inputs and buffers."""

    def __init__(self, encoder: nn.Module | None, e: int, probes: int, head: GraspHead):
        super().__init__()
        self.encoder = encoder
        self.cloud = self.config = self.hand = self.squeeze = None
        for key, part in _head_parts(e, probes, head).items():
            setattr(self, key, part)


class GraspNet(nn.Module):
    def __init__(
        self,
        encoder: nn.Module | None,
        fixed: bool = False,
        probes: int = 0,
        head: GraspHead = "branched",
        probe_centre: tuple[float, float, float] = (0.0, 0.0, 0.0),
        members: int = 1,
        new_encoder: Callable[[], nn.Module] | None = None,
    ):
        """`probes`: the side of the hand-probe lattice (0: none), centred at `probe_centre` in the palm
        frame (metres). `members` > 1: an ensemble, `members - 1` more heads, initialised after the first,
        whose logits the net averages; in a Scratch net each with an encoder from `new_encoder`, in a Fixed
        or blind net on the one embedding (a frozen encoder gives every member the same)."""
        super().__init__()
        self.encoder, self.fixed = encoder, fixed and encoder is not None
        self.shared = encoder is None or self.fixed
        """The members take the one embedding: the frozen encoder's, or none."""
        if members > 1 and not self.shared and new_encoder is None:
            raise ValueError("an ensemble Scratch grasp net needs an encoder of its own for each member")
        if self.fixed:
            for p in self.encoder.parameters():  # type: ignore[union-attr]
                p.requires_grad_(False)
        e = 0 if encoder is None else encoder.embedding_size
        # not saved: the lattice follows from the layout, and checkpoints from before probes still load
        lattice = probe_lattice(probes, probe_centre) if probes else torch.zeros(0, 3)
        self.register_buffer("probes", lattice, persistent=False)
        self.layout: GraspHead = head
        self.cloud = self.config = self.hand = self.squeeze = None
        for key, part in _head_parts(e, probes, head).items():  # the first member's: the names of before
            setattr(self, key, part)
        # the first member is built as a net of one: its initial weights are the same
        self.extra = nn.ModuleList(
            _Member(None if self.shared else new_encoder(), e, probes, head)  # type: ignore[misc]
            for _ in range(members - 1)
        )
        self.register_buffer("config_mean", torch.zeros(CONFIG_SIZE))
        self.register_buffer("config_std", torch.ones(CONFIG_SIZE))
        self.register_buffer("extent_mean", torch.zeros(3))
        self.register_buffer("extent_std", torch.ones(3))
        self.register_buffer("pos_weight", torch.ones(()))
        """Negatives per positive in the training attempts: the loss weighs the classes alike."""
        self.register_buffer("platt", torch.tensor([1.0, 0.0]))
        """(a, b): the probability of success is sigmoid(a * logit + b), fitted on the validation split."""
        self.register_buffer("threshold", torch.tensor(0.5))
        """The calibrated probability above which the validation attempts' F1 was highest."""

    def set_statistics(self, configs: torch.Tensor, extents: torch.Tensor, labels: torch.Tensor) -> None:
        """Standardise the inputs by the training configs [M, 14] and extents [M, 3]; balance the classes of
        the training labels [M]."""
        self.config_mean.copy_(configs.mean(0))
        self.config_std.copy_(configs.std(0).clamp_min(1e-6))  # constant joints (e.g. fixed preshapes)
        self.extent_mean.copy_(extents.mean(0))
        self.extent_std.copy_(extents.std(0).clamp_min(1e-6))
        positives = labels.float().sum().clamp_min(1.0)
        self.pos_weight.copy_((len(labels) - positives).clamp_min(1.0) / positives)

    def train(self, mode: bool = True) -> GraspNet:
        super().train(mode)
        if self.fixed:
            self.encoder.eval()  # type: ignore[union-attr]  # a frozen encoder keeps its batch-norm statistics
        return self

    @property
    def members(self) -> int:
        return 1 + len(self.extra)

    @property
    def embedding_size(self) -> int:
        """Numbers per cloud of `embed`: every member's embedding side by side, or the one they share."""
        if self.encoder is None:
            return 0
        return int(self.encoder.embedding_size) * (1 if self.shared else self.members)  # type: ignore[arg-type]

    def embed(self, points: torch.Tensor, geometry: list[LayerGeometry] | None = None) -> torch.Tensor:
        """[C, E] embeddings of clouds [C, N, 3] (E = 0 without an encoder), a Scratch ensemble's members'
        side by side: the same encoder layout derives the same PointConv geometry from a cloud, so they share
        it."""
        if self.encoder is None:
            return points.new_zeros(len(points), 0)
        args = (points,) if geometry is None else (points, geometry)
        with torch.no_grad() if self.fixed else contextlib.nullcontext():
            embeddings = [self.encoder(*args)] + [
                m.encoder(*args) for m in self.extra if m.encoder is not None
            ]
        return embeddings[0] if len(embeddings) == 1 else torch.cat(embeddings, -1)

    def forward(
        self,
        points: torch.Tensor,
        extent: torch.Tensor,
        config: torch.Tensor,
        geometry: list[LayerGeometry] | None = None,
        cloud: torch.Tensor | None = None,
        embedding: torch.Tensor | None = None,
        near: torch.Tensor | None = None,
        per_member: bool = False,
    ) -> torch.Tensor:
        """Clouds points [C, N, 3] and extents [C, 3] (their size), attempts config [M, 14] -> success logits
        [M]; `cloud` [M] names each attempt's cloud (None: one attempt per cloud, M = C); `geometry`: a
        PointConv encoder's `LayerGeometry` of the clouds, or None; `embedding` [C, E]: the clouds' frozen
        embeddings, computed once (`data.embedding_cache`), in place of the encoder; `near` [M, K]: the
        attempts' `probe_distances`, computed once (`data.probe_cache`), without gradients in the config.
        `per_member`: each member's logits [M, members], which training weighs one by one so that each
        member learns as a net of its own would."""
        emb = self.embed(points, geometry) if embedding is None else embedding
        if per_member:
            return self._logits(emb, extent, config, cloud, points, near)
        return self.from_embedding(emb, extent, config, cloud, points, near)

    def from_embedding(
        self,
        emb: torch.Tensor,
        extent: torch.Tensor,
        config: torch.Tensor,
        cloud: torch.Tensor | None = None,
        points: torch.Tensor | None = None,
        near: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """Logits from clouds' embeddings [C, E], computed once when many configs are scored on one cloud;
        where the net has hand probes, the clouds' points [C, N, 3] too, or the attempts' probe distances
        `near` [M, K]. An ensemble's logit is its members' mean."""
        logits = self._logits(emb, extent, config, cloud, points, near)
        return logits[:, 0] if logits.shape[1] == 1 else logits.mean(1)

    def _logits(
        self,
        emb: torch.Tensor,
        extent: torch.Tensor,
        config: torch.Tensor,
        cloud: torch.Tensor | None,
        points: torch.Tensor | None,
        near: torch.Tensor | None,
    ) -> torch.Tensor:
        """[M, members] logits; the inputs are standardised and the probes featurised once for all."""
        if cloud is None:
            cloud = torch.arange(len(config), device=config.device)
        size = (extent[cloud] - self.extent_mean) / self.extent_std
        pose = (config - self.config_mean) / self.config_std
        hand = None
        if len(self.probes):
            if near is None:
                if points is None:
                    raise ValueError("a grasp net with hand probes needs the clouds' points")
                near = probe_distances(points[cloud], extent[cloud], config, self.probes)
            hand = probe_features(near.to(emb.dtype))
        members: list[nn.Module] = [self, *self.extra]
        chunks = (
            emb.chunk(len(members), -1) if len(members) > 1 and not self.shared else (emb,) * len(members)
        )
        return torch.stack(
            [self._member_logit(m, e, cloud, size, pose, hand) for m, e in zip(members, chunks, strict=True)],
            -1,
        )

    def _member_logit(
        self,
        member: nn.Module,
        emb: torch.Tensor,
        cloud: torch.Tensor,
        size: torch.Tensor,
        pose: torch.Tensor,
        hand: torch.Tensor | None,
    ) -> torch.Tensor:
        """[M] logits of one member (the net itself, or one of `extra`) from its own embeddings [C, E]."""
        if self.layout == "flat":  # every input side by side
            squeezed = emb if member.squeeze is None else member.squeeze(emb)
            parts = [squeezed[cloud], size, pose] + ([] if hand is None else [hand])
        else:
            parts = [member.cloud(torch.cat([emb[cloud], size], -1)), member.config(pose)]
            if hand is not None:
                parts.append(member.hand(hand))
        return member.head(torch.cat(parts, -1))[:, 0]

    def calibrated(self, logits: torch.Tensor) -> torch.Tensor:
        """The Platt-scaled logit: its sigmoid is the probability of success."""
        return self.platt[0] * logits + self.platt[1]

    def loss(self, logits: torch.Tensor, labels: torch.Tensor) -> torch.Tensor:
        """Binary cross-entropy with the classes weighed alike (`pos_weight`); of members' logits [M, members]
        (`member_logits`), the mean of each member's own."""
        if logits.dim() == 2:
            labels = labels[:, None].expand_as(logits)
        return F.binary_cross_entropy_with_logits(logits, labels, pos_weight=self.pos_weight)
