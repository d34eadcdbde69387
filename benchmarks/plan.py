"""Planning time per plan (up to 5 seeds) on this CPU for Reconstruction-Grasping and Partial-View-Grasping,
and how often each plan's configuration penetrates the true object, on a trained run's test observations
(the grasps stage's clouds of held-out objects, with their camera and object poses).

Baseline, in the same run: the naive planner, which asks the network (or the voxel SDF) at every link point
and keeps torch's and BLAS's default threads. Targets (issue 7): under 2 s per plan (the paper: 37.8 s), and
fewer penetrations for Reconstruction-Grasping.

    python benchmarks/plan.py --run runs/quickstart [--plans 6] [--no-baseline] [--set trial.KEY=VALUE ...]

Both planners plan with the run's trial settings (`trial.alpha`, `trial.solve_beta`, `trial.rehearse`, ...),
as its trials do, or as `--set` changes them; the naive baseline has no lattice to mesh, so it never
rehearses, and solves its seeds in turn.
"""

from __future__ import annotations

import recongen  # noqa: F401  (first: pins OpenBLAS's kernels before numpy loads)

# isort: split

import argparse
import dataclasses
import time
from pathlib import Path

import numpy as np
import torch

from pipelines.config.loader import with_overrides
from pipelines.engine.rundir import RunDir
from pipelines.errors import ConfigError
from pipelines.stages.trials import plan_settings
from recongen.meshes.catalog import read_catalog
from recontrain.planning.observations import grasp_scenes
from recontrain.planning.planners import METHODS, Planners, plan_processes
from recontrain.planning.seeding import prior_seeds
from recontrain.planning.synthesis import PlanSettings
from recontrain.planning.trials import penetration


def naive_plan(planners: Planners, method: str, obs, rng: np.random.Generator, settings: PlanSettings):  # type: ignore[no-untyped-def]
    """The same solver without the stand-in SDF and with default threading."""
    settings = dataclasses.replace(settings, sdf_grid=0)
    problem = planners.problem(method, obs, settings)
    seeds = prior_seeds(planners.prior, planners.robot, obs.frame, planners.base, settings.max_seeds, rng)
    return problem.plan(seeds)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--run", type=Path, default=Path("runs/quickstart"))
    ap.add_argument("--plans", type=int, default=6, help="held-out objects to plan for")
    ap.add_argument("--no-baseline", action="store_true", help="skip the naive planner")
    ap.add_argument("--set", action="append", default=[], metavar="trial.KEY=VALUE",
                    help="plan with this trial setting instead of the run's")  # fmt: skip
    args = ap.parse_args()
    try:
        cfg = with_overrides(RunDir(args.run).load_config(), args.set, ("trial",))
    except ConfigError as err:
        ap.error(str(err))
    planners = Planners.of_run(args.run / "models", cfg.grasps.planner, cfg.grasps.physics)
    settings = plan_settings(cfg)
    catalog = {m.mesh_id: m for m in read_catalog(args.run / "meshes")}
    scenes = grasp_scenes(args.run / "grasps", catalog)[: args.plans]
    print(f"{len(scenes)} held-out objects from {args.run}; torch threads {torch.get_num_threads()}")
    processes = plan_processes(settings)
    # the same planner in one process: what the forked processes save, and a check that they change nothing
    one = dataclasses.replace(settings, processes=1)
    variants = (
        ["optimised"] + (["one process"] if processes > 1 else []) + ([] if args.no_baseline else ["naive"])
    )
    print(f"optimised: seeds solved in {processes} processes (trial.plan_processes)")
    for method in METHODS:
        stats = {
            v: {"times": [], "per_seed": [], "accepted": 0, "penetrating": 0, "depth": []} for v in variants
        }
        differ = 0
        for i, s in enumerate(scenes):  # the variants interleaved, scene by scene: the machine's speed drifts
            plans = {}
            for variant in variants:
                rng = np.random.default_rng(i)
                start = time.perf_counter()
                if variant == "naive":
                    plan = naive_plan(planners, method, s.observation, rng, settings)
                else:
                    plan = planners.plan(
                        method, s.observation, rng, one if variant == "one process" else settings
                    )
                st, plans[variant] = stats[variant], plan
                st["times"].append(time.perf_counter() - start)
                st["per_seed"].append(st["times"][-1] / plan.seeds_tried)
                d = penetration(planners, plan.q, s.truth)
                st["depth"].append(d)
                st["penetrating"] += d > 0.003
                st["accepted"] += plan.accepted
                iters = [int(x["iterations"]) for x in plan.diagnostics]  # type: ignore[call-overload]
                print(f"  {method:>14} {variant:>11} {s.mesh_id:<28} {st['times'][-1]:5.2f} s, "
                      f"{plan.seeds_tried} seeds, iterations {iters}, h {plan.probability:.2f}, "
                      f"cost {plan.cost:.2f}, accepted {plan.accepted}, penetrates {d > 0.003} "
                      f"({d * 1000:.1f} mm)")  # fmt: skip
            if "one process" in plans:
                differ += not np.array_equal(plans["optimised"].q, plans["one process"].q)
        n = max(len(scenes), 1)
        for variant, st in stats.items():
            t = st["times"]
            print(f"{method} {variant}: {np.mean(t):.2f} s per plan (median {np.median(t):.2f}; "
                  f"{np.mean(st['per_seed']):.2f} s per seed; target < 2 s per plan), accepted "
                  f"{st['accepted']}/{n}, penetrating the true object {st['penetrating']}/{n} "
                  f"(mean depth {np.mean(st['depth']) * 1000:.1f} mm)")  # fmt: skip
        if "one process" in stats:
            print(f"{method}: {differ} of {n} plans differ between {processes} processes and one")


if __name__ == "__main__":
    main()
