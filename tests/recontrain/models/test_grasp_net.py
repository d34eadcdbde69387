"""The grasp classifier: the classes weighed alike in its loss; the geometry-blind baseline sees no cloud; the
hand probes see the cloud from the palm, in metres, where the fingers close; the flat head takes every input
in one MLP, and a checkpoint of one head is not resumed as the other."""

from __future__ import annotations

import copy
from dataclasses import asdict
from pathlib import Path

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from recongen.robots import GRASP_REGION_CENTRE
from recontrain.models.factory import Architecture, architecture_of, build_network, layout_of
from recontrain.models.grasp_net import (
    PROBE_FAR,
    GraspNet,
    attempts_probe_distances,
    probe_distances,
    probe_features,
    probe_lattice,
    probe_points,
    rpy_matrix,
)


def test_balanced_loss_weighs_the_classes_alike() -> None:
    net = GraspNet(None)
    labels = torch.tensor([1.0, 0.0, 0.0, 0.0])
    net.set_statistics(torch.randn(4, 14), torch.rand(4, 3), labels)
    assert net.pos_weight.item() == 3.0  # three negatives per positive
    logits = torch.zeros(4)
    per = torch.nn.functional.binary_cross_entropy_with_logits(logits, labels, reduction="none")
    assert net.loss(logits, labels).item() == pytest.approx(
        ((per * torch.tensor([3.0, 1, 1, 1])).mean()).item()
    )


def test_the_geometry_blind_baseline_sees_no_cloud(tmp_path: Path) -> None:
    net = build_network("grasp-blind", tmp_path).eval()
    assert isinstance(net, GraspNet) and net.encoder is None and net.embedding_size == 0
    extent, config = torch.rand(5, 3), torch.randn(5, 14)
    a = net(torch.rand(5, 100, 3), extent, config)
    b = net(torch.rand(5, 100, 3) * 3, extent, config)  # other clouds of the same size
    assert torch.equal(a, b)
    assert not torch.equal(a, net(torch.rand(5, 100, 3), extent * 2, config))  # the size it does see


def test_probe_distances_are_metres_from_palm_fixed_points_to_the_cloud() -> None:
    rng = np.random.default_rng(0)
    metres = rng.uniform(-0.05, 0.05, (300, 3)) * [1.0, 0.6, 0.4]  # a cloud 10 cm long
    extent = np.ptp(metres, 0)
    scale = 1 / (1.03 * extent.max())  # the views stage's object frame
    cloud = (metres - (metres.max(0) + metres.min(0)) / 2) * scale
    rpy, palm = np.array([0.3, -0.7, 2.0]), np.array([0.1, -0.2, 0.05])  # object-frame units
    config = np.concatenate([palm, rpy, np.zeros(8)])
    probes = probe_lattice(3).double()
    got = probe_distances(torch.tensor(cloud)[None], torch.tensor(extent)[None], torch.tensor(config)[None],
                          probes)[0].numpy()  # fmt: skip
    at = palm + probes.numpy() @ Rotation.from_euler("xyz", rpy).as_matrix().T * scale  # [K, 3]
    want = np.linalg.norm(at[:, None] - cloud[None], axis=-1).min(1) / scale
    assert np.allclose(got, want, atol=1e-9)
    assert np.allclose(rpy_matrix(torch.tensor(rpy)).numpy(), Rotation.from_euler("xyz", rpy).as_matrix())
    twice = probe_distances(torch.tensor(cloud)[None], torch.tensor(2 * extent)[None],
                            torch.tensor(config)[None], probes)[0].numpy()  # fmt: skip
    assert not np.allclose(twice, got)  # the extent sets the scale: the same cloud of a larger object


