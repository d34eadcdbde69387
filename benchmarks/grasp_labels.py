"""How learnable a run's grasp labels are: the success rates per split, face and object, the failure reasons,
a gradient-boosted trees baseline on the geometry-blind inputs (config + cloud extent) and with the grasp
nets' hand-frame probes added, and how often a grasp's label survives re-simulating it with the palm nudged
by N(0, 2 mm) and N(0, 1 degree).

With --ceiling K, the ROC-AUC a classifier could reach on a split's objects: every attempt the grasps
stage would make on them is executed, then executed K times more with the palm nudged (the stage's own
`grasps.nudge`); the share of nudged executions that lift the object estimates the attempt's chance of
success, which no sensor or model can know better, and ranking the attempts by it against their first
execution's label is the ceiling (pooled, per collection and within an object), with K/2 beside it to
show where it converges. A noisy estimate of the chance ranks worse than the chance itself, so this
underestimates the ceiling by what K/2 -> K still adds.

The last is the ceiling any classifier works under: labels that flip under a nudge no sensor resolves are
noise to it. Cohen's kappa is that agreement less what two independent labels at the same success rates
would reach by chance, so physics settings that change the success rate compare on it. Numbers:
docs/experiments.md, "Grasp data: 5,000 attempts" and "Grasp labels under other physics settings".

    python benchmarks/grasp_labels.py --run runs/quickstart [--resim-meshes 12] [--resim-attempts 12]
        [--ceiling 8 [--ceiling-split test] [--workers 2]]
"""

from __future__ import annotations

import recongen  # noqa: F401  (first: pins OpenBLAS's kernels before numpy loads)

# isort: split

import argparse
import contextlib
from collections import Counter
from collections.abc import Callable, Iterator
from multiprocessing import Pool
from pathlib import Path
from typing import Any

import numpy as np
import torch
from sklearn.ensemble import HistGradientBoostingClassifier
from sklearn.metrics import roc_auc_score

from pipelines.config.loader import load_pipeline
from pipelines.stages.views import view_settings
from recongen.grasps import collect
from recongen.meshes.catalog import read_catalog_shard
from recongen.store.mcap_log import McapLog
from recongen.store.shards import StageReader
from recontrain.data.datasets import split_of_meshes
from recontrain.evaluation.classifiers import within_object_roc_auc
from recontrain.models.grasp_net import attempts_probe_distances

NUDGE = (0.002, float(np.radians(1.0)))  # m, rad


def hand_probes(columns: dict[str, np.ndarray]) -> np.ndarray:
    """The grasp nets' 5^3 probe distances (metres) of every attempt."""
    args = (torch.as_tensor(columns[k], dtype=torch.float32) for k in ("points", "extent", "config"))
    return attempts_probe_distances(*args, side=5).numpy()


def label_statistics(run: Path) -> None:
    splits = split_of_meshes(run / "meshes")
    names = ["mesh_id", "config", "extent", "label", "top_grasp", "failure", "points"]
    c = StageReader(run / "grasps").columns(names)
    split = np.array([splits[m] for m in c["mesh_id"]])
    y = c["label"].astype(bool)
    print(f"attempts {len(y)}, success {y.mean():.3f}")
    for s in ("train", "val", "test"):
        m = split == s
        print(f"  {s}: {m.sum()} attempts of {len(set(c['mesh_id'][m]))} objects, success {y[m].mean():.3f}")
    print(f"  top grasps {y[c['top_grasp']].mean():.3f}, side grasps {y[~c['top_grasp']].mean():.3f}")
    print("  failures:", Counter(c["failure"]).most_common(6))
    per_object: dict[str, list[bool]] = {}
    for mesh_id, label in zip(c["mesh_id"], y, strict=True):
        per_object.setdefault(mesh_id, []).append(bool(label))
    rates = np.array([np.mean(v) for v in per_object.values()])
    print(f"  per-object success quartiles {np.percentile(rates, [25, 50, 75]).round(2)}, "
          f"all-fail {(rates == 0).mean():.2f}, all-success {(rates == 1).mean():.2f}")  # fmt: skip
    x = np.concatenate([c["config"], c["extent"], hand_probes(c)], 1)
    fit, val, test = split == "train", split == "val", split == "test"
    blind = (("config + extent", slice(0, 17)), ("config", slice(0, 14)))
    for name, cols in (*blind, ("config + extent + the 5^3 hand probes", slice(None))):
        gbdt = HistGradientBoostingClassifier(max_iter=200, learning_rate=0.05, random_state=0)
        gbdt.fit(x[fit][:, cols], y[fit])
        auc = [roc_auc_score(y[m], gbdt.predict_proba(x[m][:, cols])[:, 1]) for m in (val, test)]
        print(f"  GBDT on {name}: val ROC-AUC {auc[0]:.3f}, test {auc[1]:.3f}")


