import pytest
import torch
import torch.nn.functional as F
from torch import nn

from recontrain.models.pointconv import LayerSpec, PointConvEncoder
from recontrain.models.pointsdf import PointSDF
from recontrain.models.tall_linear import plain_weight_gradients, tall_linear


def _grads(linear: nn.Linear, x: torch.Tensor, bias: bool, plain: bool) -> list[torch.Tensor | None]:
    linear.zero_grad()
    x = x.detach().clone().requires_grad_(x.requires_grad)
    out = F.linear(x, linear.weight, linear.bias if bias else None) if plain else tall_linear(linear, x, bias)
    (out * torch.linspace(-1, 1, out.numel()).reshape(out.shape)).sum().backward()
    grads = [linear.weight.grad, linear.bias.grad]
    return [out.detach(), x.grad, *(None if g is None else g.clone() for g in grads)]


SHAPES = [(3, 32, True, True), (4, 64, False, True), (6, 32, True, False), (67, 64, True, True)]


@pytest.mark.parametrize("c_in, c_out, bias, input_grad", SHAPES)
def test_values_and_gradients_are_those_of_linear(
    c_in: int, c_out: int, bias: bool, input_grad: bool
) -> None:
    torch.manual_seed(0)
    linear = nn.Linear(c_in, c_out)
    x = torch.randn(5000, c_in).requires_grad_(input_grad)
    ours, plain = _grads(linear, x, bias, False), _grads(linear, x, bias, True)
    for a, b in zip(ours, plain, strict=True):
        if b is None:
            assert a is None
        else:
            torch.testing.assert_close(a, b, rtol=1e-4, atol=1e-4)  # sums of 5,000 float32 terms
    assert (ours[1] is None) == (not input_grad)
    assert (ours[3] is None) == (not bias)


def test_under_autocast_it_is_the_plain_linear_to_the_bit() -> None:
    torch.manual_seed(0)
    linear, x = nn.Linear(3, 32), torch.randn(4000, 3)
    with torch.autocast("cpu", torch.bfloat16):
        ours, plain = _grads(linear, x, True, False), _grads(linear, x, True, True)
    assert ours[0].dtype == torch.bfloat16
    for a, b in zip(ours, plain, strict=True):
        assert (b is None and a is None) or torch.equal(a, b)


def test_a_frozen_weight_keeps_the_plain_linear_to_the_bit() -> None:
    torch.manual_seed(0)
    linear, x = nn.Linear(4, 64).requires_grad_(False), torch.randn(4000, 4).requires_grad_(True)
    ours, plain = _grads(linear, x, False, False), _grads(linear, x, False, True)
    assert torch.equal(ours[0], plain[0]) and torch.equal(ours[1], plain[1])


def test_pointsdf_steps_agree_with_the_plain_weight_gradients() -> None:
    torch.manual_seed(0)
    net = PointSDF(PointConvEncoder((LayerSpec(64, 0.05, (16, 16, 32), k=8),), embedding=32), 0.0, 8)
    points, queries = torch.rand(2, 200, 3) - 0.5, torch.rand(2, 64, 3) - 0.5

    def grads() -> dict[str, torch.Tensor]:
        net.zero_grad()
        net(points, queries).square().sum().backward()
        return {n: p.grad.clone() for n, p in net.named_parameters() if p.grad is not None}

    ours = grads()
    with plain_weight_gradients():
        plain = grads()
    assert ours.keys() == plain.keys()
    for name in plain:
        scale = plain[name].abs().max().item()  # batch norm over 2 clouds makes some gradients large
        torch.testing.assert_close(ours[name], plain[name], rtol=1e-4, atol=1e-5 * scale, msg=name)