def test_probe_distances_differentiated_through_the_nearest_point_match_the_plain_minimum() -> None:
    torch.manual_seed(1)
    points, extent = torch.rand(4, 200, 3).double() - 0.5, torch.rand(4, 3).double() * 0.1 + 0.05
    base = torch.cat([torch.rand(4, 3) - 0.5, torch.rand(4, 3) * 3, torch.zeros(4, 8)], 1).double()
    probes = probe_lattice(3, GRASP_REGION_CENTRE)
    config = base.clone().requires_grad_(True)
    near = probe_distances(points, extent, config, probes)  # the planner's path: a config with a gradient
    (grad,) = torch.autograd.grad(near.sum(), config)
    plain = base.clone().requires_grad_(True)
    at, scale = probe_points(extent, plain, probes)
    want = torch.cdist(at, points).amin(-1) / scale[:, None]  # amin's own backward
    (want_grad,) = torch.autograd.grad(want.sum(), plain)
    assert torch.allclose(near, want, rtol=0, atol=1e-12)
    assert torch.allclose(grad, want_grad, rtol=1e-9, atol=1e-12) and grad[:, :6].abs().min() > 0
    with torch.no_grad():  # without a gradient: the plain minimum itself, so cached training probes keep bits
        assert torch.equal(probe_distances(points, extent, base, probes), want.detach())


def test_probe_distances_of_many_attempts_match_one_pass_and_feed_the_hand_branch_in_range() -> None:
    torch.manual_seed(0)
    points, extent = torch.rand(7, 50, 3) - 0.5, torch.rand(7, 3) * 0.1 + 0.05
    config = torch.cat([torch.rand(7, 3) - 0.5, torch.rand(7, 3) * 3, torch.zeros(7, 8)], 1)
    whole = probe_distances(points, extent, config, probe_lattice(3, GRASP_REGION_CENTRE))
    chunked = attempts_probe_distances(points, extent, config, side=3, chunk=3)  # 3 + 3 + 1 attempts
    assert chunked.shape == (7, 27) and torch.allclose(chunked, whole) and not chunked.requires_grad
    assert attempts_probe_distances(points[:0], extent[:0], config[:0], side=3).shape == (0, 27)
    features = probe_features(torch.tensor([0.0, PROBE_FAR / 2, PROBE_FAR, 5 * PROBE_FAR]))
    assert torch.equal(features, torch.tensor([-1.0, 0.0, 1.0, 1.0]))  # far probes all read "nothing near"


def test_a_net_with_hand_probes_scores_the_palm_pose_against_the_cloud(tmp_path: Path) -> None:
    torch.manual_seed(0)
    net = build_network("grasp-pointsdf-scratch", tmp_path, Architecture(encoder_head="max", hand_probes=3))
    assert isinstance(net, GraspNet) and net.hand is not None and len(net.probes) == 27
    net.eval()
    points, extent = torch.rand(2, 1000, 3) - 0.5, torch.full((2, 3), 0.1)
    config = torch.zeros(4, 14, requires_grad=True)
    cloud = torch.tensor([0, 0, 1, 1])
    logits = net(points, extent, config, cloud=cloud)
    emb = net.embed(points)
    assert torch.allclose(net.from_embedding(emb, extent, config, cloud, points), logits)
    (grad,) = torch.autograd.grad(logits.sum(), config)
    assert grad[:, :6].abs().sum() > 0  # the palm pose moves the probes: the planner gets its gradient
    moved = points.clone()
    moved[1] += 0.3  # the second cloud moved off the palm: its attempts' scores change, the first's do not
    again = net(moved, extent, config, cloud=cloud)
    assert not torch.allclose(again[2:], logits[2:]) and torch.allclose(again[:2], logits[:2], atol=1e-6)
    with pytest.raises(ValueError, match="points"):
        net.from_embedding(emb, extent, config, cloud)


def test_the_probes_span_where_the_fingers_close_and_the_checkpoint_says_where(tmp_path: Path) -> None:
    lattice = probe_lattice(5, GRASP_REGION_CENTRE)
    lo, hi = lattice.min(0).values, lattice.max(0).values
    assert torch.allclose(lo, torch.tensor([-0.02, -0.08, 0.0])) and torch.allclose(
        hi, torch.tensor([0.14, 0.08, 0.16])
    )
    assert torch.allclose(probe_lattice(5).mean(0), torch.zeros(3), atol=1e-7)  # the palm-centred cube
    arch = Architecture(encoder_head="max", hand_probes=3, probe_centre=GRASP_REGION_CENTRE)
    net = build_network("grasp-pointsdf-scratch", tmp_path, arch)
    assert torch.allclose(net.probes, probe_lattice(3, GRASP_REGION_CENTRE))
    saved = {"architecture": asdict(arch)}
    assert architecture_of(saved) == arch
    old = {
        k: v for k, v in asdict(arch).items() if k != "probe_centre"
    }  # a checkpoint from before the centre
    assert architecture_of({"architecture": old}).probe_centre == (0.0, 0.0, 0.0)
    assert layout_of("grasp-pointsdf-scratch", arch) != layout_of(
        "grasp-pointsdf-scratch", architecture_of({"architecture": old})
    )
    listed = {**asdict(arch), "probe_centre": list(GRASP_REGION_CENTRE)}  # as JSON or TOML give it
    assert layout_of("grasp-pointsdf-fixed", architecture_of({"architecture": listed})) == layout_of(
        "grasp-pointsdf-fixed", arch
    )


