"""Grasp synthesis behind its constraint interface, with analytic stand-ins for the learned parts: an
optimisation from a colliding seed ends collision-free, within the joint limits, at a lower cost."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from functools import partial

import numpy as np
import pytest
import torch

from recongen.volume import DEFAULT_VOLUME
from recontrain.planning.collision import SampledSdf
from recontrain.planning.forked import Helper
from recontrain.planning.frames import ObjectFrame, classifier_input
from recontrain.planning.planners import arm_base
from recontrain.planning.robot_model import ArmHand
from recontrain.planning.seeding import arm_ik
from recontrain.planning.synthesis import Evaluation, GraspProblem, Plan, PlanSettings, Rehearsed


@pytest.fixture(scope="module")
def robot() -> ArmHand:
    return ArmHand(points_per_link=32)


def _base() -> np.ndarray:
    return arm_base()


SEED = np.array([0.0, 0.9, 0.0, -1.2, 0.0, 1.0, 0.0] + [0.0, 0.6, 0.3, 0.2] * 3 + [0.8, 0.4, 0.3, 0.3])


def test_from_a_colliding_seed_to_a_clear_lower_cost_plan(robot: ArmHand) -> None:
    base = torch.tensor(_base())
    q0 = torch.tensor(SEED[None])
    palm = robot.palm(q0, base)[0]
    centre = palm[:3, 3] + 0.06 * palm[:3, 2]  # the ball sits in the hand, between the fingers
    radius = 0.05

    def ball(points: torch.Tensor) -> torch.Tensor:
        return torch.linalg.norm(points - centre, dim=-1) - radius

    frame = ObjectFrame(np.eye(3), np.zeros(3), centre.numpy(), 1 / 0.12)
    target = torch.tensor([0.0, 0.0, 1.3])  # object-frame palm target: above the ball, out of it

    def log_h(config: torch.Tensor) -> torch.Tensor:
        return -((config[:, :3] - target) ** 2).sum(-1)

    problem = GraspProblem(robot, _base(), frame, ball, log_h, lambda c: torch.zeros(len(c)),
                           PlanSettings(alpha=0.0, beta=0.0, margin=0.002, max_iterations=80))  # fmt: skip
    start = problem.terms(q0)
    assert start["object"].min() < 0  # the seed penetrates the ball
    plan = problem.plan([SEED])
    assert plan.min_object_distance >= 0.002 - 1e-4 and plan.min_table_distance >= 0.002 - 1e-4
    assert np.all(plan.q >= robot.lower - 1e-9) and np.all(plan.q <= robot.upper + 1e-9)
    assert plan.cost < start["cost"].item()
    assert plan.diagnostics[0]["start_cost"] == pytest.approx(start["cost"].item())


def test_a_solve_beta_above_beta_raises_the_score_past_where_eq4_stops(robot: ArmHand) -> None:
    far = torch.tensor([3.0, 0.0, 0.5], dtype=torch.float64)  # no object near: only the score moves q

    def ball(points: torch.Tensor) -> torch.Tensor:
        return torch.linalg.norm(points - far, dim=-1) - 0.05

    frame = ObjectFrame(np.eye(3), np.zeros(3), np.array([0.6, 0.0, 0.3]), 8.0)
    start = classifier_input(robot, torch.tensor(SEED[None]), frame, torch.tensor(_base()))[0, :3]
    target = start + torch.tensor([0.6, 0.0, -0.8])  # log h = -1 at the seed: past Eq. 4's beta = -2

    def log_h(config: torch.Tensor) -> torch.Tensor:
        return -((config[:, :3] - target) ** 2).sum(-1)

    def plan(solve_beta: float | None) -> tuple[float, float]:
        s = PlanSettings(alpha=0.0, margin=0.002, max_iterations=80, solve_beta=solve_beta)
        p = GraspProblem(robot, _base(), frame, ball, log_h, lambda c: torch.zeros(len(c)), s).plan([SEED])
        return float(np.log(p.probability)), p.cost

    at_beta, cost_at_beta = plan(None)
    beyond, cost_beyond = plan(0.0)
    assert at_beta == pytest.approx(-1.0, abs=1e-6) and cost_at_beta == 0.0  # Eq. 4 met at the seed: no step
    assert beyond > -0.1  # the solver's hinge at 0 keeps pulling the palm to the target
    assert cost_beyond == 0.0  # the reported cost, the acceptance rule's, is Eq. 4's at beta = -2


def _ball_lattice(frame: ObjectFrame, radius: float) -> SampledSdf:
    """The SDF of a ball of `radius` metres at the frame's centre, sampled on a 16^3 lattice over the volume,
    as the planners sample the learned SDF."""
    axes = [np.linspace(DEFAULT_VOLUME.lo[k], DEFAULT_VOLUME.hi[k], 16) for k in range(3)]
    nodes = np.stack(np.meshgrid(*axes, indexing="ij"), -1)  # object frame: the ball's centre at 0
    values = torch.tensor(np.linalg.norm(nodes, axis=-1) - radius * frame.scale)
    return SampledSdf(values, DEFAULT_VOLUME, frame, align_corners=True)


def test_the_acceptance_check_asks_the_exact_sdf_only_where_the_lattice_cannot_vouch(robot: ArmHand) -> None:
    q0 = torch.tensor(SEED[None])
    palm = robot.palm(q0, torch.tensor(_base()))[0]
    centre = (palm[:3, 3] + 0.07 * palm[:3, 2] + 0.03 * palm[:3, 0]).numpy()  # near the fingers, not on them
    frame = ObjectFrame(np.eye(3), np.zeros(3), centre, 1 / 0.12)
    asked = []

    def ball(points: torch.Tensor) -> torch.Tensor:
        asked.append(points[..., 0].numel())
        return torch.linalg.norm(points - torch.as_tensor(centre).to(points), dim=-1) - 0.04

    lattice = _ball_lattice(frame, 0.04)
    settings = PlanSettings(margin=0.005)
    terms = {}
    for error in (None, lattice.error):
        asked.clear()
        problem = GraspProblem(robot, _base(), frame, ball, lambda c: torch.zeros(len(c)),
                               lambda c: torch.zeros(len(c)), settings, object_coarse=lattice,
                               coarse_error=error)  # fmt: skip
        terms[error] = (problem.terms(q0)["object"][0], sum(asked))
    (exact, every), (checked, fewer) = terms[None], terms[lattice.error]
    assert fewer < every  # the links the lattice vouches for are not asked
    assert torch.equal(exact < 0.005, checked < 0.005)  # yet each link is clear or not as by the exact SDF
    inside = exact < 0.005
    assert inside.any() and torch.equal(checked[inside], exact[inside])  # each colliding link's nearest asked


def test_a_looser_tolerance_ends_a_seed_in_fewer_iterations(robot: ArmHand) -> None:
    frame = ObjectFrame(np.eye(3), np.zeros(3), np.array([0.6, 0.0, 0.3]), 8.0)
    start = classifier_input(robot, torch.tensor(SEED[None]), frame, torch.tensor(_base()))[0, :3]
    target = start + torch.tensor([0.3, 0.2, -0.4])

    def far_ball(points: torch.Tensor) -> torch.Tensor:  # no object near: only the score moves q
        return torch.linalg.norm(points - torch.tensor([3.0, 0.0, 0.5]).to(points), dim=-1) - 0.05

    def log_h(config: torch.Tensor) -> torch.Tensor:
        return -((config[:, :3] - target) ** 2).sum(-1)

    def no_prior(config: torch.Tensor) -> torch.Tensor:
        return torch.zeros(len(config))

    def iterations(ftol: float) -> int:
        s = PlanSettings(alpha=0.0, margin=0.002, max_iterations=80, solve_beta=0.0, ftol=ftol)
        p = GraspProblem(robot, _base(), frame, far_ball, log_h, no_prior, s).plan([SEED])
        return int(p.diagnostics[0]["iterations"])  # type: ignore[call-overload]

    tight, loose = iterations(1e-10), iterations(1e-2)
    assert 1 <= loose < tight


def test_gradients_match_finite_differences(robot: ArmHand) -> None:
    centre = torch.tensor([-0.05, 0.0, 0.35], dtype=torch.float64)

    def ball(points: torch.Tensor) -> torch.Tensor:
        return torch.linalg.norm(points - centre, dim=-1) - 0.08

    frame = ObjectFrame(np.eye(3), np.zeros(3), centre.numpy(), 8.0)
    problem = GraspProblem(robot, _base(), frame, ball, lambda c: -(c[:, :6] ** 2).sum(-1) / 10,
                           lambda c: -(c[:, 6:] ** 2).sum(-1), PlanSettings(beta=0.0))  # fmt: skip
    x = SEED + np.random.default_rng(0).normal(0, 0.05, 23)
    _, grads = problem._values_and_gradients(x[None])[0]
    eps = 1e-6
    for j in range(23):
        dx = np.zeros(23)
        dx[j] = eps
        hi, lo = (v for v, _ in problem._values_and_gradients(np.stack([x + dx, x - dx])))
        assert (hi["cost"] - lo["cost"]) / (2 * eps) == pytest.approx(grads["cost"][j], rel=1e-4, abs=1e-6)
        fd = (hi["cons"] - lo["cons"]) / (2 * eps)  # the nearest point does not change within eps here
        assert np.allclose(fd, grads["cons"][:, j], rtol=1e-4, atol=1e-6)


def test_config_is_the_palm_pose_in_the_object_frame(robot: ArmHand) -> None:
    frame = ObjectFrame(np.eye(3), np.zeros(3), np.array([0.0, 0.0, 0.5]), 2.0)
    q = torch.tensor(SEED[None])
    config = classifier_input(robot, q, frame, torch.tensor(_base()))[0]
    palm = robot.palm(q, torch.tensor(_base()))[0]
    assert torch.allclose(config[:3], (palm[:3, 3] - torch.tensor([0.0, 0.0, 0.5])) * 2.0)
    assert config.shape == (14,)


def test_arm_ik_reaches_a_reachable_palm_pose(robot: ArmHand) -> None:
    base = _base()
    q = SEED.copy()
    q[:7] += np.array([0.3, -0.2, 0.2, 0.3, -0.2, -0.3, 0.4])
    target = robot.palm(torch.tensor(q[None]), torch.tensor(base))[0].numpy()
    got = arm_ik(robot, target, base)
    reached = robot.palm(torch.tensor(np.concatenate([got, q[7:]])[None]), torch.tensor(base))[0].numpy()
    assert np.abs(reached[:3, 3] - target[:3, 3]).max() < 1e-3
    assert np.abs(reached[:3, :3] - target[:3, :3]).max() < 1e-2
    assert np.all(got >= robot.arm.lower) and np.all(got <= robot.arm.upper)
    far = target.copy()
    far[:3, 3] += [5.0, 0.0, 0.0]  # out of reach: the batch solves it as far as it goes, the rest unharmed
    batch = arm_ik(robot, np.stack([far, target, target]), base)
    assert batch.shape == (3, 7) and np.array_equal(batch[1], got) and np.array_equal(batch[2], got)
    assert np.array_equal(batch[0], arm_ik(robot, far, base))


def test_seeds_from_the_prior_put_the_palm_at_the_sampled_config(robot: ArmHand) -> None:
    from sklearn.mixture import GaussianMixture

    from recontrain.models.prior import TorchPrior
    from recontrain.planning.frames import PROXIMAL_COLUMNS
    from recontrain.planning.seeding import palm_target, prior_seeds

    frame = ObjectFrame(np.eye(3), np.zeros(3), np.array([0.0, 0.0, 0.15]), 8.0)
    rng = np.random.default_rng(0)
    configs = np.concatenate([rng.normal([0, -0.8, 0], 0.05, (200, 3)), rng.normal([0, 0, 0], 0.05, (200, 3)),
                              rng.normal(0.5, 0.05, (200, 8))], 1)  # fmt: skip
    prior = TorchPrior(GaussianMixture(2, random_state=0).fit(configs))
    samples = prior.sample(prior.side_component, 2, np.random.default_rng(1))
    seeds = prior_seeds(prior, robot, frame, _base(), 2, np.random.default_rng(1))
    assert len(seeds) == 2 and all(s.shape == (23,) for s in seeds)
    lo, hi = robot.lower[PROXIMAL_COLUMNS], robot.upper[PROXIMAL_COLUMNS]
    for s, sample in zip(seeds, samples, strict=True):
        assert np.allclose(s[PROXIMAL_COLUMNS], np.clip(sample[6:], lo, hi))  # the sampled preshape
        palm = robot.palm(torch.tensor(s[None]), torch.tensor(_base()))[0].numpy()
        assert palm[2, 3] >= 0.0  # above the table
        target = palm_target(sample, frame)
        target[2, 3] = max(target[2, 3], 0.05)
        assert np.linalg.norm(palm[:3, 3] - target[:3, 3]) < 0.02  # reachable here: the IK gets there
    # scored seeds: the best of the pool by the score, best first, drawn from the whole mixture when asked
    height = lambda q: robot.palm(q, torch.tensor(_base()))[:, 2, 3]  # noqa: E731 - the score: palm height
    best = prior_seeds(prior, robot, frame, _base(), 3, np.random.default_rng(2), score=height, pool=8,
                       component=None)  # fmt: skip
    heights = height(torch.tensor(np.stack(best))).numpy()
    assert len(best) == 3 and np.all(np.diff(heights) <= 1e-12)
    pool = prior_seeds(prior, robot, frame, _base(), 24, np.random.default_rng(2), component=None)
    assert heights[0] >= height(torch.tensor(np.stack(pool))).numpy().max() - 1e-9


def _accepted_everywhere(robot: ArmHand, rehearse, unrehearsed: str = "off") -> GraspProblem:  # type: ignore[no-untyped-def]
    """No object near, h = 0.9 everywhere: every seed's solution meets the acceptance rule where it starts."""
    far = torch.tensor([3.0, 0.0, 0.5], dtype=torch.float64)
    frame = ObjectFrame(np.eye(3), np.zeros(3), np.array([0.6, 0.0, 0.3]), 8.0)
    return GraspProblem(
        robot, _base(), frame, lambda p: torch.linalg.norm(p - far, dim=-1) - 0.05,
        lambda c: 0 * c.sum(-1) + float(np.log(0.9)), lambda c: torch.zeros(len(c)),
        PlanSettings(alpha=0.0, margin=0.002), rehearse=rehearse, unrehearsed=unrehearsed,
    )  # fmt: skip


