"""Every model learns one small batch; fixed encoders stay fixed; the prior matches scikit-learn."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from recontrain.models.grasp_net import GraspNet
from recontrain.models.pointconv import LayerSpec, PointConvEncoder, gather, knn
from recontrain.models.pointsdf import PointSDF, repeats
from recontrain.models.prior import TorchPrior, fit_prior
from recontrain.models.voxelcnn import VoxelCNN
from recontrain.training.batch_norm import recalibrate_batch_norm

SMALL = (LayerSpec(64, 0.05, (16, 16, 32), k=8), LayerSpec(16, 0.1, (32, 32, 64), k=8))


def sphere_batch(b: int = 4, n: int = 256, q: int = 128, seed: int = 0):  # type: ignore[no-untyped-def]
    g = torch.Generator().manual_seed(seed)
    radius = 0.2 + 0.2 * torch.rand(b, 1, 1, generator=g)
    d = torch.randn(b, n, 3, generator=g)
    points = d / d.norm(dim=-1, keepdim=True) * radius
    queries = torch.rand(b, q, 3, generator=g) - 0.5
    sdf = queries.norm(dim=-1) - radius[:, :, 0]
    return points, queries, sdf


def fit(model: torch.nn.Module, loss_fn, steps: int, lr: float = 1e-3) -> tuple[float, float]:  # type: ignore[no-untyped-def]
    opt = torch.optim.Adam([p for p in model.parameters() if p.requires_grad], lr=lr)
    model.train()
    first = last = 0.0
    for step in range(steps):
        opt.zero_grad()
        loss = loss_fn()
        loss.backward()
        opt.step()
        first = loss.item() if step == 0 else first
        last = loss.item()
    return first, last


def sphere_queries(radius: torch.Tensor, q: int, g: torch.Generator) -> tuple[torch.Tensor, torch.Tensor]:
    """q queries per sphere within about 0.05 of its surface, q uniform in the unit box, and their SDF."""
    b = radius.shape[0]
    d = torch.randn(b, q, 3, generator=g)
    near = d / d.norm(dim=-1, keepdim=True) * (radius + 0.05 * torch.randn(b, q, 1, generator=g))
    x = torch.cat([near, torch.rand(b, q, 3, generator=g) - 0.5], dim=1)
    return x, x.norm(dim=-1) - radius[:, :, 0]


def fit_spheres(local: int, seed: int = 0, steps: int = 150) -> tuple[float, float, float]:
    """PointSDF fitted to four spheres' SDFs on fresh queries every step (so it must learn the field between
    samples, not memorise them), the rate annealed along a cosine; returns the training loss's fall (first /
    last), and at unseen queries within 0.1 of the surfaces the median cosine of the SDF's gradient to the
    radial direction and the fraction of gradients pointing outward."""
    torch.manual_seed(seed)
    g = torch.Generator().manual_seed(seed)
    model = PointSDF(PointConvEncoder(SMALL, embedding=32), dropout=0.0, local_neighbours=local)
    points, _, _ = sphere_batch(seed=seed)
    radius = points.norm(dim=-1)[:, :1, None]
    opt = torch.optim.Adam(model.parameters(), lr=1e-3)
    sched = torch.optim.lr_scheduler.LambdaLR(opt, lambda s: 0.5 * (1 + math.cos(math.pi * s / steps)))
    losses = []
    model.train()
    for _ in range(steps):
        x, y = sphere_queries(radius, 64, g)
        opt.zero_grad()
        loss = F.mse_loss(model(points, x), y)
        loss.backward()
        opt.step()
        sched.step()
        losses.append(loss.item())
    batches = [{"points": points, "queries": sphere_queries(radius, 64, g)[0]} for _ in range(4)]
    recalibrate_batch_norm("pointsdf", model, batches, torch.device("cpu"), len(batches))  # type: ignore[arg-type]
    x, y = sphere_queries(radius, 256, g)
    near = x[:, :256].clone().requires_grad_(True)
    (grad,) = torch.autograd.grad(model(points, near).sum(), near)
    radial = near.detach() / near.detach().norm(dim=-1, keepdim=True)
    cosine = F.cosine_similarity(grad, radial, dim=-1)[y[:, :256].abs() < 0.1]
    return losses[0] / losses[-1], cosine.median().item(), (cosine > 0).float().mean().item()


@pytest.mark.parametrize("local", [0, 8], ids=["authors", "local"])
def test_pointsdf_fits_spheres_and_its_gradient_points_outward(local: int) -> None:
    """The margins were measured over seeds and CPU settings (docs/experiments.md, "Test margins")."""
    fall, median_cosine, outward = fit_spheres(local)
    assert fall > 20
    assert median_cosine > 0.8
    assert outward > 0.9  # the SDF grows outward almost everywhere


def test_local_features_see_the_cloud_near_the_query_only() -> None:
    torch.manual_seed(0)
    model = PointSDF(PointConvEncoder(SMALL, embedding=32), dropout=0.0, local_neighbours=8).eval()
    points, queries, _ = sphere_batch(b=1)
    moved = points.clone()
    far = points[0, :, 0].argsort()[:16]  # the 16 points farthest along -x
    moved[0, far] *= 0.5
    probe = torch.tensor([[[0.5, 0.0, 0.0]]])  # on the +x side, far from the moved points
    with torch.no_grad():
        f, g = model.local(points, probe), model.local(moved, probe)
        near = model.local(points, points[:, far[:1]])
        near_moved = model.local(moved, points[:, far[:1]])
    assert torch.equal(f, g)  # only the query's own neighbourhood shapes its local features
    assert not torch.allclose(near, near_moved)
    shuffled = points[:, torch.randperm(points.shape[1])]
    assert torch.allclose(model.local(shuffled, queries), model.local(points, queries), atol=1e-6)
    doubled = torch.cat([points, points], dim=1)  # drawn with replacement: every point twice
    assert torch.allclose(model.local(doubled, queries), model.local(points, queries), atol=1e-6)


def test_voxelcnn_overfits() -> None:
    torch.manual_seed(0)
    model = VoxelCNN()
    points, _, _ = sphere_batch(b=2)
    radius = points.norm(dim=-1).amax(1)
    centres = (torch.stack(torch.meshgrid(*[torch.arange(32)] * 3, indexing="ij"), -1) - 15.5) / 26
    target = (
        centres.norm(dim=-1)[None] < radius[:, None, None, None]
    ).float()  # the filled solid, as in training
    first, last = fit(model, lambda: F.binary_cross_entropy_with_logits(model(points), target), 200, lr=1e-2)
    assert last < first / 10


def grasp_batch(b: int = 16):  # type: ignore[no-untyped-def]
    g = torch.Generator().manual_seed(1)
    points, _, _ = sphere_batch(b=b)
    extent = points.amax(1) - points.amin(1)
    config = torch.randn(b, 14, generator=g)
    labels = (config[:, 0] > 0).float()
    return points, extent, config, labels


def test_grasp_net_overfits_scratch_and_fixed_leaves_the_encoder_alone() -> None:
    torch.manual_seed(0)
    points, extent, config, labels = grasp_batch()
    scratch = GraspNet(PointConvEncoder(SMALL, embedding=32))
    before = {k: v.clone() for k, v in scratch.encoder.state_dict().items()}
    first, last = fit(
        scratch, lambda: F.binary_cross_entropy_with_logits(scratch(points, extent, config), labels), 150
    )
    assert last < first / 10
    assert any(not torch.equal(before[k], v) for k, v in scratch.encoder.state_dict().items())

    fixed = GraspNet(PointConvEncoder(SMALL, embedding=32), fixed=True)
    frozen = {k: v.clone() for k, v in fixed.encoder.state_dict().items()}
    first, last = fit(
        fixed, lambda: F.binary_cross_entropy_with_logits(fixed(points, extent, config), labels), 150
    )
    assert last < first / 10
    assert all(torch.equal(frozen[k], v) for k, v in fixed.encoder.state_dict().items())  # running stats too
    assert all(p.grad is None for p in fixed.encoder.parameters())


def test_prior_log_density_matches_scikit_learn_and_has_gradients() -> None:
    rng = np.random.default_rng(0)
    configs = np.vstack([rng.normal(0, 1, (300, 14)), rng.normal(3, 0.5, (200, 14))])
    gmm = fit_prior(configs)
    prior = TorchPrior(gmm)
    q = torch.tensor(configs[:20], dtype=torch.float64, requires_grad=True)
    log_g = prior(q)
    np.testing.assert_allclose(log_g.detach().numpy(), gmm.score_samples(configs[:20]), rtol=1e-9, atol=1e-9)
    (grad,) = torch.autograd.grad(log_g.sum(), q)
    assert torch.isfinite(grad).all() and grad.abs().sum() > 0


def test_prior_saved_by_the_train_job_loads_with_the_same_density(tmp_path: Path) -> None:
    rng = np.random.default_rng(1)
    configs = np.vstack([rng.normal(0, 1, (300, 14)), rng.normal(3, 0.5, (200, 14))])
    gmm = fit_prior(configs)
    path = tmp_path / "prior.npz"
    np.savez(path, weights=gmm.weights_, means=gmm.means_, covariances=gmm.covariances_, side_component=1)
    prior = TorchPrior.load(path)
    assert prior.side_component == 1
    q = torch.tensor(configs[:10])
    np.testing.assert_allclose(prior(q).numpy(), gmm.score_samples(configs[:10]), rtol=1e-9, atol=1e-9)
    assert prior.peak() >= prior(q).max().item()  # the means are the densest of these points
    draws = prior.sample(1, 500, np.random.default_rng(0))
    assert np.allclose(draws.mean(0), gmm.means_[1], atol=0.1)
    mixture = prior.sample(None, 2000, np.random.default_rng(0))  # both components, in their weights
    assert len(mixture) == 2000
    near = np.argmin(np.linalg.norm(mixture[:, None] - gmm.means_[None], axis=2), axis=1)
    assert np.allclose(np.bincount(near, minlength=2) / 2000, gmm.weights_, atol=0.04)


def test_pointsdf_takes_the_embedding_once_per_cloud_as_if_concatenated_to_each_query() -> None:
    torch.manual_seed(0)
    net = PointSDF(PointConvEncoder(SMALL, embedding=32), dropout=0.0, local_neighbours=4).eval()
    points, queries, _ = sphere_batch(b=3, q=20)
    with torch.no_grad():
        emb = net.encoder(points)
        x = torch.cat([queries, net.local(points, queries)], dim=-1)
        z = torch.cat([emb[:, None].expand(3, 20, -1), net.query(x)], dim=-1).reshape(60, -1)
        h = net.first(z)
        expected = torch.tanh(net.out(net.second(torch.cat([h, z], dim=-1)))).reshape(3, 20)
        torch.testing.assert_close(net.decode(emb, points, queries), expected, atol=1e-5, rtol=1e-5)


def test_local_features_equal_their_mlp_then_max_over_the_neighbours_and_its_gradient() -> None:
    torch.manual_seed(0)
    near = PointSDF(PointConvEncoder(SMALL, embedding=32), dropout=0.0, local_neighbours=6).local.near
    points, queries, _ = sphere_batch(b=2, q=30)
    points = torch.cat([points, points[:, :3]], dim=1)  # repeated points, as a view drawn with replacement
    queries.requires_grad_()
    rep = repeats(points)
    idx = knn(queries, points, 6, last=rep)
    rel = gather(points, idx) - queries[:, :, None]
    expected = near.mlp(torch.cat([rel, rel.norm(dim=-1, keepdim=True)], dim=-1)).amax(2)
    (want,) = torch.autograd.grad(expected.square().sum(), queries)
    got = near(points, queries, rep)
    (grad,) = torch.autograd.grad(got.square().sum(), queries)
    torch.testing.assert_close(got, expected, atol=1e-6, rtol=1e-6)
    torch.testing.assert_close(grad, want, atol=1e-5, rtol=1e-5)


def test_pointsdf_for_planning_decodes_the_same_sdf_and_gradient_without_its_batch_norms() -> None:
    torch.manual_seed(0)
    net = PointSDF(PointConvEncoder(SMALL, embedding=32), dropout=0.0, local_neighbours=4)
    for m in net.modules():  # statistics and affine terms far from a fresh layer's, so folding shows
        if isinstance(m, torch.nn.BatchNorm1d):
            m.running_mean.uniform_(-1, 1), m.running_var.uniform_(0.2, 3)
            torch.nn.init.uniform_(m.weight, 0.5, 2), torch.nn.init.uniform_(m.bias, -0.5, 0.5)
    net.eval()
    frozen = net.for_planning()
    assert not frozen.training and not any(p.requires_grad for p in frozen.parameters())
    assert not any(
        isinstance(m, torch.nn.BatchNorm1d) for m in [*frozen.first.modules(), *frozen.second.modules()]
    )
    assert any(isinstance(m, torch.nn.BatchNorm1d) for m in net.first.modules())  # the net itself is kept
    points, queries, _ = sphere_batch(b=2, q=30)
    with torch.no_grad():
        emb = net.encoder(points)
    values = []
    for model in (net, frozen):
        q = queries.clone().requires_grad_(True)
        sdf = model.decode(emb, points, q)
        (grad,) = torch.autograd.grad(sdf.sum(), q)
        values.append((sdf.detach(), grad))
    torch.testing.assert_close(values[1][0], values[0][0], atol=1e-5, rtol=1e-4)
    torch.testing.assert_close(values[1][1], values[0][1], atol=1e-4, rtol=1e-3)
