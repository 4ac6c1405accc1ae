"""The seed paper's baseline: assume every unknown site is good, re-plan when one is not.

From where it is, the vehicle heads for the site with the least fly + sense +
land + land2goal cost; if that site is bad, it picks again from there. It
ignores the probabilities entirely.
"""
from __future__ import annotations

import time

import numpy as np

from planner.plan import Plan
from planner.policy import FlyTo, Land, Node, ReturnToBase, expected_cost
from planner.problem import LandingProblem


def assumptive_policy(problem: LandingProblem) -> Node:
    n = problem.n_sites
    completion = problem.fly_cost[:, 1:] + problem.sense_cost + problem.finish_cost  # (n+1, n)
    remaining = np.ones(n, dtype=bool)
    order = []
    loc = 0
    for _ in range(n):
        cost = np.where(remaining, completion[loc], np.inf)
        site = int(np.argmin(cost))
        order.append(site)
        remaining[site] = False
        loc = site + 1
    node: Node = ReturnToBase()
    for site in reversed(order):
        node = FlyTo(site, Land(site), node)
    return node


def solve_assumptive(problem: LandingProblem) -> Plan:
    start = time.perf_counter()
    policy = assumptive_policy(problem)
    planning_time = time.perf_counter() - start
    cost = expected_cost(problem, policy)
    return Plan(
        algorithm="assumptive",
        memory_slots=0,
        expected_cost=cost,
        converged=True,
        planning_time_s=planning_time,
        stats={"sites_in_order": _chain_length(policy)},
        policy=policy,
        clear_preferences=problem.clear_preferences,
        evaluated_cost=cost,
    )


def _chain_length(policy: Node) -> int:
    count = 0
    while isinstance(policy, FlyTo):
        count += 1
        policy = policy.if_bad
    return count
