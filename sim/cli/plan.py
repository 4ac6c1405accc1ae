"""`landsite plan PROBLEM.json...`: plan a policy tree for each landing problem (CONTRACTS.md sections 1-3)."""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from sim.cli.argtypes import non_negative_int, positive_float


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "plan",
        help="plan a landing-site policy for problem files (PPCP, exact DP or assumptive)",
        description="Plan a landing-site selection policy for each PROBLEM.json (matrix or geometric form). "
                    "Prints a readable tree, or one JSON plan object per line with --json.",
    )
    parser.add_argument("problems", nargs="+", metavar="PROBLEM.json", help="landing problem files")
    parser.add_argument("--memory", type=non_negative_int, default=0, metavar="K",
                        help="PPCP memory slots: remember the last K sites found good; more than the sites are capped "
                             "at their number, with a warning (default 0)")
    parser.add_argument("--algorithm", choices=("ppcp", "exact", "assumptive"), default="ppcp",
                        help="ppcp (default); exact: full-memory belief DP, at most 13 sites; "
                             "assumptive: the paper's baseline")
    parser.add_argument("--time-limit", type=positive_float, default=None, metavar="S",
                        help="PPCP anytime limit in seconds: return the best policy so far (converged: false)")
    parser.add_argument("--json", action="store_true", help="print one JSON plan object per line")
    parser.add_argument("--plot", type=Path, default=None, metavar="OUT.png",
                        help="draw the policy over the site map (several problems: OUT-1.png, OUT-2.png, ...)")
    parser.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    from planner import solve, warm_up
    from planner.policy import format_policy, plot_policy
    from planner.problem import LandingProblem

    problems = [(path, LandingProblem.load(path)) for path in args.problems]  # all validated before planning
    warm_up(args.algorithm)  # so planning_time_s measures planning, not loading compiled kernels
    for number, (path, problem) in enumerate(problems, start=1):
        violations = problem.clear_preference_violations()
        if violations:
            j, i = violations[0]
            print(f"landsite: warning: {path}: return2base_cost of {problem.names[j]} is below flying to "
                  f"{problem.names[i]} and landing there ({len(violations)} such pairs): clear preferences "
                  f"do not hold, PPCP's optimality guarantee is void and its estimate may differ from the "
                  f"policy's cost", file=sys.stderr)
        plan = solve(problem, algorithm=args.algorithm, memory_slots=args.memory, time_limit_s=args.time_limit)
        if args.algorithm == "ppcp" and args.memory > plan.memory_slots:
            # One rule with the scenario's planner.memory_slots: more slots than sites are capped, said aloud.
            print(f"landsite: warning: {path}: --memory {args.memory} capped at {plan.memory_slots}, "
                  f"the number of sites", file=sys.stderr)
        if args.json:
            print(json.dumps({"problem": str(path), **plan.to_dict()}), flush=True)
        else:
            state = "converged" if plan.converged else "NOT converged (time limit)"
            searches = plan.stats.get("searches")
            detail = f", {searches} searches" if searches is not None else ""
            print(f"{path}: {plan.algorithm}, {plan.memory_slots} memory slots, expected cost "
                  f"{plan.expected_cost:.2f} ({state}{detail}, {1000 * plan.planning_time_s:.2f} ms)")
            print(format_policy(problem, plan.policy))
            print(flush=True)
        if args.plot is not None:
            out = args.plot if len(problems) == 1 else args.plot.with_name(f"{args.plot.stem}-{number}{args.plot.suffix}")
            plot_policy(problem, plan.policy, out)
            print(f"landsite: wrote {out}", file=sys.stderr)
    return 0
