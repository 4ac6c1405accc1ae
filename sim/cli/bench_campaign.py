"""`landsite bench campaign`: campaign throughput with 1 and N workers, and on Dask (work in sim/experiments/bench.py)."""
from __future__ import annotations

import argparse
import json
import sys

from sim.cli.argtypes import positive_int


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "campaign", help="campaign runs per minute with 1 and N workers, and on Dask (target >= 1.7x at 2)",
        description="Run one campaign from scratch on a 1-worker process pool, an N-worker pool and, with "
                    "--dask, a Dask cluster; print runs per minute after start-up, the speed-up against 1 "
                    "worker, simulated seconds per wall second and worker against the bare physics of the same "
                    "worlds (mj_step alone), and whether every executor produced the same runs.")
    p.add_argument("--spec", metavar="SPEC.toml",
                   help="campaign spec (default: high_probability_clear.toml, seeds 0-11, ppcp and assumptive)")
    p.add_argument("--workers", type=positive_int, default=2, metavar="N", help="the parallel pool's size (2)")
    p.add_argument("--dask", metavar="ADDRESS|local", help="also run on this Dask cluster ('local': a LocalCluster "
                                                           "of N workers)")
    p.add_argument("--runs-per-task", type=positive_int, default=2, metavar="N", help="runs per task (2)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(handler=bench)


def bench(args: argparse.Namespace) -> int:
    from sim.experiments.bench import TARGET_RATIO_TO_BARE_PHYSICS, TARGET_SPEEDUP_2_WORKERS, bench_campaign

    result = bench_campaign(args.spec, args.workers, args.dask, args.runs_per_task,
                            progress=lambda line: print(line, file=sys.stderr, flush=True))
    same = result["same_runs_on_every_executor"]
    if args.json:
        print(json.dumps(result))
    else:
        print(f"campaign of {result['runs']} runs per executor (runs/min after start-up; the machine may be shared)")
        for label, row in result["executors"].items():
            print(f"  {label:<8s} {row['runs_per_minute']:7.1f} runs/min  x{row['speedup_vs_1_worker']:.2f}  "
                  f"start-up {row['startup_s']:5.1f} s  wall {row['wall_time_s']:6.1f} s  {row['executor']}")
        for label, row in result["executors"].items():
            print(f"  {label:<8s} {row['sim_seconds_per_wall_second']:7.1f} sim s per wall s and worker, "
                  f"{row['ratio_to_bare_physics']:.2f} of the bare physics")
        print(f"  bare physics of the spec's worlds: {result['bare_physics_realtime_factor']:.1f} sim s per wall s "
              f"(target for one worker: {TARGET_RATIO_TO_BARE_PHYSICS} of it)")
        print(f"  same runs on every executor: {'yes' if same else 'NO'}; target at 2 workers "
              f"x{TARGET_SPEEDUP_2_WORKERS}")
        for label, diffs in result["differences"].items():
            print(f"  {label} differs from pool_1 at " + "; ".join(diffs))
    return 0 if same else 1