def test_the_blind_baseline_gets_no_hand_probes(tmp_path: Path) -> None:
    net = build_network("grasp-blind", tmp_path, Architecture(hand_probes=5))
    assert isinstance(net, GraspNet) and net.hand is None and len(net.probes) == 0


def test_a_flat_head_sees_the_whole_pose_and_the_probes_in_one_mlp(tmp_path: Path) -> None:
    torch.manual_seed(0)
    arch = Architecture(encoder_head="max", hand_probes=3, grasp_head="flat")
    net = build_network("grasp-pointsdf-scratch", tmp_path, arch)
    assert isinstance(net, GraspNet) and net.cloud is None and net.config is None and net.hand is None
    assert net.squeeze is not None and net.squeeze[1][0].in_features == net.embedding_size
    assert net.head[0][0].in_features == 16 + 3 + 14 + 27  # squeezed embedding, extent, pose, probes
    net.eval()
    points, extent = torch.rand(2, 1000, 3) - 0.5, torch.full((2, 3), 0.1)
    config = (torch.randn(4, 14) * 0.1).requires_grad_()
    cloud = torch.tensor([0, 0, 1, 1])
    logits = net(points, extent, config, cloud=cloud)
    assert logits.shape == (4,) and torch.equal(
        logits, net(points, extent, config, cloud=cloud)
    )  # no dropout
    (grad,) = torch.autograd.grad(logits.sum(), config)
    assert (grad.abs() > 0).all()  # every pose number reaches the logit: the planner gets its gradient
    with pytest.raises(ValueError, match="points"):
        net.from_embedding(net.embed(points), extent, config, cloud)
    blind = build_network("grasp-blind", tmp_path, arch)
    assert isinstance(blind, GraspNet) and blind.layout == "flat" and blind.head[0][0].in_features == 17


def test_the_two_heads_are_layouts_a_checkpoint_must_match_to_resume(tmp_path: Path) -> None:
    flat, branched = Architecture(grasp_head="flat"), Architecture()
    for name in ("grasp-pointsdf-scratch", "grasp-pointsdf-fixed", "grasp-voxelcnn-fixed", "grasp-blind"):
        assert layout_of(name, flat) != layout_of(name, branched)
    assert layout_of("pointsdf", flat) == layout_of("pointsdf", branched)


@pytest.mark.parametrize("head", ["flat", "branched"])
def test_an_ensemble_averages_members_whose_first_starts_as_a_net_of_one(tmp_path: Path, head: str) -> None:
    arch = Architecture(hand_probes=2, grasp_head=head)  # type: ignore[arg-type]
    torch.manual_seed(0)
    single = build_network("grasp-voxelcnn-scratch", tmp_path, arch).eval()
    torch.manual_seed(0)
    ensemble = build_network("grasp-voxelcnn-scratch", tmp_path, Architecture(**{**asdict(arch),
                             "grasp_members": 3})).eval()  # fmt: skip
    assert ensemble.members == 3 and ensemble.embedding_size == 3 * single.embedding_size
    own = ensemble.state_dict()
    for key, value in single.state_dict().items():
        assert torch.equal(own[key], value), key  # the first member: the single net's initial weights
    w = "encoder.convs.0.0.weight"
    assert not torch.equal(own[w], own[f"extra.0.{w}"]) and not torch.equal(
        own[f"extra.0.{w}"], own[f"extra.1.{w}"]
    )

    points, extent = torch.rand(2, 300, 3) - 0.5, torch.rand(2, 3) * 0.1 + 0.05
    config, cloud = torch.randn(5, 14), torch.tensor([0, 0, 1, 1, 1])
    with torch.no_grad():
        members = ensemble(points, extent, config, cloud=cloud, per_member=True)
        assert members.shape == (5, 3)
        torch.testing.assert_close(ensemble(points, extent, config, cloud=cloud), members.mean(1))
        torch.testing.assert_close(members[:, 0], single(points, extent, config, cloud=cloud))
        assert not torch.allclose(members[:, 0], members[:, 1])

    # each member learns from its own logits: the loss is the mean of theirs, and every member has gradients
    labels = torch.tensor([1.0, 0.0, 0.0, 1.0, 0.0])
    ensemble.set_statistics(config, extent[cloud], labels)
    ensemble.train()
    logits = ensemble(points, extent, config, cloud=cloud, per_member=True)
    loss = ensemble.loss(logits, labels)
    each = [ensemble.loss(logits[:, m], labels) for m in range(3)]
    assert loss.item() == pytest.approx(sum(x.item() for x in each) / 3)
    loss.backward()
    for prefix in ("encoder.", "extra.0.encoder.", "extra.1.head."):
        grads = [p.grad for k, p in ensemble.named_parameters() if k.startswith(prefix)]
        assert grads and all(g is not None and g.abs().sum() > 0 for g in grads), prefix


