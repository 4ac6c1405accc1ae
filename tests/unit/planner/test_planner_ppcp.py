import numpy as np
import pytest

from planner import solve
from planner.bench import memory_example
from planner.exact import belief_dp, land_when_good_dp, one_slot_dp
from planner.policy import FlyTo, Land, ReturnToBase, expected_cost, rollout
from planner.ppcp import PPCPSolver, _lookup, solve_ppcp
from planner.problem import LandingProblem, random_problem


def test_paper_example_five_searches_with_the_papers_initial_values(example):
    solver = PPCPSolver(example, 0, heuristic="deterministic", log_pivots=16)
    assert solver.run()
    # start; [S1; 0, u]; start; [S2; u, 0]; start  (location, bad bitmask, memory)
    assert solver.pivots() == [(0, 0, 0), (1, 0b01, 0), (0, 0, 0), (2, 0b10, 0), (0, 0, 0)]
    assert solver.value(0, 0, 0) == pytest.approx(27.75)
    assert solver.value(1, 0b01, 0) == pytest.approx(26.5)  # site 1's bad branch
    assert solver.value(2, 0b10, 0) == pytest.approx(25.5)  # site 2's bad branch
    assert solver.policy() == FlyTo(0, Land(0), FlyTo(1, Land(1), ReturnToBase()))


def test_paper_example_with_tight_initial_values(example):
    plan = solve_ppcp(example)
    assert plan.converged and plan.expected_cost == pytest.approx(27.75)
    assert plan.stats["searches"] == 2  # the bound is exact on site 1's bad branch


def _check(pr, kind):
    exact_value = belief_dp(pr)[0]
    lwg, one_slot = land_when_good_dp(pr), one_slot_dp(pr)
    tol = 1e-7 * exact_value
    p0, p1 = solve_ppcp(pr, 0), solve_ppcp(pr, 1)
    for plan in (p0, p1):
        assert plan.converged
        # The tree's true cost: never below full memory, never above PPCP's own (pessimistic) estimate.
        assert exact_value - tol <= plan.evaluated_cost <= plan.expected_cost + tol
    if kind == "violated":
        return 0
    assert p0.expected_cost <= lwg + tol  # no memoryless policy beats memoryless PPCP
    assert p1.expected_cost <= one_slot + tol  # nor a policy remembering the last good site, with one slot
    assert p1.expected_cost <= p0.expected_cost + tol
    if lwg <= exact_value + tol:  # Theorem 1's condition: an optimal policy lands at every good site
        assert p0.expected_cost == pytest.approx(exact_value, rel=1e-9)
        assert p0.evaluated_cost == pytest.approx(exact_value, rel=1e-9)
    if kind == "paper":  # the notes' claim: the fixed point is the land-when-good optimum
        assert p0.expected_cost == pytest.approx(lwg, rel=1e-9)
        assert p0.evaluated_cost == pytest.approx(p0.expected_cost, rel=1e-9)
    return int(lwg <= exact_value + tol)


@pytest.mark.parametrize("n", range(2, 10))
def test_matches_oracles_on_random_instances(n, asymmetric):
    # 3 x 20 instances per size (480 in all): the paper's generator, asymmetric costs with clear
    # preferences, and asymmetric costs whose cheap returns break them.
    theorem_holds = 0
    for seed in range(20):
        theorem_holds += _check(random_problem(n, seed), "paper")
        theorem_holds += _check(asymmetric(n, 100 + seed), "asymmetric")
        _check(asymmetric(n, 700 + seed, clear=False), "violated")
    assert theorem_holds >= 20  # the paper's instances at least


def test_memory_slot_lowers_expected_cost():
    pr = memory_example()
    p0, p1, p2 = (solve_ppcp(pr, k) for k in (0, 1, 2))
    exact_value = belief_dp(pr)[0]
    assert p0.expected_cost == pytest.approx(145.4)
    assert p1.expected_cost == pytest.approx(137.4) == pytest.approx(exact_value)
    assert p2.expected_cost == pytest.approx(exact_value)
    # ridge good -> try field -> field bad -> back to the remembered ridge
    assert p1.policy.site == 0 and p1.policy.if_good == FlyTo(1, Land(1), Land(0))
    assert p0.policy.if_good == Land(0)


