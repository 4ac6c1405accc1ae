"""`landsite campaign SPEC.toml --out DIR`: many missions in parallel (the work is in sim/experiments/campaign.py)."""
from __future__ import annotations

import argparse
import json

from sim.cli.argtypes import positive_int


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "campaign", help="fly the product of scenarios, seeds, truth draws, algorithms, memory slots in parallel",
        description="Run every missing run of a campaign spec (docs/campaigns.md) on a process pool or a Dask "
                    "cluster, appending one line per finished run to DIR/runs.jsonl; then print per algorithm "
                    "outcome counts, flown and expected cost with 95 % confidence intervals and paired "
                    "differences against ppcp, and write plots to DIR. Running it again on the same DIR runs "
                    "only what is missing. Exit 2 on bad input, 1 if any run raised.")
    p.add_argument("spec", metavar="SPEC.toml", help="campaign spec (docs/campaigns.md)")
    p.add_argument("--out", required=True, metavar="DIR", help="campaign folder: runs.jsonl, plots, runs/ with --keep-runs")
    p.add_argument("--workers", type=positive_int, metavar="N",
                   help="process pool size, or LocalCluster workers with --dask local (default: the machine's cores)")
    p.add_argument("--dask", metavar="ADDRESS|local",
                   help="run on Dask: tcp://HOST:PORT of a running scheduler, or 'local' for a LocalCluster")
    p.add_argument("--runs-per-task", type=positive_int, metavar="N",
                   help="runs sent to a worker at once (default: up to 4, fewer for small campaigns)")
    p.add_argument("--keep-runs", action="store_true",
                   help="also write every run's folder (summary.json, events.jsonl, telemetry.npz) under DIR/runs/")
    p.add_argument("--no-plots", dest="plots", action="store_false", help="skip the PNG plots")
    p.add_argument("--no-reuse", dest="reuse", action="store_false",
                   help="build every run's world and routes from scratch (the same lines, slower: for checking)")
    p.add_argument("--json", action="store_true", help="print one JSON object instead of the table")
    p.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    from sim.experiments.campaign import format_report, load_spec, run_campaign

    spec = load_spec(args.spec)
    result = run_campaign(spec, args.out, workers=args.workers, dask=args.dask, keep_runs=args.keep_runs,
                          runs_per_task=args.runs_per_task, plots=args.plots, reuse=args.reuse)
    if args.json:
        print(json.dumps(result.report | {"plots": list(result.plots)}))
    else:
        print(format_report(result.report))
        if result.plots:
            print("plots: " + ", ".join(result.plots))
    return 1 if result.report["failed"] else 0
