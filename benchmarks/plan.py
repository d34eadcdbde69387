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

import h5py
import numpy as np
import torch
from scipy.spatial.transform import Rotation

from recongen.catalog import read_catalog
from recongen.grasp_sim import KUKA_BASE
from recongen.mesh_scene import MeshScene
from recongen.records import done_shard_paths
from recontrain.planner import METHODS, Observation, Planners
from recontrain.robot_model import ArmHand
from recontrain.synthesis import ObjectFrame


def test_observations(run: Path, limit: int) -> list[tuple[Observation, MeshScene, str]]:
    """The first observation of each held-out object, with its true mesh placed in the world."""
    catalog = {m.mesh_id: m for m in read_catalog(run / "meshes")}
    out, seen = [], set()
    for path in done_shard_paths(run / "grasps"):
        with h5py.File(path) as f:
            for row, mesh_id in enumerate(f["mesh_id"].asstr()[:]):
                mesh = catalog[mesh_id]
                if mesh.split != "test" or mesh_id in seen or len(out) >= limit:
                    continue
                seen.add(mesh_id)
                cam, obj = f["camera_pose"][row], f["object_pose"][row]
                frame = ObjectFrame(Rotation.from_quat(cam[3:]).as_matrix(), cam[:3], f["center"][row],
                                    float(f["scale"][row]))  # fmt: skip
                world = (mesh.vertices * mesh.scale) @ Rotation.from_quat(obj[3:]).as_matrix().T + obj[:3]
                obs = Observation(f["points"][row], f["extent"][row], frame)
                out.append((obs, MeshScene(world, mesh.faces), mesh_id))
    return out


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
    observations = test_observations(args.run, args.plans)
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
