"""Training throughput on this CPU: PointSDF samples per second (batch 16, 1000 points, 256 SDF points per
view) with PointConv's density over each neighbourhood against the same encoder with density over all N points
(the public PyTorch port's way), in one run; the same step under bfloat16 autocast wherever oneDNN runs it
(`DNNL_MAX_CPU_ISA=AVX512_CORE` shows an AVX512 CPU without bfloat16 instructions); the quickstart's PointSDF
step (max head, 16 local neighbours, 512 SDF points) with the encoder's geometry cached
(`recontrain/data/geometry_cache.py`) against recomputed every step; in float32, the pointwise layers' weight
gradients as training forms them (`recontrain/models/tall_linear.py`) against plain F.linear's, interleaved;
and the grasp net and VoxelCNN.

Target (issue 5): the neighbourhood version at least 3x faster.

    python benchmarks/train.py [--steps 3] [--rounds 16]
"""

from __future__ import annotations

import recongen  # noqa: F401  (first: pins OpenBLAS's kernels before numpy loads)

# isort: split

import argparse
import contextlib
import statistics
import time

import torch
import torch.nn.functional as F

from recontrain.models.grasp_net import GraspNet
from recontrain.models.pointconv import (
    POINTSDF_LAYERS,
    PointConvEncoder,
    farthest_point_sample,
    full_density,
    gather,
    group_density,
    knn,
)
from recontrain.models.pointsdf import PointSDF
from recontrain.models.tall_linear import plain_weight_gradients
from recontrain.models.voxelcnn import VoxelCNN
from recontrain.training.allocator import retain_freed_memory
from recontrain.training.precision import native_bfloat16


def samples_per_second(step, batch: int, steps: int) -> float:  # type: ignore[no-untyped-def]
    step()  # warm-up
    start = time.perf_counter()
    for _ in range(steps):
        step()
    return batch * steps / (time.perf_counter() - start)


def density_kernels(points: torch.Tensor) -> None:
    """The density estimate alone, layer by layer (the only code the two variants do not share)."""
    xyz, total = points, {"neighbourhood": 0.0, "all N": 0.0}
    for spec in POINTSDF_LAYERS:
        centroids = gather(xyz, farthest_point_sample(xyz, spec.npoint))
        idx = knn(centroids, xyz, spec.k)
        rel = gather(xyz, idx) - centroids[:, :, None]
        for label in total:
            start = time.perf_counter()
            for _ in range(3):
                if label == "neighbourhood":
                    group_density(rel, spec.bandwidth)
                else:
                    gather(full_density(xyz, spec.bandwidth)[..., None], idx)
            total[label] += (time.perf_counter() - start) / 3
        xyz = centroids
    print(f"density estimate alone, all four layers, batch {len(points)}: neighbourhood "
          f"{total['neighbourhood'] * 1e3:.0f} ms, all N {total['all N'] * 1e3:.0f} ms per step "
          f"({total['all N'] / total['neighbourhood']:.2f}x)")  # fmt: skip


def bf16_rates(points: torch.Tensor, queries: torch.Tensor, sdf: torch.Tensor, steps: int) -> None:
    """The authors' PointSDF step, and the quickstart's (max head, 16 local neighbours, 512 SDF points, the
    geometry cached as training has it), under bfloat16 autocast (`train.amp`) against float32, wherever
    oneDNN runs bfloat16: natively or, on AVX512 CPUs without bfloat16 instructions, emulated (where training
    leaves it off)."""
    cpu = torch.device("cpu")
    if not torch.ops.mkldnn._is_mkldnn_bf16_supported():
        print("PointSDF, bfloat16 autocast: oneDNN has no bfloat16 on this CPU (train.amp is ignored here)")
        return
    how = "native" if native_bfloat16(cpu) else "emulated, so train.amp is ignored here"

    def quickstart() -> tuple[PointSDF, torch.Tensor, torch.Tensor, list]:
        net, q, target = _quickstart_pointsdf(len(points))
        return net, q, target, net.encoder.geometry(points)

    def authors() -> tuple[PointSDF, torch.Tensor, torch.Tensor, None]:
        return PointSDF(), queries, sdf, None

    cases = {"the authors' step": authors, "the quickstart's step": quickstart}
    for label, build in cases.items():
        rates = {}
        for enabled in (False, True):
            torch.manual_seed(0)
            net, q, target, geometry = build()
            step = _pointsdf_step(net, points, q, target, geometry, enabled)
            rates[enabled] = samples_per_second(step, len(points), steps)
        print(
            f"PointSDF, {label}, bfloat16 autocast ({how}): {rates[True]:.1f} samples/s against float32 "
            f"{rates[False]:.1f} ({rates[True] / rates[False]:.2f}x)"
        )


