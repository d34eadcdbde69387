"""nn.Linear over many rows of few channels (PointConv's and the local features' pointwise layers), with
its weight gradient formed as (x^T g)^T rather than g^T x.

The two are the same sums. In float32, MKL's kernel for g^T x [C_out, M] x [M, C_in] is 3-8 times slower
than for x^T g when C_in is a few channels and M is 10^5 rows (a [32, 262144] x [262144, 3] product: 29 ms
against 5 ms on a Zen 4), and PointConv's first layers are exactly that (docs/experiments.md, "Float32
weight gradients of the pointwise layers"). Under autocast the plain F.linear runs: oneDNN's bfloat16
kernels have no such gap, and bfloat16 training keeps its results to the bit.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator

import torch
import torch.nn.functional as F
from torch import nn

_enabled = True


class _TallLinear(torch.autograd.Function):
    @staticmethod
    def forward(ctx, x: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor | None) -> torch.Tensor:  # type: ignore[override]
        ctx.save_for_backward(x, weight)
        ctx.has_bias = bias is not None
        return F.linear(x, weight, bias)

    @staticmethod
    def backward(ctx, grad: torch.Tensor) -> tuple[torch.Tensor | None, ...]:  # type: ignore[override]
        x, weight = ctx.saved_tensors
        need_x, need_w, need_b = ctx.needs_input_grad
        grad_x = grad @ weight if need_x else None
        grad_w = (x.t() @ grad).t() if need_w else None
        grad_b = grad.sum(0) if ctx.has_bias and need_b else None
        return grad_x, grad_w, grad_b


def tall_linear(linear: nn.Linear, x: torch.Tensor, bias: bool = True) -> torch.Tensor:
    """`linear(x)` for rows x [M, C_in] (without the bias where `bias` is False), its weight gradient as
    (x^T g)^T where the weight takes one in float32 and no autocast runs; elsewhere plain F.linear."""
    b = linear.bias if bias else None
    # a frozen weight (the planner's decodes, asked for the SDF's gradient in the queries) has no gradient
    # to speed up: it keeps the plain form, and its values to the bit
    takes_gradient = torch.is_grad_enabled() and linear.weight.requires_grad
    plain = (
        not _enabled
        or not takes_gradient
        or x.dim() != 2
        or x.dtype != torch.float32
        or torch.is_autocast_enabled(x.device.type)
    )
    if plain:
        return F.linear(x, linear.weight, b)
    return _TallLinear.apply(x, linear.weight, b)


@contextlib.contextmanager
def plain_weight_gradients() -> Iterator[None]:
    """Within: every `tall_linear` is the plain F.linear (the benchmark's baseline)."""
    global _enabled
    before, _enabled = _enabled, False
    try:
        yield
    finally:
        _enabled = before
