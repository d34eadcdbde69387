"""What streaming the training data from disk costs: PointSDF training steps fed by the DataLoader over a
run's views shards, with the encoder's geometry read from its files beside the shards (`train.geometry_cache =
"disk"`), against the same steps on batches already in memory (the model alone), in one run.

Target (issue 20): the loader costs at most 10% over the model alone.

    python benchmarks/loader.py --run runs/quickstart [--steps 20] [--workers 0 1 2]
"""

from __future__ import annotations

import recongen  # noqa: F401  (first: pins OpenBLAS's kernels before numpy loads)

# isort: split

import argparse
import itertools
import time
from pathlib import Path

import torch
from torch.utils.data import DataLoader

from pipelines.config.loader import load_pipeline
from pipelines.jobs.train import train_settings
from recontrain.data.datasets import ViewsDataset, split_of_meshes
from recontrain.data.geometry_cache import with_geometry
from recontrain.models.factory import build_network
from recontrain.training.losses import loss_of, to_device
from recontrain.training.precision import autocast_for


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--run", type=Path, default=Path("runs/quickstart"))
    ap.add_argument("--steps", type=int, default=20)
    ap.add_argument("--workers", type=int, nargs="+", default=[0, 1, 2])
    args = ap.parse_args()
    cfg = load_pipeline(str(args.run / "pipeline.toml"))
    s = train_settings(cfg, "pointsdf")
    cpu = torch.device("cpu")
    views = ViewsDataset(args.run / "views", split_of_meshes(args.run / "meshes"), "train", 512)
    torch.manual_seed(0)
    net = build_network("pointsdf", args.run / "models", s.architecture)
    opt = torch.optim.Adam(net.parameters(), lr=s.lr)
    amp = autocast_for(cpu, s.amp)
    start = time.perf_counter()
    data = with_geometry(views, net, cpu, "disk")
    ready = time.perf_counter() - start
    threads = torch.get_num_threads()
    print(f"{len(views)} training views of {args.run}; geometry files ready in {ready:.1f} s (computed "
          f"where missing); batch {s.batch_size}, bf16 autocast {s.amp}, threads {threads}")  # fmt: skip

    def step(batch: dict) -> None:  # type: ignore[type-arg]
        opt.zero_grad(set_to_none=True)
        with amp:
            loss = loss_of("pointsdf", net, batch, s.sdf_clamp)
        loss.backward()
        opt.step()

    def loader(workers: int) -> DataLoader:
        order = torch.Generator().manual_seed(0)
        return DataLoader(data, batch_size=s.batch_size, shuffle=True, num_workers=workers,
                          persistent_workers=workers > 0, generator=order)  # fmt: skip

    batches = [to_device(b, cpu) for b in itertools.islice(loader(0), args.steps)]
    step(batches[0])  # warm-up
    start = time.perf_counter()
    for b in batches:
        step(b)
    alone = (time.perf_counter() - start) / len(batches)
    print(
        f"model alone (batches in memory): {alone * 1000:.0f} ms a step, {s.batch_size / alone:.1f} samples/s"
    )
    for workers in args.workers:
        it = iter(loader(workers))
        step(to_device(next(it), cpu))  # warm-up: workers started, files opened
        start = time.perf_counter()
        for b in itertools.islice(it, args.steps):
            step(to_device(b, cpu))
        fed = (time.perf_counter() - start) / args.steps
        print(f"from disk, {workers} loader workers: {fed * 1000:.0f} ms a step, {s.batch_size / fed:.1f} "
              f"samples/s, loader overhead {fed / alone - 1:+.1%} (target <= 10%)")  # fmt: skip


if __name__ == "__main__":
    main()