@contextlib.contextmanager
def attempts_wrapped(wrap: Callable[[Callable[..., Any]], Callable[..., Any]]) -> Iterator[None]:
    """The grasps stage's own attempt loop with each simulator's `attempt` replaced by `wrap(attempt)`; the
    stage's simulator comes back on exit, so a later measurement (or a pool worker forked then) runs plain."""
    make_sim = collect._simulator

    def wrapped_simulator(physics, mode):  # type: ignore[no-untyped-def]
        sim = make_sim(physics, mode)
        sim.attempt = wrap(sim.attempt)
        return sim

    collect._simulator = wrapped_simulator
    try:
        yield
    finally:
        collect._simulator = make_sim


def nudged_agreement(run: Path, meshes: int, attempts: int) -> None:
    """Every attempt the grasps stage would make on the first meshes, each simulated again nudged."""
    cfg = load_pipeline(str(run / "pipeline.toml"))
    g = cfg.grasps
    pairs: list[tuple[bool, bool]] = []
    rng = np.random.default_rng(1)

    def twice(attempt):  # type: ignore[no-untyped-def]
        def run_twice(position: np.ndarray, quat: np.ndarray, joints: np.ndarray):  # type: ignore[no-untyped-def]
            first = attempt(position, quat, joints)
            if not collect.never_tried(first.reason):
                second = attempt(*collect.nudged(position, quat, NUDGE, rng), joints)
                if not collect.never_tried(second.reason):
                    pairs.append((bool(first.label), bool(second.label)))
            return first

        return run_twice

    per_mesh = max(1, attempts // (2 * len(g.placements))) * 2 * len(g.placements)  # 2 resting poses
    placements = tuple(g.placements)
    collection = collect.GraspCollection(
        per_mesh, 2, placements, g.mode, g.physics, g.planner, view_settings(cfg)
    )
    log_path = run / "logs" / "grasp-labels-benchmark.mcap"
    with attempts_wrapped(twice):  # each attempt made twice
        for i, path in enumerate(sorted((run / "meshes").glob("shard-*.h5"))[:meshes]):
            (mesh,) = read_catalog_shard(path)
            if mesh.scale <= g.max_size:
                with McapLog(log_path) as log:
                    collect.collect_grasps(mesh, collection, i, log)
    log_path.unlink(missing_ok=True)
    p = np.array(pairs, bool)
    agree = (p[:, 0] == p[:, 1]).mean()
    first, second = p.mean(0)
    chance = first * second + (1 - first) * (1 - second)  # agreement of two labels drawn independently
    print(f"nudged re-simulation ({len(p)} pairs): success {first:.3f}, label agreement {agree:.3f}, "
          f"Cohen's kappa {(agree - chance) / (1 - chance):.3f}, "
          f"P(success | it succeeded) {p[p[:, 0], 1].mean():.3f}, "
          f"P(success | it failed) {p[~p[:, 0], 1].mean():.3f}")  # fmt: skip


def _nudged_labels(job: tuple[Path, Path, int, int]) -> tuple[str, list[tuple[bool, list[bool]]]]:
    """One mesh's attempts as the grasps stage makes them, each with its first label and its K nudged
    executions' labels (a worker's job: one pybullet world)."""
    run, shard, k, seed = job
    cfg = load_pipeline(str(run / "pipeline.toml"))
    g = cfg.grasps
    (mesh,) = read_catalog_shard(shard)
    calls: list[tuple[bool, str]] = []

    def recorded(attempt):  # type: ignore[no-untyped-def]
        def run_recorded(*args):  # type: ignore[no-untyped-def]
            out = attempt(*args)
            calls.append((bool(out.label), out.reason))
            return out

        return run_recorded

    collection = collect.GraspCollection(
        g.grasps_per_mesh, g.orientations_per_mesh, tuple(g.placements), g.mode, g.physics, g.planner,
        view_settings(cfg), executions=1 + k, nudge=tuple(g.nudge),
    )  # fmt: skip
    log_path = run / "logs" / f"grasp-ceiling-{shard.stem}.mcap"
    try:
        if mesh.scale <= g.max_size:
            with attempts_wrapped(recorded), McapLog(log_path) as log:
                collect.collect_grasps(mesh, collection, seed, log)
    finally:
        log_path.unlink(missing_ok=True)
    # the calls run: plans the planner drew again (never tried), then a tried one and its k nudged copies
    attempts, i = [], 0
    while i < len(calls):
        if collect.never_tried(calls[i][1]):
            i += 1
            continue
        attempts.append((calls[i][0], [label for label, _ in calls[i + 1 : i + 1 + k]]))
        i += 1 + k
    return mesh.mesh_id, attempts


def label_ceiling(run: Path, split: str, k: int, workers: int) -> None:
    """The ROC-AUC of ranking a split's attempts by their nudged executions' success rate (module doc)."""
    splits = split_of_meshes(run / "meshes")
    shards = [p for p in sorted((run / "meshes").glob("shard-*.h5"))
              if splits.get(read_catalog_shard(p)[0].mesh_id) == split]  # fmt: skip
    jobs = [(run, shard, k, 1000 + i) for i, shard in enumerate(shards)]
    with Pool(workers) as pool:
        per_mesh = pool.map(_nudged_labels, jobs, chunksize=1)
    ids = np.array([m for m, rows in per_mesh for _ in rows])
    y = np.array([first for _, rows in per_mesh for first, _ in rows], float)
    nudged = np.array([n for _, rows in per_mesh for _, n in rows], float)
    print(f"\nceiling on the {split} objects: {len(y)} attempts on {len(shards)} meshes, {k} nudged "
          f"executions each; success {y.mean():.3f} first, {nudged.mean():.3f} nudged")  # fmt: skip
    print("| nudged executions | ROC-AUC: all | named | random_urdfs | within an object |")
    print("|---|---|---|---|---|")
    named = np.array(["/named/" in m for m in ids])
    for used in sorted({max(1, k // 2), k}):
        chance = nudged[:, :used].mean(1)
        cells = [roc_auc_score(y[keep], chance[keep]) if 0 < y[keep].mean() < 1 else float("nan")
                 for keep in (np.ones_like(named), named, ~named)]  # fmt: skip
        within = within_object_roc_auc(y.astype(bool), chance, ids)[0]
        print(f"| {used} | " + " | ".join(f"{c:.3f}" for c in [*cells, within]) + " |")
    for m in sorted(set(ids)):
        keep = ids == m
        print(f"  {m}: {keep.sum()} attempts, success {y[keep].mean():.2f}, "
              f"mean nudged success {nudged[keep].mean():.2f}")  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--run", type=Path, required=True)
    ap.add_argument("--resim-meshes", type=int, default=12)
    ap.add_argument("--resim-attempts", type=int, default=12)
    ap.add_argument("--ceiling", type=int, default=0, help="nudged executions per attempt for the ceiling")
    ap.add_argument("--ceiling-split", default="test", choices=("train", "val", "test"))
    ap.add_argument("--workers", type=int, default=2)
    a = ap.parse_args()
    label_statistics(a.run)
    if a.resim_meshes:
        nudged_agreement(a.run, a.resim_meshes, a.resim_attempts)
    if a.ceiling:
        label_ceiling(a.run, a.ceiling_split, a.ceiling, a.workers)


if __name__ == "__main__":
    main()
