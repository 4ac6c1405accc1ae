"""`landsite regress [SCENARIO_OR_DIR...]`: the mission regression suite."""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from sim.cli.argtypes import positive_int

DEFAULT_SUITE = Path(__file__).resolve().parents[2] / "scenarios" / "regression"
# The rover's driven length against its planned path (issue 15: within 10 %).
DRIVE_REL_TOL = 0.10


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "regress", help="run scenarios with an [expect] table and report pass/fail (exit 1 on any failure)",
        description="Fly every scenario (without video) and compare outcome, landed site, sites sensed in "
                    "order, touchdown error, actual cost against the model cost of the branch taken, "
                    "perceived site outcomes against the truth, the closest approach to structures and the "
                    "planned detour around them. Prints a table; exit 1 on any failure.")
    p.add_argument("paths", nargs="*", metavar="SCENARIO_OR_DIR",
                   help=f"scenario files or folders of them (default {DEFAULT_SUITE})")
    p.add_argument("--seed", type=int, action="append", metavar="N",
                   help="fly every scenario with this seed instead of its own (repeatable: a robustness sweep)")
    p.add_argument("--json", action="store_true", help="print one JSON object per scenario instead of the table")
    p.add_argument("-j", "--jobs", type=positive_int, default=1, metavar="N",
                   help="fly N scenarios at once on a process pool, as `landsite campaign` does (default 1: "
                        "one after another in this process)")
    p.add_argument("--dask", metavar="ADDRESS|local",
                   help="fly them on Dask instead: tcp://HOST:PORT of a running scheduler, or 'local'")
    p.add_argument("--junit", metavar="FILE", help="also write the results as JUnit XML (what CI services display)")
    p.set_defaults(handler=regress)


def scenario_files(paths: list[str]) -> list[Path]:
    from sim.world.scenario import ScenarioError

    files: list[Path] = []
    for raw in paths or [str(DEFAULT_SUITE)]:
        path = Path(raw)
        if path.is_dir():
            files.extend(sorted(path.glob("*.toml")))
        elif path.is_file():
            files.append(path)
        else:
            raise ScenarioError(f"{path}: no such scenario file or folder")
    return files


def check(scenario, summary: dict) -> list[str]:
    """Every way the run differs from the scenario's [expect] table (empty: pass)."""
    e = scenario.expect
    failures = []
    if summary["outcome"] != e.outcome:
        failures.append(f"outcome {summary['outcome']} ({summary.get('reason', '')}), expected {e.outcome}")
    if e.landed_site is not None and summary["landed_site"] != e.landed_site:
        failures.append(f"landed at {summary['landed_site']}, expected {e.landed_site}")
    if e.visited is not None and tuple(summary["visited"]) != e.visited:
        failures.append(f"visited {summary['visited']}, expected {list(e.visited)}")
    if summary["outcome"] in ("landed", "returned_to_base"):
        err = summary["touchdown_error_m"]
        if err is None or err > e.max_touchdown_error_m:
            failures.append(f"touchdown error {err} m > {e.max_touchdown_error_m} m")
        model = summary["model_cost"]
        if model is not None and abs(summary["actual_cost"] - model) > e.cost_rel_tol * model:
            failures.append(f"actual cost {summary['actual_cost']:.1f} differs from the model cost "
                            f"{model:.1f} by more than {100 * e.cost_rel_tol:.0f} %")
    drive = summary.get("land2goal") or {}
    if drive.get("outcome") == "arrived":
        planned, driven = drive["planned_m"], drive["driven_m"]
        # 0.3 m: a drive of a few metres may start with a turn on the spot
        if abs(driven - planned) > DRIVE_REL_TOL * planned + 0.3:
            failures.append(f"rover drove {driven:.1f} m, planned {planned:.1f} m (more than "
                            f"{100 * DRIVE_REL_TOL:.0f} % apart)")
    clearance = summary.get("min_clearance_m")
    if clearance is not None and clearance < e.min_clearance_m:
        failures.append(f"came {clearance:.2f} m from a structure, expected at least {e.min_clearance_m} m")
    if e.min_detour_m is not None:
        detour = sum(leg["planned_length_m"] - leg["straight_length_m"] for leg in summary["legs"])
        if detour < e.min_detour_m:
            failures.append(f"planned legs {detour:.1f} m longer than straight ones, expected at least "
                            f"{e.min_detour_m} m")
    if e.perceived_equals_truth:
        wrong = [name for name, ok in summary["perceived_equals_truth"].items() if not ok]
        if wrong:
            failures.append("perceived outcome differs from truth at " + ", ".join(
                f"{n} ({summary['sensed'][n]} vs {summary['truth'][n]}: {summary['sense_reasons'][n]})" for n in wrong))
    return failures


