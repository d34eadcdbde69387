"""The grasp planners, assembled from a run's trained models for one observed cloud: the paper's two,
Reconstruction-Grasping (PointSDF-Fixed classifier, the learned PointSDF as the object's collision model) and
Partial-View-Grasping (PointSDF-Scratch classifier, the partial cloud voxelised at 32^3), and the heuristic
that collected the data, as the reference."""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from threadpoolctl import threadpool_limits

from recongen.grasps.settings import PhysicsSettings, PlannerSettings
from recongen.robots import KUKA_BASE
from recontrain.evaluation.reconstruct import load_trained
from recontrain.models.factory import same_state
from recontrain.models.prior import TorchPrior
from recontrain.planning import forked
from recontrain.planning.collision import SampledSdf, learned_sdf, partial_view_sdf
from recontrain.planning.frames import ObjectFrame
from recontrain.planning.heuristic import heuristic_plan
from recontrain.planning.rehearsal import Rehearsal, shifts_of
from recontrain.planning.robot_model import ArmHand
from recontrain.planning.seeding import prior_seeds
from recontrain.planning.synthesis import GraspProblem, Plan, PlanSettings

METHODS = {"reconstruction": "grasp-pointsdf-fixed", "partial-view": "grasp-pointsdf-scratch"}
"""Learned planner -> the grasp classifier it scores with."""
PLANNERS = (*METHODS, "heuristic")
"""Every planner the trials compare: the two of the paper, and the heuristic that collected the data."""


def arm_base() -> np.ndarray:
    """The arm's base pose [4, 4] in the world: unrotated at KUKA_BASE, where the trials' arm stands."""
    base = np.eye(4)
    base[:3, 3] = KUKA_BASE
    return base


@dataclass
class Observation:
    points: np.ndarray
    """[N, 3] cloud in its object frame."""
    extent: np.ndarray
    frame: ObjectFrame