SEEDS = [SEED, SEED + np.r_[0.1, np.zeros(22)], SEED + np.r_[-0.1, np.zeros(22)]]


def test_a_plan_dropped_in_its_rehearsal_gives_way_to_the_next_seed(robot: ArmHand) -> None:
    tried: list[np.ndarray] = []

    def rehearse(q: np.ndarray) -> Rehearsed:
        tried.append(q)
        return Rehearsed("object not lifted", 0) if len(tried) == 1 else Rehearsed("", 1)

    plan = _accepted_everywhere(robot, rehearse).plan(SEEDS)
    assert plan.accepted and plan.rehearsal == "" and plan.seeds_tried == 2
    assert np.array_equal(plan.q, tried[1])
    assert [d["rehearsal"] for d in plan.diagnostics] == ["object not lifted", "lifted"]


def test_with_no_plan_passing_its_rehearsal_the_first_of_equals_is_kept(robot: ArmHand) -> None:
    tried: list[np.ndarray] = []

    def rehearse(q: np.ndarray) -> Rehearsed:
        tried.append(q)
        return Rehearsed("only 1 finger(s) touching", 0)

    plan = _accepted_everywhere(robot, rehearse).plan(SEEDS)
    assert plan.accepted and plan.rehearsal == "only 1 finger(s) touching" and plan.seeds_tried == 3
    assert np.array_equal(plan.q, tried[0])
    unrehearsed = _accepted_everywhere(robot, None).plan(SEEDS)
    assert unrehearsed.seeds_tried == 1 and unrehearsed.rehearsal == "off"
    assert np.array_equal(unrehearsed.q, plan.q)
    why = "off: no reconstructed surface above the table"  # what the planners say when none can be staged
    assert _accepted_everywhere(robot, None, why).plan(SEEDS).rehearsal == why


