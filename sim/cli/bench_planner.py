"""`landsite bench planner`: the seed paper's Fig. 7, 8 and 9, measured beside the paper's figures."""
from __future__ import annotations

import argparse
import json
import sys

from sim.cli.argtypes import non_negative_int, positive_int


def register(bench_subparsers) -> None:
    parser = bench_subparsers.add_parser(
        "planner",
        help="PPCP planning times (Fig. 7), costs vs assumptive and exact (Fig. 8), memory example (Fig. 9)",
        description="Measure the planner on the seed paper's random instances: Fig. 7 planning times with the "
                    "paper's figures and the speedup, timings of the exact DPs, Fig. 8 expected/actual costs, "
                    "Fig. 9 memory example. Exit 1 if a Fig. 7 row is slower than the paper.",
    )
    parser.add_argument("--quick", action="store_true",
                        help="a smoke run: 5 instances per row, 20 sites only past the paper, Fig. 8 with 4 x 10")
    parser.add_argument("--samples", type=positive_int, default=None, metavar="N",
                        help="instances per Fig. 7 row (default 100)")
    parser.add_argument("--no-extended", action="store_true",
                        help="skip the rows past the paper (20-50 sites memoryless, 20 sites with one slot)")
    parser.add_argument("--fig8-scenarios", type=positive_int, default=None, metavar="N",
                        help="Fig. 8 scenarios (default 50)")
    parser.add_argument("--fig8-truths", type=positive_int, default=None, metavar="N",
                        help="Fig. 8 ground truths per scenario (default 50)")
    parser.add_argument("--seed", type=non_negative_int, default=0, help="instance seed family (default 0)")
    parser.add_argument("--json", action="store_true", help="print one JSON object instead of the tables")
    parser.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    from dataclasses import replace

    from planner.bench import BenchConfig, format_report, run_all

    config = BenchConfig.quick() if args.quick else BenchConfig()
    overrides = {"seed": args.seed}
    for key in ("samples", "fig8_scenarios", "fig8_truths"):
        value = getattr(args, key)
        if value is not None:
            overrides[key] = value
    if args.no_extended:
        overrides["extended_sizes"] = overrides["extended_one_slot_sizes"] = ()
    config = replace(config, **overrides)
    result = run_all(config, progress=lambda message: print(message, file=sys.stderr, flush=True))
    if args.json:
        print(json.dumps(result))
    else:
        print(format_report(result))
    return 0 if result["fig7_all_rows_faster_than_paper"] else 1