def _quickstart_pointsdf(batch: int) -> tuple[PointSDF, torch.Tensor, torch.Tensor]:
    """The quickstart's PointSDF (max head, 16 local neighbours, no dropout) and 512 SDF points a view."""
    net = PointSDF(PointConvEncoder(head="max"), dropout=0.0, local_neighbours=16)
    return net, torch.rand(batch, 512, 3) - 0.5, torch.rand(batch, 512) - 0.5


def _pointsdf_step(net, points, queries, sdf, geometry, bf16: bool):  # type: ignore[no-untyped-def]
    """One Adam step of `net` on the batch, under bfloat16 autocast or in float32."""
    opt = torch.optim.Adam(net.parameters(), lr=1e-5)

    def step() -> None:
        opt.zero_grad()
        with torch.autocast("cpu", torch.bfloat16, enabled=bf16):
            loss = F.mse_loss(net(points, queries, geometry).float(), sdf)
        loss.backward()
        opt.step()

    return step


def cached_geometry_rates(points: torch.Tensor, steps: int) -> None:
    """The quickstart's PointSDF step with the geometry computed in the step (as before the cache) and
    given, precomputed, as `WithGeometry` hands it out."""
    torch.manual_seed(0)
    net, queries, sdf = _quickstart_pointsdf(len(points))
    geometry = net.encoder.geometry(points)
    bf16 = native_bfloat16(torch.device("cpu"))  # as training runs it here
    rates = {}
    for label, given in (("recomputed", None), ("cached", geometry)):
        step = _pointsdf_step(net, points, queries, sdf, given, bf16)
        rates[label] = samples_per_second(step, len(points), steps)
    start = time.perf_counter()
    net.encoder.geometry(points)
    print(f"quickstart PointSDF step: geometry cached {rates['cached']:.1f} samples/s against recomputed "
          f"{rates['recomputed']:.1f} ({rates['cached'] / rates['recomputed']:.2f}x); the geometry alone "
          f"{(time.perf_counter() - start) * 1e3:.0f} ms per batch")  # fmt: skip


def _grasp_step(points: torch.Tensor, grasp: GraspNet):  # type: ignore[no-untyped-def]
    """One Adam step of a scratch grasp net on one random attempt a cloud of `points`."""
    extent, config = torch.rand(len(points), 3), torch.randn(len(points), 14)
    label = torch.randint(0, 2, (len(points),)).float()
    opt = torch.optim.Adam(grasp.parameters(), lr=1e-3)

    def step() -> None:
        opt.zero_grad()
        F.binary_cross_entropy_with_logits(grasp(points, extent, config), label).backward()
        opt.step()

    return step