def test_with_no_plan_passing_every_rehearsal_the_one_passing_most_is_kept(robot: ArmHand) -> None:
    tried: list[np.ndarray] = []
    passed = [0, 2, 2]  # the second and third seeds' plans lift the shape where seen and once moved

    def rehearse(q: np.ndarray) -> Rehearsed:
        tried.append(q)
        return Rehearsed(
            f"object not lifted (moved, rehearsal {passed[len(tried) - 1] + 1})", passed[len(tried) - 1]
        )

    plan = _accepted_everywhere(robot, rehearse).plan(SEEDS)
    assert plan.seeds_tried == 3 and plan.rehearsals_passed == 2 and np.array_equal(plan.q, tried[1])
    assert plan.rehearsal == "object not lifted (moved, rehearsal 3)"
    assert [d["rehearsals_passed"] for d in plan.diagnostics] == passed


def _ball_problem(
    robot: ArmHand, coarse: bool, rehearse: Callable[[np.ndarray], Rehearsed] | None = None
) -> GraspProblem:
    """A ball in the hand of SEED, the palm drawn to a point above it; with `coarse`, the ball's SDF also
    sampled on a lattice, so that each link's nearest points are picked by it as the learned SDF's are."""
    palm = robot.palm(torch.tensor(SEED[None]), torch.tensor(_base()))[0]
    centre = palm[:3, 3] + 0.06 * palm[:3, 2]
    frame = ObjectFrame(np.eye(3), np.zeros(3), centre.numpy(), 1 / 0.12)

    def ball(points: torch.Tensor) -> torch.Tensor:
        return torch.linalg.norm(points - centre.to(points), dim=-1) - 0.05

    lattice = _ball_lattice(frame, 0.05) if coarse else None
    target = torch.tensor([0.0, 0.0, 1.3])

    def log_h(config: torch.Tensor) -> torch.Tensor:
        return -((config[:, :3] - target) ** 2).sum(-1)

    s = PlanSettings(alpha=0.0, beta=0.0, margin=0.002, max_iterations=40, max_seeds=3)
    error = None if lattice is None else lattice.error
    return GraspProblem(robot, _base(), frame, ball, log_h, lambda c: torch.zeros(len(c)), s,
                        object_coarse=lattice, coarse_error=error, rehearse=rehearse)  # fmt: skip