class Planners:
    """The trained models of a run, loaded once, and the robot model; `plan` for any observation."""

    def __init__(
        self,
        models_dir: Path,
        robot: ArmHand,
        base: np.ndarray,
        device: torch.device | None = None,
        heuristic: PlannerSettings | None = None,
        physics: PhysicsSettings | None = None,
    ):
        self.device = device or torch.device("cpu")
        self.robot, self.base = robot, base
        self.heuristic = heuristic or PlannerSettings()
        """The data collection's planner settings, for the heuristic planner."""
        self.physics = physics or PhysicsSettings()
        """The world's physics, for rehearsals (`PlanSettings.rehearse`)."""
        self._rehearsal: Rehearsal | None = None
        self.pointsdf = load_trained("pointsdf", models_dir, self.device).for_planning()
        self.classifiers = {m: load_trained(n, models_dir, self.device) for m, n in METHODS.items()}
        self.shares_encoder = {m: self._froze_pointsdf(net) for m, net in self.classifiers.items()}
        """Per method, whether its classifier froze PointSDF's encoder as it is: one embedding then serves
        both (the encoder is 0.1 s of a single-threaded plan)."""
        self.prior = TorchPrior.load(models_dir / "prior" / "prior.npz")
        self._forked: list[forked.Helper] = []
        """Helper processes for plans on more than one core (`PlanSettings.processes`)."""
        self._stuck = False

    def _froze_pointsdf(self, net: torch.nn.Module) -> bool:
        encoder = getattr(net, "encoder", None)
        return (
            bool(getattr(net, "fixed", False))
            and isinstance(encoder, torch.nn.Module)
            and same_state(encoder.state_dict(), self.pointsdf.encoder.state_dict())
        )

    @classmethod
    def of_run(
        cls,
        models_dir: Path,
        heuristic: PlannerSettings,
        physics: PhysicsSettings,
        device: torch.device | None = None,
    ) -> Planners:
        """A run's planners on the arm and hand of its trials (`arm_base`), the heuristic one with the
        settings that collected its grasps and rehearsals in its physics."""
        return cls(models_dir, ArmHand(), arm_base(), device, heuristic, physics)

    def problem(self, method: str, obs: Observation, settings: PlanSettings) -> GraspProblem:
        if method not in METHODS:
            raise ValueError(f"unknown planner {method!r}; one of {', '.join(METHODS)}")
        net = self.classifiers[method]
        cloud = torch.as_tensor(obs.points, dtype=torch.float32, device=self.device)[None]
        extent = torch.as_tensor(obs.extent, dtype=torch.float32, device=self.device)[None]
        shape = None
        with torch.no_grad():  # the cloud is fixed while the configuration moves
            if method == "reconstruction":
                shape = self.pointsdf.encoder(cloud)
            emb = shape if shape is not None and self.shares_encoder[method] else net.embed(cloud)

        def log_h(config: torch.Tensor) -> torch.Tensor:
            c = config.to(device=self.device, dtype=torch.float32)
            one = torch.zeros(len(c), dtype=torch.long, device=self.device)  # every config on the one cloud
            logit = net.from_embedding(emb, extent, c, one, cloud)
            return F.logsigmoid(net.calibrated(logit)).to(config)  # the acceptance rule reads a probability

        rehearse, unrehearsed = None, "off"
        if method == "reconstruction":
            sdf, coarse = learned_sdf(self.pointsdf, obs.points, obs.frame, self.device, settings.sdf_grid,
                                      settings.volume, settings.hull_slack, shape)  # fmt: skip
            if settings.rehearse and coarse is not None:
                staged = self.rehearsal_on(coarse, settings)
                if isinstance(staged, str):
                    unrehearsed = f"off: {staged}"
                else:
                    rehearse = staged
        else:
            sdf, coarse = partial_view_sdf(obs.points, obs.frame), None
        peak = self.prior.peak()

        def log_g(config: torch.Tensor) -> torch.Tensor:
            # relative to the density's peak (<= 0): a peaked 14-D mixture has log g >> 0, which would meet
            # the hinge at beta on its own, whatever the classifier says
            return self.prior(config) - peak

        return GraspProblem(
            self.robot,
            self.base,
            obs.frame,
            sdf,
            log_h,
            log_g,
            settings,
            object_coarse=coarse,
            coarse_error=None if coarse is None else coarse.error,
            rehearse=rehearse,
            unrehearsed=unrehearsed,
        )

    def rehearsal_on(self, lattice: SampledSdf, settings: PlanSettings) -> Rehearsal | str:
        """The planners' rehearsal with this reconstruction staged in a new world as `settings` ask
        (`PlanSettings.rehearsal_hold`, `rehearsals`, `rehearsal_shift`), or why it could not be staged (the
        plan is then taken on the acceptance rule alone, and records why)."""
        if self._rehearsal is None:
            self._rehearsal = Rehearsal(self.physics)
        shifts = shifts_of(settings.rehearsals, *settings.rehearsal_shift)
        return self._rehearsal.stage(lattice, settings.rehearsal_hold, shifts) or self._rehearsal

    def plan(
        self, method: str, obs: Observation, rng: np.random.Generator, settings: PlanSettings | None = None
    ) -> Plan:
        """A learned planner: seeds from the prior (its side grasps, or all of it: `seed_grasps`) or from the
        heuristic's grasps, the best scored of a pool (IK to the arm), then SLSQP from each until one is
        accepted; with `settings.processes` over 1 (0: one per thread this process is given), helper
        processes make the same problem and seeds and solve their share of the seeds ahead (`_serve`). The
        heuristic: its grasp of the cloud, by the same IK."""
        settings = settings or PlanSettings()
        processes = plan_processes(settings)  # read before planning drops to one thread
        with single_threaded():
            if method == "heuristic":
                return heuristic_plan(self.robot, self.base, obs.points, obs.frame, self.heuristic, rng,
                                      settings.margin)  # fmt: skip
            together = method in settings.seeds_together
            helpers = [] if together else self._helpers(min(processes, settings.max_seeds) - 1)
            state = rng.bit_generator.state  # each helper draws the same seeds from the same state
            shares = [h.start((method, obs, state, settings, k, len(helpers) + 1))
                      for k, h in enumerate(helpers, start=1)]  # fmt: skip
            problem = self.problem(method, obs, settings)
            return problem.plan(self._seeds(problem, obs, settings, rng), together, shares)

    def close(self) -> None:
        """End the helper processes (they end with this process anyway)."""
        for helper in self._forked:
            helper.close()
        self._forked = []

    def _seeds(
        self, problem: GraspProblem, obs: Observation, settings: PlanSettings, rng: np.random.Generator
    ) -> list[np.ndarray]:
        """The seeds of a plan, drawn from `rng` (`plan`)."""
        if settings.seed_grasps == "heuristic":
            return self.heuristic_seeds(problem, obs, settings, rng)
        return prior_seeds(self.prior, self.robot, obs.frame, self.base, settings.max_seeds, rng,
                           score=problem.seed_score, pool=settings.seed_pool,
                           component=-1 if settings.seed_grasps == "side" else None)  # fmt: skip

    def _helpers(self, n: int) -> list[forked.Helper]:
        """n helper processes, forked from this one when first wanted (and again if one died): each holds
        these planners as they are, and plans alongside this process (`_serve`)."""
        self._stuck = self._stuck or any(h.timed_out for h in self._forked)
        if self._stuck:  # one hung once (`forked.WAIT_SECONDS`): plan here alone rather than wait again
            return []
        self._forked = [h for h in self._forked if h.alive]
        while len(self._forked) < n:
            self._forked.append(forked.Helper(self._serve))
        return self._forked[:n]

    def _serve(self, job: tuple[Any, ...], check: Callable[[], None]) -> Iterator[tuple[Plan, dict]]:
        """A helper's part of a plan: the problem and seeds `plan` makes of the same observation, settings
        and random state, then seed k, k + n, ... of them attempted (`GraspProblem.attempt`)."""
        method, obs, state, settings, k, n = job
        rng = np.random.Generator(getattr(np.random, state["bit_generator"])())
        rng.bit_generator.state = state
        check()  # the plan may be made already: then build nothing
        problem = self.problem(method, obs, settings)
        problem.check = check  # and stop at the solver's next evaluation once it is
        starts = problem.starts(self._seeds(problem, obs, settings, rng))
        for i in range(k, len(starts), n):
            yield problem.attempt(i, starts[i])

    def heuristic_seeds(
        self, problem: GraspProblem, obs: Observation, settings: PlanSettings, rng: np.random.Generator
    ) -> list[np.ndarray]:
        """The data collection's grasps of the cloud (2 x max_seeds draws, each by IK to the arm), the best
        max_seeds by the problem's seed score first: the optimiser then moves a grasp of the kind that
        succeeds out of the learned object, rather than a prior draw toward one."""
        args = (self.robot, self.base, obs.points, obs.frame, self.heuristic, rng, settings.margin)
        draws = np.stack([heuristic_plan(*args).q for _ in range(2 * settings.max_seeds)])
        with torch.no_grad():
            values = problem.seed_score(torch.as_tensor(draws, dtype=torch.float64)).numpy()
        return list(draws[np.argsort(-values, kind="stable")[: settings.max_seeds]])


def plan_processes(settings: PlanSettings) -> int:
    """How many processes a plan with these settings solves its seeds in: `PlanSettings.processes`, or for 0
    one per thread this process is given (torch's, read outside `single_threaded`)."""
    return settings.processes or torch.get_num_threads()


@contextlib.contextmanager
def single_threaded() -> Iterator[None]:
    """Planning is thousands of tiny tensor ops and SLSQP steps, where intra-op threads cost more than they
    give (docs/experiments.md, "Single-threaded planning")."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        with threadpool_limits(limits=1):
            yield
    finally:
        torch.set_num_threads(before)
