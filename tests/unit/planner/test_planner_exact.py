import numpy as np
import pytest

from planner.assumptive import assumptive_policy
from planner.exact import belief_dp, belief_policy, land_when_good_dp, one_slot_dp, solve_exact
from planner.policy import FlyTo, Land, ReturnToBase, expected_cost
from planner.problem import LandingProblem, ProblemError, random_problem


def test_paper_example_optimum(example):
    value, V = belief_dp(example)
    assert value == pytest.approx(27.75)
    assert land_when_good_dp(example) == pytest.approx(27.75)
    assert one_slot_dp(example) == pytest.approx(27.75)
    assert belief_policy(example, V) == FlyTo(0, Land(0), FlyTo(1, Land(1), ReturnToBase()))


def test_one_site_closed_form():
    pr = LandingProblem.from_matrix(p_good=[0.3], sense_cost=[4.0], land_cost=[20.0], land2goal_cost=[5.0],
                                    fly_cost=[[0.0, 10.0], [11.0, 0.0]], return2base_cost=[40.0])
    expected = 10 + 4 + 0.3 * 25 + 0.7 * 40
    assert belief_dp(pr)[0] == pytest.approx(expected)
    assert land_when_good_dp(pr) == pytest.approx(expected)


def test_destination_only_flights_follow_the_index_rule():
    # Fly cost depends only on the destination: Weitzman's Pandora rule is optimal and memory is useless.
    rng = np.random.default_rng(5)
    for _ in range(10):
        n = 6
        into = rng.uniform(5, 50, n)
        fly = np.zeros((n + 1, n + 1))
        fly[:, 1:] = into
        np.fill_diagonal(fly, 0.0)
        fly[1:, 1:][np.eye(n, dtype=bool)] = 0.0
        p = rng.uniform(0.05, 1, n)
        sense = rng.uniform(1, 20, n)
        finish = rng.uniform(10, 100, n)
        r2b = np.full(n, 500.0)
        pr = LandingProblem.from_matrix(p_good=p, sense_cost=sense, land_cost=finish, land2goal_cost=np.zeros(n),
                                        fly_cost=fly, return2base_cost=r2b)
        order = np.argsort(finish + (into + sense) / p)
        value, survive = 0.0, 1.0
        for s in order:
            value += survive * (into[s] + sense[s] + p[s] * finish[s])
            survive *= 1 - p[s]
        value += survive * 500.0
        assert belief_dp(pr)[0] == pytest.approx(value)
        assert land_when_good_dp(pr) == pytest.approx(value)


def test_exact_tree_evaluates_to_its_value_and_beats_baselines(asymmetric):
    for seed in range(20):
        pr = asymmetric(5, seed) if seed % 2 else random_problem(6, seed)
        plan = solve_exact(pr)
        assert plan.evaluated_cost == pytest.approx(plan.expected_cost)
        lwg, one = land_when_good_dp(pr), one_slot_dp(pr)
        assert plan.expected_cost <= one + 1e-9 <= lwg + 2e-9
        assert plan.expected_cost <= expected_cost(pr, assumptive_policy(pr)) + 1e-9


def test_exact_refuses_large_problems():
    with pytest.raises(ProblemError, match="at most 13 sites"):
        belief_dp(random_problem(14, 0))