def _dropping_the_first() -> Callable[[np.ndarray], Rehearsed]:
    """A rehearsal that drops the first plan it is given and lifts every later one."""
    calls: list[np.ndarray] = []

    def rehearse(q: np.ndarray) -> Rehearsed:
        calls.append(q)
        return Rehearsed("object not lifted", 0) if len(calls) == 1 else Rehearsed("", 1)

    return rehearse


@pytest.mark.parametrize("coarse", [False, True])
def test_a_batch_of_configurations_is_evaluated_as_each_alone(robot: ArmHand, coarse: bool) -> None:
    problem = _ball_problem(robot, coarse)
    xs = np.stack(SEEDS) + np.random.default_rng(1).normal(0, 0.02, (3, 23))
    together = problem._values_and_gradients(xs)
    for x, (values, grads) in zip(xs, together, strict=True):
        alone_values, alone_grads = problem._values_and_gradients(x[None])[0]
        assert values["cost"] == pytest.approx(alone_values["cost"], rel=1e-9, abs=1e-12)
        for got, want in ((values["cons"], alone_values["cons"]), (grads["cost"], alone_grads["cost"]),
                          (grads["cons"], alone_grads["cons"])):  # fmt: skip
            assert np.allclose(got, want, rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("coarse", [False, True])
def test_a_solve_forms_gradients_only_where_asked_and_ends_as_with_all_of_them(
    robot: ArmHand, coarse: bool
) -> None:
    problem = _ball_problem(robot, coarse)
    counts = {"evaluated": 0, "formed": 0}

    def eager(x: np.ndarray) -> Evaluation:
        values, grads = problem._values_and_gradients(x[None])[0]
        return Evaluation(values, partial(dict, grads))

    def counted(x: np.ndarray) -> Evaluation:
        (lazy,) = problem._evaluate(x[None])
        counts["evaluated"] += 1

        def form() -> dict[str, np.ndarray]:
            counts["formed"] += 1
            return lazy.gradients

        return Evaluation(lazy.values, form)

    want = problem._minimize(SEED, eager)
    got = problem._minimize(SEED, counted)
    assert np.array_equal(got[0], want[0]) and got[1] == want[1]  # the same steps, to the bit
    assert 0 < counts["formed"] < counts["evaluated"]  # the line search's rejected points had values alone


@pytest.mark.parametrize("first_lifts", [True, False])
def test_together_the_first_seed_is_solved_alone_and_the_rest_only_if_it_is_not_taken(
    robot: ArmHand, first_lifts: bool
) -> None:
    lifted, dropped = Rehearsed("", 1), Rehearsed("object not lifted", 0)
    outcomes = iter([lifted] if first_lifts else [dropped, lifted])
    problem = _accepted_everywhere(robot, lambda q: next(outcomes))
    batches: list[int] = []
    solve_together = problem.solve_together

    def counted(starts: list[np.ndarray]) -> list[tuple[np.ndarray, dict[str, object]]]:
        batches.append(len(starts))
        return solve_together(starts)

    problem.solve_together = counted  # type: ignore[method-assign]
    plan = problem.plan(SEEDS, together=True)
    assert batches == ([] if first_lifts else [len(SEEDS) - 1])  # the others at once, once
    assert plan.seeds_tried == (1 if first_lifts else 2) and plan.rehearsal == ""
    assert len(plan.diagnostics) == plan.seeds_tried  # what was solved but not taken is not recorded


def test_seeds_solved_together_give_the_plan_of_seeds_solved_in_turn(robot: ArmHand) -> None:
    # the first seed's plan dropped, so that the others are solved in lockstep
    in_turn = _ball_problem(robot, True, _dropping_the_first()).plan(SEEDS)
    together = _ball_problem(robot, True, _dropping_the_first()).plan(SEEDS, together=True)
    assert in_turn.seeds_tried == 2
    assert together.seeds_tried == in_turn.seeds_tried and together.accepted == in_turn.accepted
    assert np.allclose(together.q, in_turn.q, atol=1e-6)
    iterations = [[d["iterations"] for d in p.diagnostics] for p in (in_turn, together)]
    assert iterations[0] == iterations[1]
    solved = _ball_problem(robot, coarse=True).solve_together(list(np.stack(SEEDS)))
    for start, (x, info) in zip(SEEDS, solved, strict=True):
        alone, alone_info = _ball_problem(robot, coarse=True).solve(start)
        assert np.allclose(x, alone, atol=1e-6) and info["iterations"] == alone_info["iterations"]


def test_seeds_made_ahead_in_a_helper_give_the_plan_made_here(robot: ArmHand) -> None:
    # a rehearsal that lifts only the third seed's solution, so that every seed is taken in turn
    problem = _ball_problem(robot, True)
    third = problem.solve(problem.starts(SEEDS)[2])[0]

    def rehearse(q: np.ndarray) -> Rehearsed:
        return Rehearsed("", 1) if np.array_equal(q, third) else Rehearsed("object not lifted", 0)

    here = _ball_problem(robot, True, rehearse)

    def serve(job: int, check: Callable[[], None]) -> Iterator[tuple[Plan, dict[str, object]]]:
        starts = here.starts(SEEDS)
        for i in range(job, len(starts), 2):
            yield here.attempt(i, starts[i])

    helper = Helper(serve)
    try:
        ahead = here.plan(SEEDS, shares=[helper.start(1)])  # seed 1 in the helper, 0 and 2 here
    finally:
        helper.close()
    alone = _ball_problem(robot, True, rehearse).plan(SEEDS)
    assert alone.seeds_tried == ahead.seeds_tried == 3 and alone.rehearsal == ahead.rehearsal == ""
    assert np.array_equal(ahead.q, alone.q)
    assert ahead.diagnostics == alone.diagnostics  # the helper's seed recorded as if solved here