def test_two_slots_between_one_slot_and_exact(asymmetric):
    for seed in range(15):
        pr = asymmetric(5, 300 + seed)
        exact_value = belief_dp(pr)[0]
        p1, p2 = solve_ppcp(pr, 1), solve_ppcp(pr, 2)
        assert exact_value - 1e-7 <= p2.expected_cost <= p1.expected_cost + 1e-7
        assert p2.evaluated_cost == pytest.approx(p2.expected_cost)


def test_initial_values_are_admissible(asymmetric):
    # PPCP's searches are optimal only if v starts below the value it converges to.
    rng = np.random.default_rng(1)
    for seed in range(30):
        pr = asymmetric(6, 500 + seed) if seed % 2 else random_problem(7, seed)
        n = pr.n_sites
        # Against the converged v of every explored projected state, with and without memory.
        for k in (0, 1):
            solver = PPCPSolver(pr, k)
            solver.run()
            for bad in range(1 << n):
                row = int(_lookup(solver.keys, solver.vals, np.int64(bad)))
                if row < 0:
                    continue
                explored = solver.A[row] != -1
                h = solver.initial_values(bad).reshape(-1)
                assert np.all(h[explored] <= solver.V[row][explored] + 1e-9)
        # One slot: against the full-memory optimum of the start and of bad-outcome beliefs.
        _, V = belief_dp(pr)
        one = PPCPSolver(pr, 1)
        assert one.initial_values(0)[0, 0] <= V[0, 0] + 1e-9
        for bad in rng.integers(1, 1 << n, size=10):
            code = sum(3 ** j for j in range(n) if (bad >> j) & 1)  # digit 1 = bad
            h = one.initial_values(int(bad))[:, 0]
            for j in range(n):
                if (bad >> j) & 1:
                    assert h[j + 1] <= V[code, j + 1] + 1e-9


def test_anytime_returns_a_complete_policy():
    pr = random_problem(15, 1004)  # needs thousands of searches
    plan = solve(pr, time_limit_s=1e-6)
    assert not plan.converged
    assert plan.expected_cost == pytest.approx(expected_cost(pr, plan.policy))
    full = solve(pr)
    assert full.converged and full.stats["searches"] > plan.stats["searches"]
    assert full.expected_cost <= plan.expected_cost + 1e-9
    rng = np.random.default_rng(0)
    for _ in range(20):
        rollout(pr, plan.policy, rng.random(15) < pr.p_good)  # every branch is executable


def test_clear_preference_violation_is_reported():
    # One site, return 1 and land 50: the bad outcome is the cheaper one.
    pr = LandingProblem.from_matrix(p_good=[0.5], sense_cost=[1.0], land_cost=[50.0], land2goal_cost=[0.0],
                                    fly_cost=[[0.0, 10.0], [10.0, 0.0]], return2base_cost=[1.0])
    plan = solve(pr)
    assert not plan.clear_preferences and not plan.to_dict()["clear_preferences"]
    assert plan.evaluated_cost == pytest.approx(11 + 0.5 * 50 + 0.5 * 1)
    assert plan.expected_cost == pytest.approx(11 + 0.5 * 50 + 0.5 * 50)  # the search's max() keeps it monotone


def test_plan_dict_follows_the_contract(example):
    d = solve(example, memory_slots=1).to_dict()
    for key in ("algorithm", "memory_slots", "expected_cost", "converged", "planning_time_s", "stats", "policy"):
        assert key in d
    assert d["algorithm"] == "ppcp" and d["memory_slots"] == 1
    assert {"iterations", "searches", "expansions"} <= set(d["stats"])
    assert d["policy"] == {"fly_to": 0, "if_good": {"land": 0},
                           "if_bad": {"fly_to": 1, "if_good": {"land": 1}, "if_bad": {"return_to_base": True}}}
    assert solve(example, algorithm="assumptive").to_dict()["algorithm"] == "assumptive"
    assert solve(example, algorithm="exact").expected_cost == pytest.approx(27.75)


def test_larger_instances_converge_and_agree_with_land_when_good():
    for n, seed in ((12, 1), (15, 2)):
        pr = random_problem(n, seed)
        plan = solve_ppcp(pr)
        assert plan.converged and plan.expected_cost == pytest.approx(land_when_good_dp(pr), rel=1e-9)
