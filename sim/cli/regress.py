"""`landsite regress [SCENARIO_OR_DIR...]`: the mission regression suite (work in sim/experiments/regression.py)."""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from sim.cli.argtypes import non_negative_int, positive_int


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "regress", help="run scenarios with an [expect] table and report pass/fail (exit 1 on any failure)",
        description="Fly every scenario (without video) and compare outcome, landed site, sites sensed in "
                    "order, touchdown error, actual cost against the model cost of the branch taken, "
                    "perceived site outcomes against the truth, the closest approach to structures and the "
                    "planned detour around them. Prints a table; exit 1 on any failure.")
    p.add_argument("paths", nargs="*", metavar="SCENARIO_OR_DIR",
                   help="scenario files or folders of them (default: scenarios/regression)")
    p.add_argument("--seed", type=non_negative_int, action="append", metavar="N",
                   help="fly every scenario with this seed instead of its own (repeatable: a robustness sweep)")
    p.add_argument("--json", action="store_true", help="print one JSON object per scenario instead of the table")
    p.add_argument("-j", "--jobs", type=positive_int, default=1, metavar="N",
                   help="fly N scenarios at once on a process pool, as `landsite campaign` does (default 1: "
                        "one after another in this process)")
    p.add_argument("--dask", metavar="ADDRESS|local",
                   help="fly them on Dask instead: tcp://HOST:PORT of a running scheduler, or 'local'")
    p.add_argument("--junit", metavar="FILE", help="also write the results as JUnit XML (what CI services display)")
    p.set_defaults(handler=regress)


def regress(args: argparse.Namespace) -> int:
    from sim.cli.run import progress_printer
    from sim.experiments.regression import (check_junit_path, fly_suite, load_suite, perception_agreement,
                                            result_line, write_junit)

    scenarios = load_suite(args.paths, args.seed)
    if args.junit:
        check_junit_path(Path(args.junit))
    rows = []
    for sc, summary, failures in fly_suite(scenarios, args.jobs, args.dask, progress=progress_printer):
        rows.append((sc, summary, failures))
        if args.json:
            print(json.dumps(result_line(sc, summary, failures)), flush=True)
        elif sys.stderr.isatty():
            sys.stderr.write("\r" + " " * 40 + "\r")
    order = {id(sc): i for i, sc in enumerate(scenarios)}
    rows.sort(key=lambda row: order[id(row[0])])  # a pool finishes them in any order
    if args.junit:
        write_junit(Path(args.junit), rows)
    failed = sum(1 for _, _, failures in rows if failures)
    if not args.json:
        agree, sensed = perception_agreement(rows)
        print(format_table(rows))
        print(f"\n{len(rows) - failed}/{len(rows)} scenarios pass; perceived outcome = truth at "
              f"{agree}/{sensed} sites sensed")
    return 1 if failed else 0


def format_table(rows) -> str:
    header = ("scenario", "seed", "outcome", "landed", "visited", "td err m", "cost actual/model (expected)",
              "sim s", "wall s", "result")
    lines = []
    for sc, s, failures in rows:
        td = "-" if s["touchdown_error_m"] is None else f"{s['touchdown_error_m']:.2f}"
        model = "-" if s["model_cost"] is None else f"{s['model_cost']:.1f}"
        lines.append((sc.name, str(sc.seed), s["outcome"], s["landed_site"] or "-", ">".join(s["visited"]) or "-", td,
                      f"{s['actual_cost']:.1f}/{model} ({s['expected_cost']:.1f})",
                      f"{s['sim_time_s']:.1f}", f"{s['wall_time_s']:.1f}",
                      "pass" if not failures else "FAIL: " + "; ".join(failures)))
    widths = [max(len(str(r[i])) for r in [header, *lines]) for i in range(len(header) - 1)]
    fmt = "  ".join(f"{{:<{w}}}" for w in widths) + "  {}"
    return "\n".join(fmt.format(*r) for r in [header, *lines])