def tall_linear_rates(points: torch.Tensor, rounds: int) -> None:
    """The quickstart's PointSDF step (geometry cached) and a scratch grasp net's step in float32, their
    pointwise layers' weight gradients as (x^T g)^T (`tall_linear`, what training runs) against MKL's g^T x
    (plain F.linear), the two interleaved step by step: this machine's speed drifts within minutes."""
    torch.manual_seed(0)
    net, queries, sdf = _quickstart_pointsdf(len(points))
    pointsdf = _pointsdf_step(net, points, queries, sdf, net.encoder.geometry(points), False)
    grasp_step = _grasp_step(points, GraspNet(PointConvEncoder(head="max")))
    for what, step in (
        ("PointSDF step (quickstart)", pointsdf),
        ("grasp net step (PointConv, scratch)", grasp_step),
    ):
        step()  # warm-up
        times: dict[bool, list[float]] = {True: [], False: []}
        for _ in range(rounds):
            for tall in (True, False):
                with contextlib.nullcontext() if tall else plain_weight_gradients():
                    start = time.perf_counter()
                    step()
                    times[tall].append(time.perf_counter() - start)
        ours, plain = statistics.median(times[True]), statistics.median(times[False])
        print(f"float32 {what}, pointwise weight gradients as (x^T g)^T: {ours:.3f} s median of {rounds} "
              f"(fastest {min(times[True]):.3f}) against {plain:.3f} s as g^T x (fastest "
              f"{min(times[False]):.3f}): {plain / ours:.2f}x")  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=3)
    ap.add_argument(
        "--rounds", type=int, default=16, help="interleaved steps of each float32 weight gradient"
    )
    args = ap.parse_args()
    retain_freed_memory()  # as training runs
    torch.manual_seed(0)
    b, n, q = 16, 1000, 256
    points, queries, sdf = torch.rand(b, n, 3) - 0.5, torch.rand(b, q, 3) - 0.5, torch.rand(b, q) - 0.5
    rates = {}
    for label, full in (("neighbourhood density", False), ("density over all N", True)):
        net = PointSDF(PointConvEncoder(full_density=full))
        opt = torch.optim.Adam(net.parameters(), lr=1e-5)

        def step(net=net, opt=opt) -> None:  # type: ignore[no-untyped-def]
            opt.zero_grad()
            F.mse_loss(net(points, queries), sdf).backward()
            opt.step()

        rates[label] = samples_per_second(step, b, args.steps)
        print(f"PointSDF, {label}: {rates[label]:.1f} samples/s")
    speedup = rates["neighbourhood density"] / rates["density over all N"]
    print(f"  speed-up {speedup:.2f}x (target >= 3x): {'PASS' if speedup >= 3 else 'FAIL'}")
    bf16_rates(points, queries, sdf, args.steps)
    cached_geometry_rates(points, args.steps)
    tall_linear_rates(points, args.rounds)
    density_kernels(points)
    nb, big_n = 4, 4096  # a denser cloud, where the N^2 kernel starts to dominate the step
    big = torch.rand(nb, big_n, 3) - 0.5
    big_rates = {}
    for label, full in (("neighbourhood", False), ("all N", True)):
        enc = PointConvEncoder(full_density=full)
        big_rates[label] = samples_per_second(lambda e=enc, x=big: e(x).sum().backward(), nb, 1)
    print(f"encoder forward + backward, batch {nb} x {big_n} points: neighbourhood "
          f"{big_rates['neighbourhood']:.2f} samples/s, all N {big_rates['all N']:.2f} samples/s, "
          f"speed-up {big_rates['neighbourhood'] / big_rates['all N']:.2f}x")  # fmt: skip
    grasp_step = _grasp_step(points, GraspNet(PointConvEncoder()))
    print(f"grasp net (PointConv, scratch): {samples_per_second(grasp_step, b, args.steps):.1f} samples/s")
    vox = VoxelCNN()
    target = (torch.rand(b, 32, 32, 32) < 0.2).float()
    vopt = torch.optim.Adam(vox.parameters(), lr=1e-4)

    def vox_step() -> None:
        vopt.zero_grad()
        F.binary_cross_entropy_with_logits(vox(points), target).backward()
        vopt.step()

    print(f"VoxelCNN: {samples_per_second(vox_step, b, args.steps):.1f} samples/s")
    epoch = 84_960 / rates["neighbourhood density"] / 3600
    print(f"one epoch at the paper's scale (84,960 views) with PointSDF on this CPU: {epoch:.1f} h")


if __name__ == "__main__":
    main()
