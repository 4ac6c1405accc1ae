"""The mission regression suite (`landsite regress`): scenarios with an `[expect]` table, flown and checked.

Each scenario is flown without video, here one after another or on the
campaign's executor (`sim.experiments.campaign`: a process pool or Dask), and
compared with its `[expect]` table: outcome, landed site, sites sensed in
order, touchdown error, actual cost against the model cost of the branch
taken, the rover's drive against its plan, the closest approach to
structures, the planned detour around them, perceived outcomes against the
truth. The results go out as they come (the CLI prints them), and as JUnit
XML for CI services.
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import Callable, Iterator

DEFAULT_SUITE = Path(__file__).resolve().parents[2] / "scenarios" / "regression"
# The rover's driven length against its planned path (issue 15: within 10 %).
DRIVE_REL_TOL = 0.10
# What each scenario's result line (`landsite regress --json`) holds besides scenario, seed, pass, failures.
RESULT_KEYS = ("outcome", "landed_site", "visited", "touchdown_error_m", "expected_cost", "model_cost",
               "actual_cost", "min_clearance_m", "sim_time_s", "wall_time_s", "replans", "policy_replans",
               "faults")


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


def load_suite(paths: list[str], seeds: list[int] | None = None) -> list:
    """Every scenario of `paths` (default the suite) with an `[expect]` table, once per seed (None: its own)."""
    from sim.world.scenario import ScenarioError, load_scenario

    files = scenario_files(paths)
    scenarios = [load_scenario(f, seed=seed) for seed in (seeds or [None]) for f in files]
    scenarios = [s for s in scenarios if s.expect is not None]
    if not scenarios:
        where = ", ".join(paths or [str(DEFAULT_SUITE)])
        raise ScenarioError(f"{where}: no scenario with an [expect] table to check ({len(files)} files)")
    return scenarios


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
    if e.max_detection_delay_s is not None:
        for f in summary.get("faults", []):
            if f["detected_s"] is None:
                failures.append(f"{f['kind']} fault from {f['start_s']:g} s not detected")
            elif f["detected_s"] - f["start_s"] > e.max_detection_delay_s:
                failures.append(f"{f['kind']} fault from {f['start_s']:g} s detected {f['detected_s'] - f['start_s']:.1f} s "
                                f"later, expected within {e.max_detection_delay_s:g} s")
    if e.perceived_equals_truth:
        wrong = [name for name, ok in summary["perceived_equals_truth"].items() if not ok]
        if wrong:
            failures.append("perceived outcome differs from truth at " + ", ".join(
                f"{n} ({summary['sensed'][n]} vs {summary['truth'][n]}: {summary['sense_reasons'][n]})" for n in wrong))
    return failures


def fly_suite(scenarios: list, jobs: int = 1, dask: str | None = None,
              progress: Callable[[], Callable[[str, float], None] | None] | None = None) -> Iterator[tuple]:
    """(scenario, summary, failures) per scenario as each finishes: here one by one (`jobs` 1, no Dask; each
    run gets `progress()`, a mission progress callback or None), else on the campaign executor. A run that
    raised gets the table's columns of an error and one failure, `raised ...`."""
    for sc, summary, error in _flown(scenarios, jobs, dask, progress):
        if error is not None:
            yield sc, _error_summary(sc, error), [f"raised {error}"]
        else:
            yield sc, summary, check(sc, summary)


def _flown(scenarios, jobs: int, dask: str | None, progress):
    """(scenario, summary, error) per scenario: here one by one (-j 1), else on the campaign executor."""
    from sim.mission.executive import run_scenario

    if jobs == 1 and not dask:
        for sc in scenarios:
            yield sc, run_scenario(sc, progress=progress() if progress else None), None
        return
    from sim.experiments.campaign import fly_scenarios, make_pool, map_chunks

    pool = make_pool(jobs, dask)  # with --dask tcp://... the cluster's size rules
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
            "min_clearance_m": None, "sim_time_s": 0.0, "wall_time_s": 0.0, "perceived_equals_truth": {},
            "replans": 0, "policy_replans": 0, "faults": []}


def result_line(sc, summary: dict, failures: list[str]) -> dict:
    """One scenario's result as `landsite regress --json` prints it."""
    return {"scenario": sc.name, "seed": sc.seed, "pass": not failures, "failures": failures,
            **{k: summary[k] for k in RESULT_KEYS}}


def perception_agreement(rows) -> tuple[int, int]:
    """(sites whose perceived outcome equals the truth, sites sensed) over the suite's results."""
    sensed = sum(len(summary["perceived_equals_truth"]) for _, summary, _ in rows)
    agree = sum(sum(summary["perceived_equals_truth"].values()) for _, summary, _ in rows)
    return agree, sensed


def check_junit_path(path: Path) -> None:
    """The JUnit file's folder, made now: an unwritable place fails before the suite, not after it."""
    from sim.record.recorder import make_output_folder

    make_output_folder(Path(path).parent)


def write_junit(path: Path, rows) -> None:
    """One <testcase> per scenario and seed, a <failure> per failed check; written atomically."""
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
