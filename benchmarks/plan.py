"""Planning time per plan (up to 5 seeds) on this CPU for Reconstruction-Grasping and Partial-View-Grasping,
and how often each plan's configuration penetrates the true object, on a trained run's test observations
(the grasps stage's clouds of held-out objects, with their camera and object poses).

Targets (issue 7): under 2 s per plan (the paper: 37.8 s), and fewer penetrations for Reconstruction-Grasping.

    python benchmarks/plan.py --run runs/quickstart [--plans 6]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
import torch

from recongen.catalog import read_catalog
from recongen.robots import KUKA_BASE
from recontrain.observations import grasp_scenes
from recontrain.planner import METHODS, Planners
from recontrain.robot_model import ArmHand


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--run", type=Path, default=Path("runs/quickstart"))
    ap.add_argument("--plans", type=int, default=6, help="held-out objects to plan for")
    args = ap.parse_args()
    torch.set_num_threads(2)
    robot = ArmHand()
    base = np.eye(4)
    base[:3, 3] = KUKA_BASE
    planners = Planners(args.run / "models", robot, base)
    catalog = {m.mesh_id: m for m in read_catalog(args.run / "meshes")}
    observations = [(s.observation, s.truth, s.mesh_id) for s in grasp_scenes(args.run / "grasps", catalog)]
    observations = observations[: args.plans]
    print(f"{len(observations)} held-out objects from {args.run}")
    for method in METHODS:
        times, accepted, penetrating, depth = [], 0, 0, []
        for i, (obs, truth, mesh_id) in enumerate(observations):
            start = time.perf_counter()
            plan = planners.plan(method, obs, np.random.default_rng(i))
            times.append(time.perf_counter() - start)
            pts = robot.link_points(torch.tensor(plan.q[None]), torch.tensor(base))[0].reshape(-1, 3).numpy()
            inside = truth.inside(pts)
            penetrating += bool(inside.any())
            depth.append(float(truth.distance(pts[inside]).max()) if inside.any() else 0.0)
            accepted += plan.accepted
            print(f"  {method:>14} {mesh_id:<28} {times[-1]:5.2f} s, {plan.seeds_tried} seeds, "
                  f"h {plan.probability:.2f}, cost {plan.cost:.2f}, accepted {plan.accepted}, "
                  f"penetrates {bool(inside.any())} ({depth[-1] * 1000:.1f} mm)")  # fmt: skip
        n = max(len(observations), 1)
        print(f"{method}: {np.mean(times):.2f} s per plan (median {np.median(times):.2f}, target < 2 s), "
              f"accepted {accepted}/{n}, penetrating the true object {penetrating}/{n} "
              f"(mean depth {np.mean(depth) * 1000:.1f} mm)")  # fmt: skip


if __name__ == "__main__":
    main()
