"""The networks by name: building each one (a `fixed` grasp net with its reconstruction model's trained
encoder), and the layout choices a checkpoint records so it can be rebuilt to load."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
from torch import nn

from recontrain.models.grasp_net import GraspHead, GraspNet
from recontrain.models.pointconv import EncoderHead, PointConvEncoder
from recontrain.models.pointsdf import PointSDF
from recontrain.models.voxelcnn import VoxelCNN, VoxelEncoder

NETWORKS = (
    "pointsdf",
    "voxelcnn",
    "grasp-pointsdf-scratch",
    "grasp-pointsdf-fixed",
    "grasp-voxelcnn-scratch",
    "grasp-voxelcnn-fixed",
    "grasp-blind",
)


ENCODER_OF = {"grasp-pointsdf-fixed": "pointsdf", "grasp-voxelcnn-fixed": "voxelcnn"}
"""The reconstruction model whose trained encoder a `fixed` grasp net loads and freezes."""


@dataclass(frozen=True)
class Architecture:
    """Choices in the networks' layout that a checkpoint records, so that it can be rebuilt to load."""

    encoder_head: EncoderHead = "flatten"
    """How the PointConv encoder pools its last 36 centroids ('flatten': the authors'; `PointConvEncoder`)."""
    query_dropout: float = 0.2
    """Dropout in PointSDF's query branch (the authors: 0.2)."""
    local_neighbours: int = 0
    """Cloud points nearest each query that PointSDF's query branch sees (0: the authors', none)."""
    hand_probes: int = 0
    """Side of the palm-frame probe lattice of the grasp nets with an encoder (0: the authors', none;
    `GraspNet`)."""
    grasp_head: GraspHead = "branched"
    """The grasp nets' head, the blind baseline's too ('branched': the authors'; `GraspNet`)."""
    probe_centre: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """The probe lattice's centre in the palm frame, metres: the palm itself in checkpoints from before it
    was recorded, `recongen.robots.GRASP_REGION_CENTRE` as the pipelines train them now."""
    grasp_members: int = 1
    """Members of a Scratch grasp net's ensemble, each with its own encoder and head, their logits averaged
    (1: one net, the authors'; `GraspNet`)."""


AUTHORS_ARCHITECTURE = Architecture()


class LayoutMismatch(ValueError):
    """A checkpoint to resume from was trained in another layout than the one asked for."""


def same_state(a: dict[str, torch.Tensor], b: dict[str, torch.Tensor]) -> bool:
    """Whether two state dicts hold the same tensors under the same names, to the bit."""
    return a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


def layout_of(name: str, arch: Architecture) -> tuple[Any, ...]:
    """The parts of `arch` that shape network `name` (a fixed net's encoder comes from its checkpoint)."""
    if name == "pointsdf":
        return arch.encoder_head, arch.query_dropout, arch.local_neighbours
    probes = (arch.hand_probes, tuple(arch.probe_centre) if arch.hand_probes else None)
    if name == "grasp-pointsdf-scratch":
        return arch.encoder_head, *probes, arch.grasp_head, arch.grasp_members
    if name == "grasp-blind":
        return arch.grasp_head, arch.grasp_members
    return (*probes, arch.grasp_head, arch.grasp_members) if name.startswith("grasp-") else ()


def architecture_of(checkpoint: dict[str, Any]) -> Architecture:
    """The layout a checkpoint was trained with (the authors' for one saved before layouts were recorded)."""
    saved = dict(checkpoint.get("architecture", {}))
    if "probe_centre" in saved:
        saved["probe_centre"] = tuple(float(x) for x in saved["probe_centre"])
    return Architecture(**saved)


def build_network(name: str, models_dir: Path, arch: Architecture = AUTHORS_ARCHITECTURE) -> nn.Module:
    """A fresh network; `fixed` grasp nets get the trained encoder of their reconstruction model (in that
    model's layout, whatever `arch` says)."""
    if name == "pointsdf":
        return PointSDF(PointConvEncoder(head=arch.encoder_head), arch.query_dropout, arch.local_neighbours)
    if name == "voxelcnn":
        return VoxelCNN()
    if name == "grasp-blind":  # the grasp configuration and the cloud's extent alone
        return GraspNet(None, head=arch.grasp_head, members=arch.grasp_members)
    # the grasp net's own, not its encoder's checkpoint's
    probes, head, centre, members = arch.hand_probes, arch.grasp_head, arch.probe_centre, arch.grasp_members
    checkpoint: dict[str, Any] = {}
    if name in ENCODER_OF:
        best = models_dir / ENCODER_OF[name] / "best.pt"
        if not best.is_file():
            raise FileNotFoundError(f"{name} needs a trained {ENCODER_OF[name]}: train it first")
        checkpoint = torch.load(best, map_location="cpu", weights_only=True)
        arch = architecture_of(checkpoint)

    def new_encoder() -> nn.Module:
        return PointConvEncoder(head=arch.encoder_head) if "pointsdf" in name else VoxelEncoder()

    encoder = new_encoder()
    if checkpoint:
        state = checkpoint["model"]
        encoder.load_state_dict(
            {k[len("encoder.") :]: v for k, v in state.items() if k.startswith("encoder.")}
        )
        return GraspNet(encoder, fixed=True, probes=probes, head=head, probe_centre=centre, members=members)
    return GraspNet(encoder, probes=probes, head=head, probe_centre=centre, members=members,
                    new_encoder=new_encoder)  # fmt: skip
