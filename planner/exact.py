"""Exact dynamic programs: oracles for PPCP and `--algorithm exact` for small problems.

- `belief_dp`: the full belief space (location) x {unknown, bad, good}^n with
  memory of every good site (landing at a remembered one costs fly +
  quick-sense + land + land2goal). The true optimum over all policies.
- `land_when_good_dp`: memoryless policies that land at the first good site,
  over (location, bad set); vectorized over bad sets of equal size. Memoryless
  PPCP's fixed point should equal it.
- `one_slot_dp`: policies that remember the last good site (sensing a new
  good one forgets the old, which is never visited again), over (location,
  excluded set, remembered site). PPCP with one slot is never worse.

Belief digits: 0 unknown, 1 bad, 2 good (as `planner.policy`). Location 0 is
the base, s + 1 is "at site s, just sensed".
"""
from __future__ import annotations

import time

import numpy as np
from numba import njit

from planner.plan import Plan
from planner.policy import BAD, GOOD, UNKNOWN, FlyTo, Land, Node, ReturnToBase, expected_cost, tree_size
from planner.problem import LandingProblem, ProblemError

MAX_EXACT_SITES = 13


@njit(cache=True)
def _belief_values(p, sense, finish, qs, r2b, fly):
    n = p.size
    pow3 = np.ones(n + 1, np.int64)
    for j in range(1, n + 1):
        pow3[j] = 3 * pow3[j - 1]
    V = np.empty((pow3[n], n + 1))
    digits = np.empty(n, np.int64)
    # Every action reveals a site or ends the mission, so children have larger codes.
    for h in range(pow3[n] - 1, -1, -1):
        x = h
        all_bad = True
        for j in range(n):
            digits[j] = x % 3
            x //= 3
            if digits[j] != 1:
                all_bad = False
        for loc in range(n + 1):
            best = np.inf
            if all_bad and loc > 0:
                best = r2b[loc - 1]
            for g in range(n):
                if digits[g] == 2:
                    cost = finish[g] if loc == g + 1 else fly[loc, g + 1] + qs[g] + finish[g]
                    if cost < best:
                        best = cost
            for j in range(n):
                if digits[j] == 0:
                    cost = (fly[loc, j + 1] + sense[j] + p[j] * V[h + 2 * pow3[j], j + 1]
                            + (1.0 - p[j]) * V[h + pow3[j], j + 1])
                    if cost < best:
                        best = cost
            V[h, loc] = best
    return V


def _check_size(problem: LandingProblem) -> None:
    if problem.n_sites > MAX_EXACT_SITES:
        raise ProblemError(
            f"sites: the exact belief-space DP handles at most {MAX_EXACT_SITES} sites "
            f"(3^n states), got {problem.n_sites}; use --algorithm ppcp"
        )


def belief_dp(problem: LandingProblem) -> tuple[float, np.ndarray]:
    """Optimal expected cost with full memory, and the value table V[belief code, location]."""
    _check_size(problem)
    V = _belief_values(problem.p_good.astype(float), problem.sense_cost.astype(float), problem.finish_cost,
                       problem.quicksense_cost.astype(float), problem.return2base_cost.astype(float),
                       np.ascontiguousarray(problem.fly_cost, dtype=float))
    return float(V[0, 0]), V


def belief_policy(problem: LandingProblem, V: np.ndarray) -> Node:
    """Greedy tree on the exact values (ties broken toward the lowest index)."""
    n = problem.n_sites
    pow3 = 3 ** np.arange(n)
    fly, p = problem.fly_cost, problem.p_good

    def walk(h: int, loc: int, status: list[int]) -> Node:
        best, choice = np.inf, None
        if loc > 0 and all(s == BAD for s in status):
            best, choice = problem.return2base_cost[loc - 1], ReturnToBase()
        for g in range(n):
            if status[g] == GOOD:
                cost = problem.finish_cost[g] if loc == g + 1 else (
                    fly[loc, g + 1] + problem.quicksense_cost[g] + problem.finish_cost[g])
                if cost < best - 1e-12:
                    best, choice = cost, Land(g)
        for j in range(n):
            if status[j] == UNKNOWN:
                cost = (fly[loc, j + 1] + problem.sense_cost[j] + p[j] * V[h + 2 * pow3[j], j + 1]
                        + (1 - p[j]) * V[h + pow3[j], j + 1])
                if cost < best - 1e-12:
                    best, choice = cost, j
        if not isinstance(choice, (int, np.integer)):
            return choice
        j = int(choice)
        branches = []
        for outcome, digit in ((GOOD, 2), (BAD, 1)):
            status[j] = outcome
            branches.append(walk(h + digit * int(pow3[j]), j + 1, status))
        status[j] = UNKNOWN
        return FlyTo(j, branches[0], branches[1])

    return walk(0, 0, [UNKNOWN] * n)


