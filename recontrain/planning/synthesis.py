"""Grasp synthesis (Sec. IV of the paper): the whole arm-hand configuration q found by SLSQP, maximising the
grasp classifier and prior score, subject to joint limits, the table and the object as collision constraints
for every robot link. Gradients and constraint Jacobians come from autograd.

The objective is Eq. 4's hinge on the log score s = log h(q_g, o) + alpha log g(q_g): max(beta - s, 0)^2
with beta = -2; the paper writes s with the opposite sign, but the hinge pushes the score up until it passes
beta, which only holds for the log score itself (docs/reference.md#synthesis). q_g is the 14-D classifier
input: the palm pose in the cloud's object frame and the 8 proximal joints (`frames.classifier_input`).
SLSQP may minimise the hinge at another point, `PlanSettings.solve_beta`, so that it goes on raising s once
Eq. 4 is met; the acceptance rule always reads Eq. 4's cost.
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from functools import cache, partial
from typing import Any, NamedTuple

import numpy as np
import torch
from scipy.optimize import minimize

from recongen.volume import DEFAULT_VOLUME, Volume
from recontrain.planning import forked
from recontrain.planning.frames import ObjectFrame, classifier_input
from recontrain.planning.lockstep import in_lockstep
from recontrain.planning.robot_model import ArmHand

WorldSdf = Callable[[torch.Tensor], torch.Tensor]
"""[..., 3] world points (metres) -> [...] signed distance in metres, positive outside; differentiable."""
ConfigScore = Callable[[torch.Tensor], torch.Tensor]
"""[B, 14] grasp configs -> [B] log-probability (log h for the classifier, log g for the prior)."""


def table_sdf(points: torch.Tensor, top: float = 0.0) -> torch.Tensor:
    """The table as a half-space below z = top (the grasps stage's table is far wider than the reach)."""
    return points[..., 2] - top


@dataclass(frozen=True)
class PlanSettings:
    alpha: float = 1.0
    """Weight of the prior's log-density in the score."""
    beta: float = -2.0
    solve_beta: float | None = None
    """The hinge point SLSQP drives the score toward; None: beta. Above beta the solver goes on raising the
    score after Eq. 4's cost has reached 0 (`GraspProblem.terms`, the acceptance rule, keep beta)."""
    margin: float = 0.005
    """Metres every link must keep from the table and the object."""
    accept_probability: float = 0.6
    accept_cost: float = 5.0
    max_seeds: int = 5
    seed_grasps: str = "side"
    """'side': seeds from the prior's side-grasp component (the paper's); 'all': from the whole mixture;
    'heuristic': the data collection's grasps of the cloud."""
    seed_pool: int = 16
    """Prior draws per seed: the seeds are the best by `GraspProblem.seed_score` of max_seeds * seed_pool."""
    max_iterations: int = 30
    """SLSQP iterations per seed: at 60 a third of the seeds still stop at the cap, and no more plans are
    accepted than at 30 (docs/experiments.md, "Planning: 30 SLSQP iterations a seed")."""
    ftol: float = 1e-6
    """SLSQP's stopping tolerance: a seed ends once an iteration lowers the minimised hinge by less."""
    candidates: int = 4
    """Points per link where the exact object SDF is evaluated, picked by the coarse stand-in."""
    sdf_grid: int = 16
    """Lattice points a side of the learned SDF's coarse stand-in (one network query each, once a plan);
    0: no stand-in, the network at every link point."""
    exact_within: float = 0.03
    """Metres: links whose coarse distance is above this keep the stand-in's value (far from any contact)."""
    hull_slack: float | None = None
    """Metres: the learned SDF is bounded from below by the distance to the cloud's visual hull less this;
    None: the network alone (`collision.visual_hull_distance`)."""
    volume: Volume = DEFAULT_VOLUME
    """Where the learned SDF holds (the views stage's reconstruction volume); the distance to it outside."""
    rehearse: bool = False
    """Reconstruction-Grasping: a plan meeting the acceptance rule is also closed and lifted in simulation on
    the reconstructed object (`rehearsal.Rehearsal`); if that fails the next seed is solved, and the plan
    meeting the rule that passed the most rehearsals is kept when none passes them all."""
    rehearsal_hold: bool = False
    """The rehearsal holds the reconstruction where it was seen until a finger touches it, rather than letting
    it settle first (`GraspSim.load_shape_at`)."""
    rehearsals: int = 1
    """Rehearsals a plan must all pass: the first on the shape where it was seen, the others on it moved by
    `rehearsal_shift` (`rehearsal.shifts_of`)."""
    rehearsal_shift: tuple[float, float] = (0.004, 0.035)
    """Metres and radians the shape is moved and turned on the table for the rehearsals after the first."""
    processes: int = 1
    """Processes a plan's seeds are solved in, ahead of their turn (`GraspProblem.plan`; not for the planners
    in `seeds_together`): the same plans, each in about the time of its seeds that fall to one process. 0:
    one per thread the planning process is given (torch's threads outside planning, which plans on one):
    both cores for `benchmarks/plan.py` on 2 cores, one in each of a trial stage's 2 workers there."""
    seeds_together: tuple[str, ...] = ()
    """The learned planners (`planners.METHODS`) that, when a plan's first seed is not taken, solve all its
    other seeds at once, their SLSQP runs in lockstep with each evaluation batched over them
    (`GraspProblem.solve_together`), then take the solutions in turn: four seeds in about the time of two
    solved alone, and a plan that the first seed makes as fast as in turn (docs/experiments.md, "Seeds solved
    together", "The first seed alone, the others together")."""


@dataclass
class Plan:
    q: np.ndarray
    cost: float
    probability: float
    log_prior: float
    min_object_distance: float
    min_table_distance: float
    accepted: bool
    seconds: float
    seeds_tried: int
    """Seeds taken in turn before stopping (the plan is the accepted one, or the best); solved together
    (`PlanSettings.seeds_together`), all of them were solved where it is over 1."""
    diagnostics: list[dict[str, object]] = field(default_factory=list)
    """Per seed: SLSQP's status, message, iterations, the start and end cost of what it minimised (the hinge
    at `solve_beta`), then Eq. 4's cost and the rest of the acceptance rule at its solution."""
    rehearsal: str = "off"
    """The plan's rehearsal on the reconstruction: '' when it lifted it, else why not; 'off' when none ran,
    'off: ' and why where the reconstruction could not be staged for one (`GraspProblem.unrehearsed`)."""
    rehearsals_passed: int = 0
    """Of its `PlanSettings.rehearsals`, how many it passed before the first that failed (all: it lifted)."""


class Rehearsed(NamedTuple):
    """A rehearsal's outcome: '' or why not at the first of its poses that failed, and how many passed."""

    why: str
    passed: int


class Evaluation:
    """One configuration's cost and constraints (`values`), and their `gradients`, formed on first use."""

    def __init__(self, values: dict[str, Any], form: Callable[[], dict[str, np.ndarray]]):
        self.values, self._form = values, form
        self._gradients: dict[str, np.ndarray] | None = None

    @property
    def gradients(self) -> dict[str, np.ndarray]:
        if self._gradients is None:
            self._gradients = self._form()
        return self._gradients


class GraspProblem:
    """One planning problem: a robot, its base, the object's SDF and the scores, as functions of q."""

    def __init__(
        self,
        robot: ArmHand,
        base: np.ndarray,
        frame: ObjectFrame,
        object_sdf: WorldSdf,
        log_h: ConfigScore,
        log_g: ConfigScore,
        settings: PlanSettings = PlanSettings(),
        table_top: float = 0.0,
        object_coarse: WorldSdf | None = None,
        rehearse: Callable[[np.ndarray], Rehearsed] | None = None,
        unrehearsed: str = "off",
        coarse_error: float | None = None,
    ):
        """`object_coarse`: a cheap stand-in for `object_sdf` (say, sampled on a grid) that picks each link's
        few candidate nearest points, where the exact SDF is then evaluated; None evaluates it everywhere.
        `rehearse`: a configuration [23] -> '' if it lifts the modelled object in simulation, else why not;
        asked of each solution that meets the acceptance rule (`PlanSettings.rehearse`); `unrehearsed`: what
        a plan records as its rehearsal when none runs ('off', or 'off: ' and why none could). `coarse_error`:
        metres the stand-in can read above the exact SDF (`collision.SampledSdf.error`); with it the
        acceptance check asks the exact SDF only at link points the stand-in puts within the margin plus
        this, where a collision can be; None: at every link point."""
        self.robot, self.frame, self.s = robot, frame, settings
        self.rehearse, self.unrehearsed = rehearse, unrehearsed
        self.object_coarse, self.coarse_error = object_coarse, coarse_error
        self.base = torch.as_tensor(base, dtype=torch.float64)
        self.object_sdf, self.log_h, self.log_g, self.table_top = object_sdf, log_h, log_g, table_top
        self.bounds = list(zip(robot.lower, robot.upper, strict=True))
        # the arm's base link stands on the table: no joint moves it, so it is no constraint
        fixed = [not robot.arm.ancestors.get(n, [0]) for n in robot.link_names]
        self._fixed_links = torch.tensor(fixed)[:, None]
        self.check: Callable[[], None] | None = None
        """Called at each solver evaluation: a helper's problem raises there once its plan is made."""

    def _scores(
        self, q: torch.Tensor, palm: torch.Tensor | None = None, beta: float | None = None
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Eq. 4's cost [B] (its hinge at `beta`, by default the settings' beta), log h and log g for [B, 23]
        configurations."""
        config = classifier_input(self.robot, q, self.frame, self.base, palm)
        log_h, log_g = self.log_h(config), self.log_g(config)
        beta = self.s.beta if beta is None else beta
        return torch.relu(beta - (log_h + self.s.alpha * log_g)) ** 2, log_h, log_g

    def seed_score(self, q: torch.Tensor) -> torch.Tensor:
        """[B] score of [B, 23] candidate seeds: log h + alpha log g (what Eq. 4's hinge raises), less a
        steep penalty per metre any link comes inside the margin of the table or, by the coarse stand-in,
        of the object; SLSQP rarely recovers from a start deep in a constraint."""
        k = self.robot.state(q, self.base)
        config = classifier_input(self.robot, q, self.frame, self.base, k.palm)
        pts = self.robot.points_of(k)
        near = self._table(pts).flatten(1).amin(1)
        if self.object_coarse is not None:
            near = torch.minimum(near, self.object_coarse(pts).flatten(1).amin(1))
        inside = torch.relu(self.s.margin - near)
        return self.log_h(config) + self.s.alpha * self.log_g(config) - 1e4 * inside

    def _table(self, pts: torch.Tensor) -> torch.Tensor:
        """Table distance of link points [..., L, P, 3]; the links no joint moves count as clear."""
        return table_sdf(pts, self.table_top).masked_fill(self._fixed_links, 1.0)

    def terms(self, q: torch.Tensor) -> dict[str, torch.Tensor]:
        """For [B, 23] q: cost [B], log h, log g, and per link the least object and table distance [B, L]."""
        k = self.robot.state(q, self.base)
        cost, log_h, log_g = self._scores(q, k.palm)
        pts = self.robot.points_of(k)  # [B, L, P, 3]
        near_object, near_table = self._object_distance(pts).amin(-1), self._table(pts).amin(-1)
        return {"cost": cost, "log_h": log_h, "log_g": log_g, "object": near_object, "table": near_table}

    def _object_distance(self, pts: torch.Tensor) -> torch.Tensor:
        """The object's SDF at points [..., 3] for the acceptance check: exact where a point could be inside
        the margin, the stand-in's value where even its error bound keeps the point clear. For an SDF of
        slope at most 1 (`collision.SampledSdf.error`) each point is then clear or not as by the exact one."""
        if self.object_coarse is None or self.coarse_error is None:
            return self.object_sdf(pts)
        value = self.object_coarse(pts)
        ask = value < self.s.margin + self.coarse_error
        if ask.any():
            value = value.masked_scatter(ask, self.object_sdf(pts[ask]))
        return value

    def _nearest(self, pts: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, Callable[[], torch.Tensor]]:
        """Per configuration, link and obstacle (object, table), the point of the link [B, L, P, 3] nearest
        it: its distance [B, 2L], which link point it is [B, 2L], and a function giving the SDF's gradient
        there [B, 2L, 3] (one backward through the SDF, to be called at most once)."""
        b, n_links, n_points = pts.shape[:3]
        rows, links = torch.arange(b)[:, None], torch.arange(n_links)[None]
        table = self._table(pts)  # [B, L, P]
        table_which = table.argmin(-1)
        if self.object_coarse is None:
            candidates = torch.arange(n_points).expand(b, n_links, -1)
            sub = pts.detach().clone().requires_grad_(True)
            near = self.object_sdf(sub)  # [B, L, P]
        else:  # the exact SDF only at each close link's few nearest points by the stand-in
            approx = self.object_coarse(pts)
            k = min(self.s.candidates, n_points)
            candidates = approx.topk(k, -1, largest=False).indices  # [B, L, k]
            close = approx.amin(-1) < self.s.exact_within
            sub = pts[rows[..., None], links[..., None], candidates].detach().requires_grad_(True)
            near = self.object_coarse(sub).clone()
            if close.any():  # every configuration's close points in one query of the network
                near[close] = self.object_sdf(sub[close])
        best = near.argmin(-1)
        distance = torch.cat([near[rows, links, best], table[rows, links, table_which]], 1).detach()
        which = torch.cat([candidates[rows, links, best], table_which], 1)

        def gradient() -> torch.Tensor:
            (grads,) = torch.autograd.grad(near.sum(), sub)  # each point's value depends on it alone
            up = torch.tensor([0.0, 0.0, 1.0], dtype=pts.dtype).expand(b, n_links, 3)  # the table's gradient
            return torch.cat([grads[rows, links, best], up], 1)

        return distance, which, gradient

    def _evaluate(self, xs: np.ndarray) -> list[Evaluation]:
        """For each row of xs [B, 23]: the cost and constraints, from one FK pass of them all, with their
        gradients formed from the same pass only when first asked (SLSQP asks at about half the points it
        evaluates: its line search's rejected steps need values alone). A link's constraint is its nearest
        point's SDF (the min over its points), so its gradient is that SDF's gradient times the point's
        Jacobian."""
        q = torch.tensor(xs, dtype=torch.float64, requires_grad=True)
        k = self.robot.state(q, self.base)
        cost = self._scores(q, k.palm, self.s.solve_beta)[0]
        with torch.no_grad():  # the constraints' gradients come from the geometric Jacobian, not autograd
            pts = self.robot.points_of(k)
        distance, which, sdf_gradient = self._nearest(pts)
        n_links = len(self.robot.link_names)
        links = torch.arange(2 * n_links) % n_links

        @cache  # every row's at once: one backward each through the cost and the SDF
        def gradients() -> list[dict[str, np.ndarray]]:
            (cost_grad,) = torch.autograd.grad(cost.sum(), q)  # each row's cost depends on its q alone
            sdf_grad = sdf_gradient()
            return [
                {"cost": cost_grad[r].numpy(),
                 "cons": torch.einsum("ci,cij->cj", sdf_grad[r],
                                      self.robot.jacobian_of(k, links, which[r], r)).numpy()}
                for r in range(len(xs))
            ]  # fmt: skip

        return [
            Evaluation(
                {"cost": cost[row].item(), "cons": (distance[row] - self.s.margin).numpy()},
                lambda row=row: gradients()[row],
            )
            for row in range(len(xs))
        ]

    def _values_and_gradients(self, xs: np.ndarray) -> list[tuple[dict[str, Any], dict[str, np.ndarray]]]:
        """`_evaluate`'s values and gradients of each row of xs [B, 23], the gradients formed at once."""
        return [(e.values, e.gradients) for e in self._evaluate(xs)]

    def _minimize(
        self, q0: np.ndarray, evaluate: Callable[[np.ndarray], Evaluation]
    ) -> tuple[np.ndarray, dict[str, object]]:
        """SLSQP from q0 with `evaluate` (x -> its `Evaluation`); constraints: every link's minimum distance
        to object and table above the margin."""
        cache: dict[bytes, Evaluation] = {}

        def at(x: np.ndarray) -> Evaluation:
            if self.check is not None:
                self.check()
            key = x.tobytes()
            if key not in cache:  # SLSQP asks for the values and the gradients at the same x separately
                cache.clear()
                cache[key] = evaluate(x)
            return cache[key]

        start = at(q0).values["cost"]
        res = minimize(
            lambda x: at(x).values["cost"],
            q0,
            jac=lambda x: at(x).gradients["cost"],
            method="SLSQP",
            bounds=self.bounds,
            constraints=[
                {
                    "type": "ineq",
                    "fun": lambda x: at(x).values["cons"],
                    "jac": lambda x: at(x).gradients["cons"],
                }
            ],
            options={"maxiter": self.s.max_iterations, "ftol": self.s.ftol},
        )
        x = np.clip(res.x, self.robot.lower, self.robot.upper)
        info = {"status": int(res.status), "message": str(res.message), "iterations": int(res.nit),
                "start_cost": float(start), "end_cost": float(at(x).values["cost"])}  # fmt: skip
        return x, info

    def solve(self, q0: np.ndarray) -> tuple[np.ndarray, dict[str, object]]:
        """SLSQP from q0 (`_minimize`), its evaluations one at a time."""
        return self._minimize(q0, lambda x: self._evaluate(x[None])[0])

    def solve_together(self, starts: list[np.ndarray]) -> list[tuple[np.ndarray, dict[str, object]]]:
        """`solve` from each start, the SLSQP runs in lockstep with their evaluations batched
        (`lockstep.in_lockstep`): each run takes the steps it would alone, up to the batch's rounding."""
        if len(starts) < 2:
            return [self.solve(q0) for q0 in starts]
        jobs = [partial(self._minimize, q0) for q0 in starts]
        # each batch's gradients formed at once: the solvers' threads would otherwise share one backward
        return in_lockstep(jobs, lambda xs: [Evaluation(v, partial(dict, g)) for v, g in
                                             self._values_and_gradients(xs)])  # fmt: skip

    def _why_not(self, h: float, cost: float, near: dict[str, tuple[float, str]]) -> str:
        """Why a solution misses the acceptance rule, in words ('' when it meets it)."""
        why = [f"{link} {(self.s.margin - d) * 1000:.1f} mm inside the margin of the {what}"
               for what, (d, link) in near.items() if not self._clear(d)]  # fmt: skip
        if h <= self.s.accept_probability:
            why.append(f"h {h:.2f} <= {self.s.accept_probability}")
        if cost >= self.s.accept_cost:
            why.append(f"cost {cost:.2f} >= {self.s.accept_cost}")
        return "; ".join(why)

    def _rank(self, plan: Plan) -> tuple[bool, float, float]:
        """Collision-free first, then lower cost, then higher success probability."""
        clear = self._clear(plan.min_object_distance) and self._clear(plan.min_table_distance)
        return clear, -plan.cost, plan.probability

    def _clear(self, distance: float) -> bool:
        """Whether a link this far (m) from the object or table keeps the margin, to within the solver's
        tolerance (0.1 mm)."""
        return distance >= self.s.margin - 1e-4

    def _outcome(self, i: int, x: np.ndarray, info: dict[str, object]) -> tuple[Plan, dict[str, object]]:
        """Seed i's solution x checked against the acceptance rule and, where it meets it and plans are
        rehearsed, rehearsed; with its diagnostics (SLSQP's `info` and the rule's terms)."""
        with torch.no_grad():
            t = self.terms(torch.tensor(x[None], dtype=torch.float64))
        near = {what: (t[what][0].min().item(), self.robot.link_names[int(t[what][0].argmin())])
                for what in ("object", "table")}  # fmt: skip
        h, cost = float(np.exp(t["log_h"][0].item())), t["cost"][0].item()
        (d_object, link_object), (d_table, link_table) = near["object"], near["table"]
        clear = self._clear(d_object) and self._clear(d_table)
        accepted = clear and h > self.s.accept_probability and cost < self.s.accept_cost
        info |= {"probability": h, "cost": cost, "object_clearance_m": d_object,
                 "object_nearest_link": link_object, "table_clearance_m": d_table,
                 "table_nearest_link": link_table, "not_accepted": self._why_not(h, cost, near)}  # fmt: skip
        plan = Plan(x, cost, h, t["log_g"][0].item(), d_object, d_table, accepted, 0.0, i + 1,
                    rehearsal=self.unrehearsed)  # fmt: skip
        if accepted and self.rehearse is not None:
            plan.rehearsal, plan.rehearsals_passed = self.rehearse(x)
            info["rehearsal"] = plan.rehearsal or "lifted"
            info["rehearsals_passed"] = plan.rehearsals_passed
        return plan, info

    def starts(self, seeds: list[np.ndarray]) -> list[np.ndarray]:
        """The seeds `plan` solves from: the first `max_seeds`, within the joint limits."""
        return [np.clip(seed, self.robot.lower, self.robot.upper) for seed in seeds[: self.s.max_seeds]]

    def attempt(self, i: int, start: np.ndarray) -> tuple[Plan, dict[str, object]]:
        """Seed i solved from its start, checked and rehearsed (`_outcome`): a function of i and the start
        alone, so another process holding this problem can make it ahead of its turn (`plan`'s shares)."""
        return self._outcome(i, *self.solve(start))

    def _outcomes(
        self, starts: list[np.ndarray], together: bool, shares: list[forked.Share[Any]]
    ) -> Iterator[tuple[Plan, dict[str, object]]]:
        """Each seed's `_outcome`, in turn; `plan` stops taking them once one is taken."""
        if not together:
            yield from forked.in_order(lambda i: self.attempt(i, starts[i]), len(starts), shares)
            return
        solved: dict[int, tuple[np.ndarray, dict[str, object]]] = {}
        for i, start in enumerate(starts):
            if i == 1:  # the first seed was not taken: solve every other one at once
                solved = dict(enumerate(self.solve_together(starts[1:]), start=1))
            yield self._outcome(i, *(solved.pop(i) if i in solved else self.solve(start)))

    def plan(
        self, seeds: list[np.ndarray], together: bool = False, shares: list[forked.Share[Any]] | None = None
    ) -> Plan:
        """Solve from each seed in turn until one is accepted (h above the threshold, cost below the bound and
        no collision) and, with `rehearse`, lifts the modelled object in its rehearsal; else the accepted one
        that passed the most of its rehearsals (the first of those), else the best feasible solution found,
        marked not accepted. `together`: the first seed is solved alone, as in turn; if it is not taken, all
        the others are solved at once (`solve_together`), then their solutions taken in turn as above. Each
        of those runs is the one it would be alone up to the batch's float rounding, which a rehearsal, like
        any simulation, can turn into another outcome. `shares` (not with `together`): other processes holding
        this problem and these seeds, each making its part of the `attempt`s ahead (`forked.in_order`: seed i
        in process i % (len(shares) + 1), this one the 0th), taken in turn as above: the same plan, in about
        the time of the seeds this process solves."""
        t0, best, dropped, diagnostics = time.perf_counter(), None, None, []
        starts = self.starts(seeds)
        with contextlib.closing(self._outcomes(starts, together, shares or [])) as outcomes:
            for plan, info in outcomes:
                diagnostics.append(info)
                if plan.accepted and self.rehearse is not None and plan.rehearsal:
                    # met the rule but dropped the object: keep it in hand, try the next seed
                    if dropped is None or plan.rehearsals_passed > dropped.rehearsals_passed:
                        dropped = plan  # the one that held the shape at more of its poses, first on ties
                    continue
                if best is None or plan.accepted or self._rank(plan) > self._rank(best):
                    best = plan
                if plan.accepted:
                    break
            else:  # no seed both met the rule and passed its rehearsal
                best = dropped if dropped is not None else best
        if best is None:
            raise ValueError("grasp synthesis needs at least one seed")
        best.seconds, best.diagnostics, best.seeds_tried = (
            time.perf_counter() - t0,
            diagnostics,
            len(diagnostics),
        )
        return best