def regress(args: argparse.Namespace) -> int:
    from sim.world.scenario import ScenarioError, load_scenario

    files = scenario_files(args.paths)
    scenarios = [load_scenario(f, seed=seed) for seed in (args.seed or [None]) for f in files]
    scenarios = [s for s in scenarios if s.expect is not None]
    if not scenarios:
        where = ", ".join(args.paths or [str(DEFAULT_SUITE)])
        raise ScenarioError(f"{where}: no scenario with an [expect] table to check ({len(files)} files)")
    if args.junit:
        from sim.record.recorder import make_output_folder

        make_output_folder(Path(args.junit).parent)  # an unwritable place fails now, not after the suite
    rows, failed, sensed, agree = [], 0, 0, 0
    for sc, summary, error in _flown(scenarios, args):
        if error is not None:
            summary = _error_summary(sc, error)
        failures = check(sc, summary) if error is None else [f"raised {error}"]
        failed += bool(failures)
        sensed += len(summary["perceived_equals_truth"])
        agree += sum(summary["perceived_equals_truth"].values())
        rows.append((sc, summary, failures))
        if args.json:
            print(json.dumps({"scenario": sc.name, "seed": sc.seed, "pass": not failures, "failures": failures,
                              **{k: summary[k] for k in ("outcome", "landed_site", "visited", "touchdown_error_m",
                                                         "expected_cost", "model_cost", "actual_cost",
                                                         "min_clearance_m", "sim_time_s", "wall_time_s")}}),
                  flush=True)
        elif sys.stderr.isatty():
            sys.stderr.write("\r" + " " * 40 + "\r")
    order = {id(sc): i for i, sc in enumerate(scenarios)}
    rows.sort(key=lambda row: order[id(row[0])])  # a pool finishes them in any order
    if args.junit:
        write_junit(Path(args.junit), rows)
    if not args.json:
        print(format_table(rows))
        print(f"\n{len(rows) - failed}/{len(rows)} scenarios pass; perceived outcome = truth at "
              f"{agree}/{sensed} sites sensed")
    return 1 if failed else 0


def _flown(scenarios, args):
    """(scenario, summary, error) per scenario: here one by one (-j 1), else on the campaign executor."""
    from sim.cli.run import progress_printer
    from sim.mission.executive import run_scenario

    if args.jobs == 1 and not args.dask:
        for sc in scenarios:
            yield sc, run_scenario(sc, progress=progress_printer()), None
        return
    from sim.experiments.campaign import fly_scenarios, make_pool, map_chunks

    pool = make_pool(args.jobs, args.dask)  # with --dask tcp://... the cluster's size rules
    # Absolute paths: a Dask worker may run in another folder.
    items = [(i, str(Path(sc.source).resolve()), sc.seed) for i, sc in enumerate(scenarios)]
    try:
        # One scenario per task: regression runs differ in length, so small tasks balance best.
        for results in map_chunks(fly_scenarios, [[item] for item in items], pool):
            for i, summary, error in results:
                yield scenarios[i], summary, error
    finally:
        pool.close()


def _error_summary(sc, error: str) -> dict:
    """The table's columns for a scenario whose run raised."""
    return {"outcome": "error", "reason": error, "landed_site": None, "visited": [], "touchdown_error_m": None,
            "expected_cost": float("nan"), "model_cost": None, "actual_cost": float("nan"),
            "min_clearance_m": None, "sim_time_s": 0.0, "wall_time_s": 0.0, "perceived_equals_truth": {}}


def write_junit(path: Path, rows) -> None:
    """One <testcase> per scenario and seed, a <failure> per failed check; written atomically."""
    import os
    import xml.etree.ElementTree as ET

    failures = sum(1 for _, _, f in rows if f)
    suite = ET.Element("testsuite", name="landsite regress", tests=str(len(rows)), failures=str(failures),
                       errors="0", skipped="0", time=f"{sum(s['wall_time_s'] for _, s, _ in rows):.3f}")
    for sc, s, fails in rows:
        case = ET.SubElement(suite, "testcase", classname=f"regress.{sc.name}", name=f"{sc.name}[seed {sc.seed}]",
                             file=str(sc.source), time=f"{s['wall_time_s']:.3f}")
        if fails:
            ET.SubElement(case, "failure", message=fails[0], type="RegressionFailure").text = "\n".join(fails)
        ET.SubElement(case, "system-out").text = (
            f"outcome {s['outcome']}, landed {s['landed_site']}, visited {s['visited']}, "
            f"cost {s['actual_cost']:.1f} (expected {s['expected_cost']:.1f}), sim {s['sim_time_s']:.1f} s")
    root = ET.Element("testsuites", name="landsite regress", tests=str(len(rows)), failures=str(failures))
    root.append(suite)
    tmp = path.with_name(path.name + ".tmp")
    ET.ElementTree(root).write(tmp, encoding="utf-8", xml_declaration=True)
    os.replace(tmp, path)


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
