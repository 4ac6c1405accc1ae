"""`landsite bench sites`: proposing 15 sites on a 500 x 500 m survey at 1 m cells (work in sim/sites/bench.py)."""
from __future__ import annotations

import argparse
import json
import sys

from sim.cli.argtypes import non_negative_int, positive_int


def register(bench_subparsers) -> None:
    parser = bench_subparsers.add_parser(
        "sites", help="site proposal time: 15 sites on a 500 x 500 m surface model at 1 m cells",
        description="Write a seeded 500 x 500 m surface model at 1 m cells (hills, 120 buildings, 400 trees) "
                    "as .npy, then time reading it as the prior map (ground and built cells) and proposing 15 "
                    "sites on it; median of --repeat runs. Exit 1 if the total takes 2 s or more.")
    parser.add_argument("--repeat", type=positive_int, default=3, help="timed runs (median reported)")
    parser.add_argument("--count", type=positive_int, default=15, help="sites to propose (default 15)")
    parser.add_argument("--seed", type=non_negative_int, default=0, help="surface-model seed (default 0)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    from sim.sites.bench import TARGET_S, bench_proposal

    result, (read_s, propose_s, total) = bench_proposal(args.repeat, args.count, args.seed)
    found = result["sites"]
    if args.json:
        print(json.dumps(result))
    else:
        print(f"prior map {result['grid'][1]} x {result['grid'][0]} cells of {result['cell_m']:g} m, {found} sites "
              f"(median of {args.repeat}; load average {result['load_average_1min']} on {result['cpus']} cpus)")
        print(f"  read the surface model (ground, built cells) {read_s:.3f} s")
        print(f"  propose {args.count} sites (analysis, p_good, spacing) {propose_s:.3f} s")
        print(f"  total {total:.3f} s (target < {TARGET_S:g} s): {'met' if result['target_met'] else 'MISSED'}")
    if found < args.count:
        print(f"landsite: only {found} of {args.count} sites fit", file=sys.stderr)
    return 0 if result["target_met"] else 1
