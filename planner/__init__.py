"""The decision layer: PPCP landing-site selection with memory slots, exact oracles, the assumptive baseline.

`solve(problem, algorithm="ppcp", memory_slots=0, time_limit_s=None) -> Plan`.
Pure numpy + numba; never imports mujoco or the rest of landsite.
"""
from __future__ import annotations

from planner.plan import Plan
from planner.problem import LandingProblem, ProblemError, random_problem

ALGORITHMS = ("ppcp", "exact", "assumptive")

__all__ = ["ALGORITHMS", "LandingProblem", "Plan", "ProblemError", "random_problem", "solve", "warm_up"]


def solve(problem: LandingProblem, algorithm: str = "ppcp", memory_slots: int = 0,
          time_limit_s: float | None = None) -> Plan:
    """Plan a policy tree for `problem`.

    ppcp: anytime PPCP with `memory_slots` slots (`converged` is False when
    `time_limit_s` ran out first); exact: full-memory belief-space DP (small
    problems only); assumptive: the paper's baseline.
    """
    if algorithm == "ppcp":
        from planner.ppcp import solve_ppcp

        return solve_ppcp(problem, memory_slots=memory_slots, time_limit_s=time_limit_s)
    if algorithm == "exact":
        from planner.exact import solve_exact

        return solve_exact(problem)
    if algorithm == "assumptive":
        from planner.assumptive import solve_assumptive

        return solve_assumptive(problem)
    raise ProblemError(f"algorithm: must be one of {', '.join(ALGORITHMS)}, got {algorithm!r}")


def warm_up(algorithm: str = "ppcp") -> None:
    """Load the compiled kernels an algorithm uses, so `planning_time_s` then measures planning only."""
    if algorithm == "ppcp":
        from planner.ppcp import warm_up as warm_ppcp

        warm_ppcp()
    elif algorithm == "exact":
        from planner.exact import belief_dp

        belief_dp(random_problem(2, 0))
