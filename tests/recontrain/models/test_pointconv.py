import numpy as np
import pytest
import torch

from recontrain.models.pointconv import (
    LayerSpec,
    PointConvEncoder,
    PointwiseMLP,
    farthest_point_sample,
    gather,
    group_density,
    knn,
)

SMALL = (LayerSpec(64, 0.05, (16, 16, 32), k=8), LayerSpec(16, 0.1, (32, 32, 64), k=8))


def cloud(b: int = 2, n: int = 300, seed: int = 0) -> torch.Tensor:
    return torch.rand(b, n, 3, generator=torch.Generator().manual_seed(seed)) - 0.5


def test_paper_sized_encoder_shapes() -> None:
    enc = PointConvEncoder().eval()
    assert enc(cloud(2, 1000)).shape == (2, 256)
    assert [layer.spec.npoint for layer in enc.layers] == [512, 256, 64, 36]
    assert [layer.spec.mlp[-1] for layer in enc.layers] == [64, 64, 256, 512]


def test_output_does_not_depend_on_the_order_of_the_points() -> None:
    torch.manual_seed(0)
    enc = PointConvEncoder(SMALL, embedding=32).eval()
    x = cloud()
    perm = torch.randperm(x.shape[1])
    torch.testing.assert_close(enc(x), enc(x[:, perm]), atol=1e-5, rtol=1e-5)


def test_farthest_points_are_spread_and_knn_is_nearest() -> None:
    x = cloud(1, 500)
    idx = farthest_point_sample(x, 32)
    assert len(set(idx[0].tolist())) == 32
    picked = x[0, idx[0]]
    d = torch.cdist(picked, picked) + torch.eye(32) * 10
    random = x[0, :32]
    assert d.min() > (torch.cdist(random, random) + torch.eye(32) * 10).min()
    nn_idx = knn(x, x, 5)[0]
    brute = np.argsort(torch.cdist(x[0], x[0]).numpy(), axis=1)[:, :5]
    assert (np.sort(nn_idx.numpy(), 1) == np.sort(brute, 1)).mean() > 0.999


def test_density_is_over_the_neighbourhood() -> None:
    g = torch.Generator().manual_seed(3)
    rel = torch.rand(1, 4, 8, 3, generator=g) * 0.2  # 4 centroids' neighbourhoods of 8 points
    bw = 0.05
    got = group_density(rel, bw).numpy()
    pts = rel.numpy()
    for s in range(4):
        for j in (0, 5):
            d2 = ((pts[0, s] - pts[0, s, j]) ** 2).sum(-1)  # over the 8 members of this neighbourhood only
            want = (np.exp(-d2 / (2 * bw)) / np.sqrt(2 * np.pi * bw)).mean()
            assert abs(got[0, s, j] - want) < 1e-5
    moved = rel.clone()
    moved[0, 1] += 0.3  # another neighbourhood moves: this one's densities stay
    torch.testing.assert_close(group_density(moved, bw)[0, 0], group_density(rel, bw)[0, 0])


def test_gather() -> None:
    x = torch.arange(24, dtype=torch.float32).reshape(2, 4, 3)
    idx = torch.tensor([[[3, 0]], [[1, 1]]])
    assert gather(x, idx).shape == (2, 1, 2, 3)
    assert gather(x, idx)[1, 0, 0].tolist() == [15.0, 16.0, 17.0]


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")
def test_cpu_and_cuda_agree() -> None:
    torch.manual_seed(0)
    enc = PointConvEncoder().eval()
    x = cloud(2, 1000)
    on_cpu = enc(x)
    on_gpu = enc.cuda()(x.cuda()).cpu()
    torch.testing.assert_close(on_cpu, on_gpu, atol=1e-4, rtol=1e-3)


def test_pointwise_layers_are_a_1x1_convolution_and_load_its_weights() -> None:
    torch.manual_seed(0)
    mlp = PointwiseMLP([5, 8, 4]).eval()
    x = torch.randn(2, 7, 3, 5)  # [B, S, K, C]
    conv = torch.nn.Sequential(
        torch.nn.Conv2d(5, 8, 1), torch.nn.BatchNorm2d(8), torch.nn.ReLU(),
        torch.nn.Conv2d(8, 4, 1), torch.nn.BatchNorm2d(4), torch.nn.ReLU(),
    ).eval()  # fmt: skip
    for m in conv.modules():
        if isinstance(m, torch.nn.BatchNorm2d):  # statistics other than the defaults, so they are compared
            m.running_mean.uniform_(-0.5, 0.5)
            m.running_var.uniform_(0.5, 2.0)
    mlp.load_state_dict(conv.state_dict())  # a checkpoint written with 1x1 Conv2d layers
    expected = conv(x.permute(0, 3, 1, 2)).permute(0, 2, 3, 1)
    torch.testing.assert_close(mlp(x), expected, atol=1e-6, rtol=1e-5)
