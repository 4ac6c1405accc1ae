"""`landsite bench campaign`: campaign throughput with 1 and N workers (and a Dask cluster), in one run.

The same campaign is run from scratch into a fresh folder once per executor;
each figure is runs per minute after the executor's start-up (reported apart),
and the speed-ups are ratios against the 1-worker pool measured in the same
invocation. The runs themselves must agree line for line (wall times aside)
whatever ran them: the bench says so, or exits 1.
"""
from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

from sim.cli.argtypes import positive_int

TARGET_SPEEDUP_2_WORKERS = 1.7
DEFAULT_SCENARIO = Path(__file__).resolve().parents[2] / "scenarios" / "regression" / "high_probability_clear.toml"


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "campaign", help="campaign runs per minute with 1 and N workers, and on Dask (target >= 1.7x at 2)",
        description="Run one campaign from scratch on a 1-worker process pool, an N-worker pool and, with "
                    "--dask, a Dask cluster; print runs per minute after start-up, the speed-up against 1 "
                    "worker, and whether every executor produced the same runs.")
    p.add_argument("--spec", metavar="SPEC.toml",
                   help=f"campaign spec (default: {DEFAULT_SCENARIO.name}, seeds 0-11, ppcp and assumptive)")
    p.add_argument("--workers", type=positive_int, default=2, metavar="N", help="the parallel pool's size (2)")
    p.add_argument("--dask", metavar="ADDRESS|local", help="also run on this Dask cluster ('local': a LocalCluster "
                                                           "of N workers)")
    p.add_argument("--runs-per-task", type=positive_int, default=2, metavar="N", help="runs per task (2)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(handler=bench)


def bench(args: argparse.Namespace) -> int:
    from sim.experiments.campaign import load_spec, run_campaign
    from sim.record.runfolder import RUNS_FILE, read_runs

    with tempfile.TemporaryDirectory(prefix="landsite-bench-campaign-") as tmp:
        spec_path = args.spec
        if spec_path is None:
            spec_path = Path(tmp) / "spec.toml"
            spec_path.write_text(f'name = "bench_campaign"\nscenarios = ["{DEFAULT_SCENARIO}"]\n'
                                 'seeds = {from = 0, count = 12}\nalgorithms = ["ppcp", "assumptive"]\n')
        spec = load_spec(spec_path)
        configs = [("pool_1", 1, None), (f"pool_{args.workers}", args.workers, None)]
        if args.dask:
            configs.append(("dask", args.workers, args.dask))
        rows, lines = {}, {}
        for label, workers, dask in configs:
            print(f"bench campaign: {label}", file=sys.stderr, flush=True)
            out = Path(tmp) / label
            result = run_campaign(spec, out, workers=workers, dask=dask, runs_per_task=args.runs_per_task,
                                  plots=False)
            r = result.report
            rows[label] = {"executor": r["executor"], "runs": r["ran_now"], "failed": r["failed"],
                           "startup_s": r["startup_s"], "wall_time_s": r["wall_time_s"],
                           "runs_per_minute": r["runs_per_minute"]}
            lines[label] = {k: {f: v for f, v in line.items() if f != "wall_time_s"}
                            for k, line in read_runs(out / RUNS_FILE).items()}
    base = rows["pool_1"]["runs_per_minute"]
    for row in rows.values():
        row["speedup_vs_1_worker"] = row["runs_per_minute"] / base if base else None
    same = all(v == lines["pool_1"] for v in lines.values())
    # Which runs differ from the 1-worker pool's, and in what (a few): enough to tell a real
    # executor dependence from code edited while the bench ran.
    differences = {label: [f"{rid}: {', '.join(f for f in line if line[f] != lines['pool_1'].get(rid, {}).get(f))}"
                           for rid, line in v.items() if line != lines["pool_1"].get(rid)][:5]
                   for label, v in lines.items() if v != lines["pool_1"]}
    result = {"runs": rows["pool_1"]["runs"], "executors": rows, "same_runs_on_every_executor": same,
              "differences": differences, "target_speedup_2_workers": TARGET_SPEEDUP_2_WORKERS}
    if args.json:
        print(json.dumps(result))
    else:
        print(f"campaign of {result['runs']} runs per executor (runs/min after start-up; the machine may be shared)")
        for label, row in rows.items():
            print(f"  {label:<8s} {row['runs_per_minute']:7.1f} runs/min  x{row['speedup_vs_1_worker']:.2f}  "
                  f"start-up {row['startup_s']:5.1f} s  wall {row['wall_time_s']:6.1f} s  {row['executor']}")
        print(f"  same runs on every executor: {'yes' if same else 'NO'}; target at 2 workers "
              f"x{TARGET_SPEEDUP_2_WORKERS}")
        for label, diffs in differences.items():
            print(f"  {label} differs from pool_1 at " + "; ".join(diffs))
    return 0 if same else 1
