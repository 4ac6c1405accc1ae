"""`landsite bench campaign`: campaign throughput with 1 and N workers (and a Dask cluster), in one run.

The same campaign is run from scratch into a fresh folder once per executor;
each figure is runs per minute after the executor's start-up (reported apart),
and the speed-ups are ratios against the 1-worker pool measured in the same
invocation. The runs themselves must agree line for line (wall times aside)
whatever ran them: the result says whether they do.
"""
from __future__ import annotations

import tempfile
from pathlib import Path
from typing import Callable

TARGET_SPEEDUP_2_WORKERS = 1.7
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
        configs = [("pool_1", 1, None), (f"pool_{workers}", workers, None)]
        if dask:
            configs.append(("dask", workers, dask))
        rows, lines = {}, {}
        for label, n, address in configs:
            progress(f"bench campaign: {label}")
            out = Path(tmp) / label
            result = run_campaign(spec, out, workers=n, dask=address, runs_per_task=runs_per_task, plots=False)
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
    return {"runs": rows["pool_1"]["runs"], "executors": rows, "same_runs_on_every_executor": same,
            "differences": differences, "target_speedup_2_workers": TARGET_SPEEDUP_2_WORKERS}
