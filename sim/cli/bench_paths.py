"""`landsite bench paths`: all-pairs flight path times on a 160 x 160 x 20 m city, and lengths against exact ones."""
from __future__ import annotations

import argparse
import json
import sys

from sim.cli.argtypes import non_negative_int, positive_int


def register(bench_subparsers) -> None:
    parser = bench_subparsers.add_parser(
        "paths",
        help="all-pairs path planning time at 5/10/15 sites vs scipy csgraph, path lengths vs exact",
        description="Time plan_all_pairs on a seeded 160 x 160 x 20 m world with 60 buildings at 1 m cells "
                    "(5, 10 and 15 sites plus the base; cold and with a reused SpaceIndex), beside scipy's "
                    "csgraph Dijkstra on the 1 m voxel graph from the same points, and compare path lengths "
                    "with exact ones (around a wall, over a low box, around a tall box, open air). Exit 1 if "
                    "15 sites take 0.5 s or more or an exact case is off by more than 2 %.",
    )
    parser.add_argument("--repeat", type=positive_int, default=5, help="timed calls per size, the median is reported (default %(default)s)")
    parser.add_argument("--seed", type=non_negative_int, default=0, help="world and site seed (default 0)")
    parser.add_argument("--json", action="store_true", help="print one JSON object instead of the tables")
    parser.add_argument("--replan", action="store_true",
                        help="instead: leg replans after a wall appears ahead of the vehicle (live index vs a fresh "
                             "one) and policy replans at 15 sites; exit 1 if the median is 5 ms or more, the worst "
                             "50 ms or more, or the policy replan 100 ms or more (docs/mapping.md)")
    parser.add_argument("--trials", type=positive_int, default=30, help="replans timed with --replan (default %(default)s)")
    parser.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    from planner.paths_bench import BenchConfig, ReplanBenchConfig, format_replan_report, format_report, run_bench
    from planner.paths_bench import run_replan_bench

    if args.replan:
        result = run_replan_bench(ReplanBenchConfig(trials=args.trials, seed=args.seed,
                                                    city=BenchConfig(seed=args.seed)),
                                  progress=lambda message: print(message, file=sys.stderr, flush=True))
        print(json.dumps(result) if args.json else format_replan_report(result))
        return 0 if result["targets_met"] else 1

    result = run_bench(BenchConfig(repeat=args.repeat, seed=args.seed),
                       progress=lambda message: print(message, file=sys.stderr, flush=True))
    if args.json:
        print(json.dumps(result))
    else:
        print(format_report(result))
    return 0 if result["targets_met"] else 1