def land_when_good_dp(problem: LandingProblem) -> float:
    """Optimal memoryless land-at-first-good policy: V(loc, bad) by bad sets of decreasing size."""
    n = problem.n_sites
    if n > 24:
        raise ProblemError(f"sites: the land-when-good DP handles at most 24 sites (2^n states), got {n}")
    fly = np.asarray(problem.fly_cost, dtype=float)
    p = problem.p_good
    step = fly[:, 1:] + problem.sense_cost + p * problem.finish_cost  # (n+1, n): fly + sense + p * finish
    for j in range(n):
        step[j + 1, j] = np.inf  # never re-sense the site just sensed
    masks = np.arange(1 << n, dtype=np.int64)
    size = np.bitwise_count(masks.astype(np.uint64)).astype(np.int64)
    V = np.full((1 << n, n + 1), np.inf)
    V[-1, 1:] = problem.return2base_cost
    for c in range(n - 1, -1, -1):
        layer = masks[size == c]
        for j in range(n):
            sel = layer[(layer >> j) & 1 == 0]
            if sel.size == 0:
                continue
            cand = step[:, j][None, :] + (1.0 - p[j]) * V[sel | (1 << j), j + 1][:, None]
            np.minimum(V[sel], cand, out=cand)
            V[sel] = cand
    return float(V[0, 0])


@njit(cache=True)
def _one_slot_values(p, sense, finish, qs, r2b, fly):
    n = p.size
    full = (1 << n) - 1
    # V[excluded, loc, mem]; mem 0 = nothing remembered, m = site m - 1.
    V = np.full((1 << n, n + 1, n + 1), np.inf)
    for E in range(full, -1, -1):
        for pass_ in range(2):
            for mem in range(n + 1):
                if (pass_ == 0) != (mem > 0):
                    continue  # remembered states first: the m = 0 states of E depend on them
                if mem > 0 and (E >> (mem - 1)) & 1:
                    continue
                for loc in range(n + 1):
                    best = np.inf
                    if mem > 0:
                        r = mem - 1
                        best = finish[r] if loc == mem else fly[loc, mem] + qs[r] + finish[r]
                    elif E == full and loc > 0:
                        best = r2b[loc - 1]
                    for j in range(n):
                        if (E >> j) & 1 or j + 1 == mem or j + 1 == loc:
                            continue
                        Eg = E | (1 << (mem - 1)) if mem > 0 else E
                        good = min(finish[j], V[Eg, j + 1, j + 1])
                        badv = V[E | (1 << j), j + 1, mem]
                        cost = fly[loc, j + 1] + sense[j] + p[j] * good + (1.0 - p[j]) * badv
                        if cost < best:
                            best = cost
                    V[E, loc, mem] = best
    return V[0, 0, 0]


def one_slot_dp(problem: LandingProblem) -> float:
    """Optimal expected cost over policies that remember the last good site."""
    if problem.n_sites > 14:
        raise ProblemError(f"sites: the one-slot DP handles at most 14 sites, got {problem.n_sites}")
    return float(_one_slot_values(problem.p_good.astype(float), problem.sense_cost.astype(float),
                                  problem.finish_cost, problem.quicksense_cost.astype(float),
                                  problem.return2base_cost.astype(float),
                                  np.ascontiguousarray(problem.fly_cost, dtype=float)))


def solve_exact(problem: LandingProblem) -> Plan:
    start = time.perf_counter()
    value, V = belief_dp(problem)
    planning_time = time.perf_counter() - start
    policy = belief_policy(problem, V)
    return Plan(
        algorithm="exact",
        memory_slots=problem.n_sites,
        expected_cost=value,
        converged=True,
        planning_time_s=planning_time,
        stats={"belief_states": int(V.size), "tree_nodes": tree_size(policy)},
        policy=policy,
        clear_preferences=problem.clear_preferences,
        evaluated_cost=expected_cost(problem, policy),
    )
