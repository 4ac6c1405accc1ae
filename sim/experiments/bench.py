"""`landsite bench campaign`: campaign throughput with 1 and N workers (and a Dask cluster), in one run.

The same campaign is run from scratch into a fresh folder once per executor;
each figure is runs per minute after the executor's start-up (reported apart),
and the speed-ups are ratios against the 1-worker pool measured in the same
invocation. The runs themselves must agree line for line (wall times aside)
whatever ran them: the result says whether they do.

Against the physics: each executor's simulated seconds per wall second and
worker (everything included: start-up, world builds, routes, planning,
sensing, the rover, writing runs.jsonl), beside the bare physics of the same
worlds (`mj_step` alone on each instance's world, vehicle at hover thrust on
its pad, rover parked as while the vehicle flies), measured before and after
the executors in the same invocation and the faster kept, so a burst of load
from other processes cannot flatter the ratio.
"""
from __future__ import annotations

import tempfile
from pathlib import Path
from typing import Callable

TARGET_SPEEDUP_2_WORKERS = 1.7
TARGET_RATIO_TO_BARE_PHYSICS = 0.6  # issue 28: a generated Fig. 8 spec on one worker
# Bare physics: this many instances' worlds (the first, in spec order), each stepped this long.
BARE_INSTANCES = 8
BARE_SIM_S = 10.0
DEFAULT_SCENARIO = Path(__file__).resolve().parents[2] / "scenarios" / "regression" / "high_probability_clear.toml"


def bench_campaign(spec_path: str | Path | None, workers: int, dask: str | None, runs_per_task: int,
                   progress: Callable[[str], None] = lambda line: None) -> dict:
    """The figures (`landsite bench campaign --json`); without a spec, DEFAULT_SCENARIO's seeds 0-11 flown
    by ppcp and assumptive. `progress` gets the executor's name as each starts."""
    from sim.experiments.campaign import load_spec, run_campaign
    from sim.record.runfolder import RUNS_FILE, read_runs

    with tempfile.TemporaryDirectory(prefix="landsite-bench-campaign-") as tmp:
        if spec_path is None:
            spec_path = Path(tmp) / "spec.toml"
            spec_path.write_text(f'name = "bench_campaign"\nscenarios = ["{DEFAULT_SCENARIO}"]\n'
                                 'seeds = {from = 0, count = 12}\nalgorithms = ["ppcp", "assumptive"]\n')
        spec = load_spec(spec_path)
        configs = [("pool_1", 1, None)] + ([(f"pool_{workers}", workers, None)] if workers > 1 else [])
        if dask:
            configs.append(("dask", workers, dask))
        progress("bench campaign: bare physics of the spec's worlds")
        bare = bare_physics_realtime_factor(spec)
        rows, lines = {}, {}
        for label, n, address in configs:
            progress(f"bench campaign: {label}")
            out = Path(tmp) / label
            result = run_campaign(spec, out, workers=n, dask=address, runs_per_task=runs_per_task, plots=False)
            r = result.report
            flown = read_runs(out / RUNS_FILE)
            sim_s = sum(line["sim_time_s"] or 0.0 for line in flown.values())
            threads = n if address is None else _dask_threads(r["executor"], n)
            rows[label] = {"executor": r["executor"], "runs": r["ran_now"], "failed": r["failed"],
                           "startup_s": r["startup_s"], "wall_time_s": r["wall_time_s"],
                           "runs_per_minute": r["runs_per_minute"], "sim_time_s": sim_s,
                           "sim_seconds_per_wall_second": sim_s / (r["wall_time_s"] * threads)}
            lines[label] = {k: {f: v for f, v in line.items() if f != "wall_time_s"} for k, line in flown.items()}
        progress("bench campaign: bare physics again")
        bare = max(bare, bare_physics_realtime_factor(spec))
        for row in rows.values():
            row["ratio_to_bare_physics"] = row["sim_seconds_per_wall_second"] / bare
    base = rows["pool_1"]["runs_per_minute"]
    for row in rows.values():
        row["speedup_vs_1_worker"] = row["runs_per_minute"] / base if base else None
    same = all(v == lines["pool_1"] for v in lines.values())
    # Which runs differ from the 1-worker pool's, and in what (a few): enough to tell a real
    # executor dependence from code edited while the bench ran.
    differences = {label: [f"{rid}: {', '.join(f for f in line if line[f] != lines['pool_1'].get(rid, {}).get(f))}"
                           for rid, line in v.items() if line != lines["pool_1"].get(rid)][:5]
                   for label, v in lines.items() if v != lines["pool_1"]}
    return {"runs": rows["pool_1"]["runs"], "executors": rows, "same_runs_on_every_executor": same,
            "differences": differences, "target_speedup_2_workers": TARGET_SPEEDUP_2_WORKERS,
            # One worker's figures: what a core does, against the bare physics of the same worlds.
            "sim_seconds_per_wall_second": rows["pool_1"]["sim_seconds_per_wall_second"],
            "bare_physics_realtime_factor": bare,
            "ratio_to_bare_physics": rows["pool_1"]["ratio_to_bare_physics"],
            "target_ratio_to_bare_physics": TARGET_RATIO_TO_BARE_PHYSICS}


def _dask_threads(description: str, asked: int) -> int:
    """Worker threads of a Dask executor, from its description ('..., N threads'), else the number asked."""
    import re

    found = re.search(r"(\d+) threads", description or "")
    return int(found.group(1)) if found else asked


def bare_physics_realtime_factor(spec, instances: int = BARE_INSTANCES, sim_s: float = BARE_SIM_S) -> float:
    """Simulated seconds per wall second of `mj_step` alone on the worlds of the spec's first `instances`
    instances (each instance's own truth draw, the first planner): total simulated over total wall time."""
    from sim.experiments.campaign import build_scenario, expand_runs, instance_key
    from sim.mission.bench import _bare_physics_realtime_factor

    firsts: dict = {}
    for run in expand_runs(spec):
        firsts.setdefault(instance_key(run), run)
    # The same simulated time on each world: the total's rate is the harmonic mean of theirs.
    rates = [_bare_physics_realtime_factor(build_scenario(run), sim_s) for run in list(firsts.values())[:instances]]
    return len(rates) / sum(1.0 / r for r in rates)