@pytest.mark.parametrize("encoder", ["fixed", "blind"])
def test_a_fixed_or_blind_ensemble_shares_one_embedding_among_heads_of_their_own(
    tmp_path: Path, encoder: str
) -> None:
    frozen = build_network("grasp-voxelcnn-scratch", tmp_path).encoder if encoder == "fixed" else None

    def net(members: int) -> GraspNet:
        torch.manual_seed(0)
        enc = copy.deepcopy(frozen)
        return GraspNet(enc, fixed=enc is not None, probes=2 if enc else 0, head="flat", members=members)

    single, ensemble = net(1).eval(), net(3).eval()
    assert ensemble.members == 3 and ensemble.embedding_size == single.embedding_size  # one embedding
    own = ensemble.state_dict()
    for key, value in single.state_dict().items():
        assert torch.equal(own[key], value), key  # the first member: the single net's initial weights
    assert not any(k.startswith("extra.") and ".encoder." in k for k in own)  # no encoder of their own
    assert not torch.equal(own["head.0.0.weight"], own["extra.0.head.0.0.weight"])

    points, extent = torch.rand(2, 300, 3) - 0.5, torch.rand(2, 3) * 0.1 + 0.05
    config, cloud = torch.randn(5, 14), torch.tensor([0, 0, 1, 1, 1])
    with torch.no_grad():
        emb = ensemble.embed(points)
        assert emb.shape == (2, single.embedding_size)
        members = ensemble(points, extent, config, cloud=cloud, per_member=True)
        assert members.shape == (5, 3) and not torch.allclose(members[:, 0], members[:, 1])
        torch.testing.assert_close(members[:, 0], single(points, extent, config, cloud=cloud))
        # the planner's and the embedding cache's way: the one embedding, given
        mean = ensemble.from_embedding(emb, extent, config, cloud, points)
        torch.testing.assert_close(mean, members.mean(1))

    labels = torch.tensor([1.0, 0.0, 0.0, 1.0, 0.0])
    ensemble.set_statistics(config, extent[cloud], labels)
    ensemble.train()
    ensemble.loss(ensemble(points, extent, config, cloud=cloud, per_member=True), labels).backward()
    for m in ("", "extra.0.", "extra.1."):
        grads = [p.grad for k, p in ensemble.named_parameters() if k.startswith(f"{m}head.")]
        assert grads and all(g is not None and g.abs().sum() > 0 for g in grads), m  # every head learns
    assert all(p.grad is None for k, p in ensemble.named_parameters() if k.startswith("encoder."))


def test_a_scratch_ensemble_needs_an_encoder_for_each_member(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="encoder of its own"):
        GraspNet(build_network("grasp-voxelcnn-scratch", tmp_path).encoder, members=2)
    for name in ("grasp-voxelcnn-scratch", "grasp-pointsdf-fixed", "grasp-blind"):
        assert layout_of(name, Architecture(grasp_members=3)) != layout_of(
            name, Architecture()
        )  # a checkpoint of one net is not resumed as an ensemble
    assert architecture_of({"architecture": {}}).grasp_members == 1  # checkpoints of before: one net
